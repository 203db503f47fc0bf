//! The inference boundary ([`backend::Backend`]), its two implementations (tract-onnx, and
//! the allocation-free arena over tract's prepared graph), model-card
//! checks, reference verification, and the inference thread the control loop talks to.

pub mod arena;
pub mod backend;
pub mod card;
pub mod direct_conv;
pub mod gemm;
pub mod npy;
pub mod preprocess;
pub mod split;
pub mod tract;
pub mod verify;
pub mod winograd;
pub mod worker;
