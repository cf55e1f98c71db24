//! Reading and writing COLMAP's files: sparse models (text and binary), camera models with
//! projection/unprojection, dense depth and normal maps, and workspace discovery.
//!
//! Usable on its own (nalgebra and thiserror only, no unsafe code). Poses are COLMAP's `cam_from_world`
//! (X_cam = R·X_world + t); pixel coordinates follow the sparse-model convention
//! (pixel (c, r) covers [c, c+1) × [r, r+1), centre (c + 0.5, r + 0.5)).

#![forbid(unsafe_code)]

pub mod binary;
pub mod camera;
pub mod dense;
mod distortion;
pub mod error;
pub mod fsio;
pub mod model;
pub mod pose;
pub mod text;
pub mod workspace;

pub use camera::{Camera, CameraModel};
pub use dense::{DenseMap, DepthMap, MapKind, MapLimits, NormalMap};
pub use error::{Error, Result};
pub use model::{model_format, Format, Image, Point2D, Point3D, Reconstruction, TrackElement};
pub use pose::Pose;
pub use workspace::Workspace;
