//! planeforge's library. Data flows one way: `Scene` → labels → fit → propagate → `Sink`
//! (the `out/` writer, the UI, the evaluator) → export / eval. Geometry is pure functions over
//! nalgebra types; file I/O stays in the modules named for the formats.

pub mod atomic;
pub mod detect;
pub mod error;
pub mod eval;
pub mod export;
pub mod fit;
pub mod labels;
pub mod out;
pub mod plane;
pub mod project;
pub mod propagate;
pub mod ransac;
pub mod records;
pub mod scale;
pub mod scene;
pub mod settings;
pub mod sink;
pub mod synth;

pub use error::{Error, Result};
pub use plane::{Plane, PlaneId};
pub use planeforge_colmap as colmap;
