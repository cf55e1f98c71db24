//! Fitting a labelled region's plane: back-project the region's depth, drop far pixels, RANSAC with
//! depth-scaled thresholds and normal agreement, least-squares refit; the 60 % rule.
use crate::labels::raster::Mask;
use crate::plane::Plane;
use planeforge_colmap::{Camera, DepthMap, NormalMap};
use serde::{Deserialize, Serialize};

/// Fitting settings (`[fit]` in planeforge.toml).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default)]
pub struct FitSettings {
    /// Pixels farther than this (metres) are removed from a plane. Default 50.
    pub max_depth_m: f64,
    /// A plane keeping less than this fraction of its labelled area is dropped. Default 0.6.
    pub min_kept_fraction: f64,
    /// Inlier threshold relative to depth (distance ≤ rel·depth + abs). Default 0.01.
    pub threshold_rel: f64,
    /// Absolute part of the inlier threshold, metres. Default 0.02.
    pub threshold_abs_m: f64,
    pub ransac_iterations: usize,
    pub seed: u64,
}

impl Default for FitSettings {
    fn default() -> Self {
        FitSettings {
            max_depth_m: 50.0,
            min_kept_fraction: 0.6,
            threshold_rel: 0.01,
            threshold_abs_m: 0.02,
            ransac_iterations: 1000,
            seed: 0,
        }
    }
}

/// A fitted region, in the camera frame of the map it was fitted on (model units).
#[derive(Clone, Debug)]
pub struct RegionFit {
    pub plane_cam: Plane,
    pub inlier_ratio: f64,
    pub rms: f64,
    /// Labelled pixels, pixels with valid depth within max_depth, inliers.
    pub labelled: usize,
    pub kept: usize,
    pub inliers: usize,
}

/// Why a region produced no plane.
#[derive(Clone, Debug, PartialEq)]
pub enum FitFailure {
    NoDepth,
    /// Kept fraction below `min_kept_fraction`.
    TooLittleKept(f64),
    Degenerate,
}

/// Fits the plane of `mask` (map resolution) on one frame's maps. `scale` is metres per model
/// unit, so metric settings apply to model-unit maps.
pub fn fit_region(
    mask: &Mask,
    depth: &DepthMap,
    normals: Option<&NormalMap>,
    camera: &Camera,
    scale: f64,
    settings: &FitSettings,
) -> Result<RegionFit, FitFailure> {
    todo!("{}{}{}{}{scale}{settings:?}", mask.count(), depth.width(), normals.is_some(), camera.id)
}
