//! Experiments that run the pipeline end to end (streets → propagation → export → training →
//! scores) and return their tables; the CLI only parses flags and prints.
pub mod progress;
pub mod retrain;

pub use progress::{Progress, Quiet};
