//! RANSAC plane estimation: 3-point hypotheses, MSAC-style truncated cost plus normal agreement,
//! early termination by the confidence bound, local optimisation, least-squares refit on inliers.
use crate::plane::Plane;
use nalgebra::Vector3;

/// Inlier tolerance: one distance for all points, or one per point (thresholds that grow with depth).
#[derive(Clone, Copy, Debug)]
pub enum Tolerance<'a> {
    Fixed(f64),
    PerPoint(&'a [f64]),
}

#[derive(Clone, Debug)]
pub struct RansacParams {
    pub max_iterations: usize,
    /// Probability of having drawn one all-inlier sample, for early termination.
    pub confidence: f64,
    /// Minimum |cos| between a point's normal and the plane normal for it to count (when normals are given).
    pub normal_cos_min: f64,
    pub local_optimisation: bool,
    pub seed: u64,
}

impl Default for RansacParams {
    fn default() -> Self {
        RansacParams { max_iterations: 1000, confidence: 0.999, normal_cos_min: 0.9, local_optimisation: true, seed: 0 }
    }
}

#[derive(Clone, Debug)]
pub struct RansacResult {
    pub plane: Plane,
    /// Indices of the inliers of the final plane.
    pub inliers: Vec<u32>,
    pub iterations: usize,
    /// RMS point-to-plane distance of the inliers.
    pub rms: f64,
}

/// Fits one plane to `points`; None with fewer than 3 points or no non-degenerate sample.
pub fn ransac_plane(
    points: &[Vector3<f64>],
    tolerance: Tolerance<'_>,
    normals: Option<&[Vector3<f64>]>,
    params: &RansacParams,
) -> Option<RansacResult> {
    todo!("{}{tolerance:?}{}{params:?}", points.len(), normals.is_some())
}

/// Least-squares plane through points (centroid + smallest eigenvector of the covariance).
pub fn least_squares_plane(points: &[Vector3<f64>]) -> Option<Plane> {
    todo!("{}", points.len())
}
