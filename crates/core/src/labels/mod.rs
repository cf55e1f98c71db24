//! Key-frame labels: LabelMe-compatible JSON (spec/labelme.md) and rasterisation to masks.
pub mod labelme;
pub mod raster;

pub use labelme::{LabelFile, Shape};
