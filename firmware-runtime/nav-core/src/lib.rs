//! Pure navigation logic shared by the flight runtime (`firmware-runtime`) and the simulator
//! (`sim-harness`): the paper's action tables, its reward functions, the known-obstacle map
//! rasteriser and the lattice planners (A*, RRT) that the learned planner is judged against.
//!
//! Nothing here does I/O or allocates per call on hot paths beyond what the caller hands in,
//! so the runtime can use it on the control thread and the simulator can use it in training;
//! there is exactly one definition of "what action 3 means" and "what the map looks like".
#![deny(missing_docs)]

pub mod avoid;
pub mod fence;
pub mod geometry;
pub mod plan;
pub mod qcam;
pub mod raster;
pub mod reward;
