//! The quadrotor simulator: the one implementation of the world that training (through the
//! PyO3 module) and the SITL autopilot (linked directly) both use.
//!
//! - [`vehicle`]: airframe, rotors, mixer.   - [`control`]: PX4-style cascaded controller.
//! - [`world`]: seeded semi-known scenarios.  - [`sim`]: rapier3d world, stepping, collisions.
//! - [`camera`]: RGB/depth renderer.          - [`topdown`]: map pictures.
//! - [`avoid_env`], [`plan_env`]: the Gymnasium environments' Rust cores; [`avoid_batch`]: many
//!   avoidance episodes stepped together on depth scans, for reinforcement learning.
//! - [`bench`], [`gallery`]: `sitl bench` and `sitl render`.
#![deny(missing_docs)]

pub mod avoid_batch;
pub mod avoid_env;
pub mod avoid_expert;
pub mod bench;
pub mod camera;
pub mod control;
pub mod gallery;
pub mod plan_env;
pub mod sim;
pub mod topdown;
pub mod vehicle;
pub mod world;

pub use camera::{Camera, CameraConfig, CameraPose};
pub use control::{Command, ControllerGains, VelFrame};
pub use sim::{Collision, Sim, SimConfig, SimError, VehicleState};
pub use vehicle::QuadParams;
pub use world::{Family, FamilyParams, Obstacle, ObstacleKind, Scenario, ScenarioError, Spawn, Texture};
