//! Dense multi-view stereo on the CPU: depth and normal maps for a COLMAP undistorted workspace,
//! written exactly as COLMAP writes them (`stereo/depth_maps/<image>.{photometric,geometric}.bin`,
//! `stereo/normal_maps/…`), so everything that reads COLMAP workspaces reads ours.
//!
//! The method follows the published PatchMatch stereo work (COLMAP, ACMH/ACMM/ACMP): per-pixel
//! slanted planes, bilaterally weighted NCC on a sparse window, red-black checkerboard
//! propagation (rows in parallel, eight pixels at a time in SIMD), per-pixel view selection with a
//! per-pixel triangulation-angle test, coarse to fine over a few scales, a planar prior from
//! confident pixels and the sparse points, a geometric-consistency pass and COLMAP-style filtering.
//!
//! Conventions: depth is z-depth in model units; normals are unit vectors in the camera frame
//! pointing towards the camera; map element (row, col) is the pixel centred at (col + 0.5,
//! row + 0.5) in the sparse model's pixel coordinates. Random numbers are counter-based per pixel,
//! so the same inputs and seed give the same bytes whatever the number of threads.

pub mod error;
pub mod eval;
mod filter;
pub mod image;
pub mod ncc;
mod normals;
pub mod options;
pub mod patchmatch;
pub mod prior;
pub mod rng;
pub mod run;
pub mod select;
mod upsample;
pub mod view;

pub use error::{Error, Result};
pub use options::Options;
pub use run::{run, Event, FrameReport, Pass, Report, Request, Stage, Stereo};
