//! Evaluation of predicted plane maps and parameters against ground truth, with every metric
//! family of `spec/metrics.md` named by its variant: the dissertation's ABS_REL / orientation
//! error / DICE (§1), PlaneRecover's RI / VOI / SC and depth errors (§2), and the ScanNet
//! benchmark's recalls, valid-mask RI / VOI / SC and depth metrics (§3).
//!
//! Library use: [`evaluate`] reads two folders (see [`load`]) and returns an [`EvalReport`];
//! [`evaluate_frames`] scores frames already in memory. [`EvalReport::to_table`],
//! [`EvalReport::key_distance_table`], [`EvalReport::to_json`] and
//! [`EvalReport::per_frame_csv`] present the result.
pub mod depth;
pub mod dice;
pub mod fixture;
pub mod frame;
pub mod input;
pub mod load;
pub mod matching;
pub mod recall;
pub mod report;
pub mod segmentation;

pub use frame::{evaluate_frame, FrameEval};
pub use input::{DepthSource, FrameInput, LabelMap, Rays};
pub use load::{evaluate, evaluate_with_progress};
pub use matching::Matching;
pub use report::{Curve, EvalReport, KeyDistanceRow, Metric, Skip};

use rayon::prelude::*;
use std::collections::BTreeSet;
use std::path::PathBuf;

/// Options of an evaluation, resolved once by the caller.
#[derive(Clone, Debug, Default)]
pub struct EvalOptions {
    /// How predicted planes are matched to ground-truth planes for the dissertation's metrics.
    pub matching: Matching,
    /// Nearest-neighbour resize of predicted label maps to the ground truth's size (PlaneRecover's
    /// and the dissertation's protocol). Off: a size mismatch skips the frame.
    pub resize_pred: bool,
    /// Any skipped or missing frame is an error instead of a counted skip.
    pub strict: bool,
    /// A COLMAP model giving camera intrinsics when the ground truth is an `out/`-style folder
    /// (a synthetic `gt/` folder brings its own `sparse/0`).
    pub sparse: Option<PathBuf>,
    /// Global ids of the ground-truth planes that count (e.g. the planes a project's key frames
    /// label); the pixels of every other plane of a synthetic `gt/` become non-planar. `None`: all.
    pub gt_plane_ids: Option<BTreeSet<u32>>,
    /// A ground-truth plane covering fewer pixels than this in a frame is non-planar there
    /// (slivers at the image border and far away carry no usable label). 0: every plane counts.
    pub min_gt_pixels: usize,
    /// Ground-truth plane pixels farther than this (metres, by the ground-truth depth) are
    /// non-planar: the product's rule (`max_depth_m`) that far pixels are not part of a plane.
    pub max_gt_depth: Option<f64>,
}

/// Scores frames already in memory, in parallel; unscorable frames become counted skips.
pub fn evaluate_frames(frames: &[FrameInput], opts: &EvalOptions) -> EvalReport {
    let results: Vec<Result<FrameEval, Skip>> = frames
        .par_iter()
        .map(|f| evaluate_frame(f, opts).map_err(|reason| Skip { stem: f.stem.clone(), reason }))
        .collect();
    EvalReport::from_results(opts.matching, results, Vec::new(), Vec::new())
}
