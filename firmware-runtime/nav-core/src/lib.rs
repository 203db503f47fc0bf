//! Pure navigation logic shared by the flight runtime (`firmware-runtime`) and the simulator
//! (`sim-harness`): the paper's action tables, its reward functions, the scenario schema and the
//! seeded benchmark worlds, the known-obstacle map rasteriser and the lattice planners (A*, RRT)
//! that the learned planner is judged against.
//!
//! Nothing here does I/O (one exception: [`scenario::Scenario::load`] / `save` read or write the
//! one file named) or allocates per call on hot paths beyond what the caller hands in, so the
//! runtime can use it on the control thread and the simulator can use it in training; there is
//! exactly one definition of "what action 3 means", "what a scenario file holds" and "what the
//! map looks like".
//!
//! Frames and units, everywhere in the workspace ([`geometry`] states them once): positions and
//! velocities in **local NED** (x north, y east, z down; m, m/s); vehicle-fixed quantities in
//! **body FRD** (x forward, y right, z down; yaw rate positive turning right); headings in rad
//! from north towards east, wrapped by [`geometry::wrap_pi`].
#![deny(missing_docs)]

pub mod avoid;
pub mod fence;
pub mod geometry;
pub mod lookahead;
pub mod mission;
pub mod plan;
pub mod qcam;
pub mod raster;
pub mod reward;
pub mod scenario;
pub mod world;
