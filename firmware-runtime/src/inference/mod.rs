//! The inference boundary ([`backend::Backend`]), the tract-onnx implementation, model-card
//! checks, reference verification, and the inference thread the control loop talks to.

pub mod backend;
pub mod card;
pub mod direct_conv;
pub mod npy;
pub mod preprocess;
pub mod tract;
pub mod verify;
pub mod winograd;
pub mod worker;
