//! The PlaneRecover single-image plane network with burn: model, loss, data loader, training
//! and prediction. CPU by default (burn's pure-Rust `flex` backend); `--features gpu` adds wgpu.
pub mod conv;
pub mod data;
pub mod device;
pub mod error;
pub mod experiment;
pub mod loss;
pub mod model;
pub mod predict;
pub mod run;
pub mod train;

pub use burn;
pub use error::{Error, Result};
pub use model::{NetConfig, NetOutput, PlaneNet, NUM_PLANES, SEG_CHANNELS};
