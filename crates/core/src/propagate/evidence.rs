//! What a labelled plane is fitted from when its key frame's depth is not enough, in order of
//! trust: its pixels with depth in the key frame; the same plane in other key frames (the
//! groups of [`super::plane_map::build`]); the sparse model's points observed inside its polygon;
//! class priors (a facade is vertical, a sidewalk parallel to the road), flagged as such.
//!
//! Everything here is world frame and metres. Points carry their own tolerance (the depth
//! tolerance at the distance their key camera saw them from).
use crate::labels::raster::Mask;
use crate::plane::Plane;
use crate::ransac::{ransac_plane, RansacParams, Tolerance};
use nalgebra::{Matrix2, SymmetricEigen, Unit, Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

use super::source::SparseObservation;

/// Where a plane's parameters came from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum FitSource {
    /// Its labelled pixels with depth in a key frame.
    #[default]
    Depth,
    /// The sparse model's points observed inside its polygons.
    SparsePoints,
    /// Its class: vertical (facades, walls, kerb faces, doors, windows), its normal perpendicular
    /// to the road's, and its position from the few points it has.
    VerticalPrior,
    /// Its class: parallel to the road (sidewalks, a road seen almost without depth).
    HorizontalPrior,
}

impl FitSource {
    pub fn as_str(self) -> &'static str {
        match self {
            FitSource::Depth => "depth",
            FitSource::SparsePoints => "sparse points",
            FitSource::VerticalPrior => "class prior: vertical",
            FitSource::HorizontalPrior => "class prior: parallel to the road",
        }
    }

    pub fn is_prior(self) -> bool {
        matches!(self, FitSource::VerticalPrior | FitSource::HorizontalPrior)
    }
}

/// The prior a class implies, if any.
pub fn class_prior(class: &str) -> Option<FitSource> {
    match class {
        "road" | "sidewalk" | "pavement" | "ground" | "driveway" | "parking" => Some(FitSource::HorizontalPrior),
        "facade" | "wall" | "building" | "kerb" | "curb" | "door" | "window" | "reveal" | "fence" => {
            Some(FitSource::VerticalPrior)
        }
        _ => None,
    }
}

/// Fewest sparse points a plane is fitted from.
pub const MIN_SPARSE: usize = 6;

/// The points of `obs` (image pixels of an image `scale` times smaller than the mask's map, as
/// (map width / image width, map height / image height)) that fall inside `mask`, in the camera
/// frame, nearer than `max_depth`.
pub fn sparse_in_mask(obs: &[SparseObservation], mask: &Mask, scale: (f64, f64), max_depth: f64) -> Vec<Vector3<f64>> {
    obs.iter()
        .filter(|o| o.point_cam.z > 0.0 && o.point_cam.z <= max_depth)
        .filter(|o| {
            let (x, y) = (o.pixel[0] * scale.0, o.pixel[1] * scale.1);
            x >= 0.0
                && y >= 0.0
                && (x as usize) < mask.width
                && (y as usize) < mask.height
                && mask.get(y as usize, x as usize)
        })
        .map(|o| o.point_cam)
        .collect()
}

/// World points with their inlier tolerances (metres).
#[derive(Clone, Debug, Default)]
pub struct Points {
    pub points: Vec<Vector3<f64>>,
    pub tolerances: Vec<f64>,
}

impl Points {
    pub fn push(&mut self, x: Vector3<f64>, tolerance: f64) {
        if x.iter().all(|v| v.is_finite()) && tolerance > 0.0 {
            self.points.push(x);
            self.tolerances.push(tolerance);
        }
    }
    pub fn len(&self) -> usize {
        self.points.len()
    }
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
    pub fn extend(&mut self, other: &Points) {
        self.points.extend_from_slice(&other.points);
        self.tolerances.extend_from_slice(&other.tolerances);
    }
    /// The indices of the points within their tolerance of `plane`.
    pub fn inliers(&self, plane: &Plane) -> Vec<usize> {
        (0..self.len()).filter(|&i| plane.signed_distance(&self.points[i].into()).abs() <= self.tolerances[i]).collect()
    }
}

/// A plane found from points, with its inliers.
#[derive(Clone, Debug)]
pub struct PointFit {
    pub plane: Plane,
    pub inliers: Vec<usize>,
    /// RMS point-to-plane distance of the inliers, metres.
    pub rms: f64,
}

fn rms(points: &Points, idx: &[usize], plane: &Plane) -> f64 {
    if idx.is_empty() {
        return 0.0;
    }
    (idx.iter().map(|&i| plane.signed_distance(&points.points[i].into()).powi(2)).sum::<f64>() / idx.len() as f64)
        .sqrt()
}

/// Whether the inliers pin the plane down: the uncertainty of its tilt about the inliers' narrowest
/// in-plane direction (residual over spread, over √n) stays under `max_deg`.
pub fn well_conditioned(points: &Points, fit: &PointFit, max_deg: f64) -> bool {
    let n = fit.inliers.len();
    if n < 3 {
        return false;
    }
    let (u, v) = super::extent::basis(&fit.plane.n);
    let q: Vec<Vector2<f64>> =
        fit.inliers.iter().map(|&i| Vector2::new(points.points[i].dot(&u), points.points[i].dot(&v))).collect();
    let mean = q.iter().sum::<Vector2<f64>>() / n as f64;
    let mut c = Matrix2::zeros();
    for p in &q {
        let d = p - mean;
        c += d * d.transpose();
    }
    let eig = SymmetricEigen::new(c / n as f64);
    let spread = eig.eigenvalues.min().max(0.0).sqrt();
    let mean_tol = fit.inliers.iter().map(|&i| points.tolerances[i]).sum::<f64>() / n as f64;
    // The residual of a single point: what was measured, but at least a third of the tolerance
    // (a handful of points can agree by chance better than their noise).
    let sigma = fit.rms.max(mean_tol / 3.0);
    spread > 0.0 && (sigma / (spread * (n as f64).sqrt())).atan().to_degrees() <= max_deg
}

/// RANSAC over `points` (each with its own tolerance), least squares on the inliers.
pub fn fit_free(points: &Points, seed: u64) -> Option<PointFit> {
    if points.len() < 3 {
        return None;
    }
    let params = RansacParams { score_sample: 0, seed, ..RansacParams::default() };
    let res = ransac_plane(&points.points, Tolerance::PerPoint(&points.tolerances), None, &params)?;
    let plane = res.plane;
    let inliers: Vec<usize> = res.inliers.iter().map(|&i| i as usize).collect();
    Some(PointFit { rms: rms(points, &inliers, &plane), plane, inliers })
}

/// The offset of a plane with the given normal that most points agree with (a one-dimensional
/// consensus: every point's offset is tried), then the mean offset of its inliers.
pub fn fit_with_normal(points: &Points, n: &Unit<Vector3<f64>>) -> Option<PointFit> {
    if points.is_empty() {
        return None;
    }
    let t: Vec<f64> = points.points.iter().map(|x| n.dot(x)).collect();
    // Candidates: at most 512 of the points, evenly spread.
    let step = (t.len() / 512).max(1);
    let mut best: Option<(usize, f64)> = None;
    for &c in t.iter().step_by(step) {
        let count = t.iter().zip(&points.tolerances).filter(|(v, tol)| (*v - c).abs() <= **tol).count();
        if best.is_none_or(|b| count > b.0) {
            best = Some((count, c));
        }
    }
    let (_, c) = best?;
    let idx: Vec<usize> = (0..t.len()).filter(|&i| (t[i] - c).abs() <= points.tolerances[i]).collect();
    let mean = idx.iter().map(|&i| t[i]).sum::<f64>() / idx.len().max(1) as f64;
    let plane = Plane::new(n.into_inner(), -mean)?;
    let inliers = points.inliers(&plane);
    Some(PointFit { rms: rms(points, &inliers, &plane), plane, inliers })
}

/// Cameras a plane must not be seen edge-on from: (centre, typical distance of the plane's points).
pub type Viewpoints = [(Vector3<f64>, f64)];

/// Whether `plane` passes closer to one of `views` than `min_incidence` times the distance of
/// the points seen from it (the viewing rays nearly lie in it: depth noise along them fits it).
pub fn edge_on(plane: &Plane, views: &Viewpoints, min_incidence: f64) -> bool {
    views.iter().any(|(c, range)| *range > 0.0 && plane.signed_distance(&(*c).into()).abs() < min_incidence * range)
}

/// A vertical plane (normal perpendicular to `up`) through the points: a line through their
/// projections onto the ground, by two-point consensus (skipping planes seen edge-on from
/// `views`), refitted on its inliers.
pub fn fit_vertical(
    points: &Points,
    up: &Unit<Vector3<f64>>,
    views: &Viewpoints,
    min_incidence: f64,
    seed: u64,
) -> Option<PointFit> {
    let n = points.len();
    if n < 2 {
        return None;
    }
    let (u, v) = super::extent::basis(up);
    let q: Vec<Vector2<f64>> = points.points.iter().map(|x| Vector2::new(x.dot(&u), x.dot(&v))).collect();
    let plane_of = |m: Vector2<f64>, p: Vector2<f64>| -> Option<Plane> {
        let normal = u * m.x + v * m.y;
        Plane::new(normal, -m.dot(&p))
    };
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut best: Option<(usize, Plane)> = None;
    let tries = if n <= 40 { n * (n - 1) / 2 } else { 800 };
    let mut pairs = Vec::with_capacity(tries);
    if n <= 40 {
        for i in 0..n {
            for j in i + 1..n {
                pairs.push((i, j));
            }
        }
    } else {
        for _ in 0..tries {
            pairs.push((rng.random_range(0..n), rng.random_range(0..n)));
        }
    }
    for (i, j) in pairs {
        let d = q[j] - q[i];
        if !(d.norm() > 1e-6) {
            continue;
        }
        let m = Vector2::new(-d.y, d.x).normalize();
        let Some(p) = plane_of(m, q[i]) else { continue };
        if edge_on(&p, views, min_incidence) {
            continue;
        }
        let count = points.inliers(&p).len();
        if best.as_ref().is_none_or(|b| count > b.0) {
            best = Some((count, p));
        }
    }
    let (_, mut plane) = best?;
    // Least squares line through the inliers' ground projections.
    for _ in 0..2 {
        let idx = points.inliers(&plane);
        if idx.len() < 2 {
            break;
        }
        let mean = idx.iter().map(|&i| q[i]).sum::<Vector2<f64>>() / idx.len() as f64;
        let mut c = Matrix2::zeros();
        for &i in &idx {
            let d = q[i] - mean;
            c += d * d.transpose();
        }
        let eig = SymmetricEigen::new(c);
        let k = if eig.eigenvalues[0] <= eig.eigenvalues[1] { 0 } else { 1 };
        let m: Vector2<f64> = eig.eigenvectors.column(k).into_owned();
        let Some(p) = plane_of(m, mean) else { break };
        plane = p;
    }
    let inliers = points.inliers(&plane);
    Some(PointFit { rms: rms(points, &inliers, &plane), plane, inliers })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn facade_points(n: usize, noise: f64) -> Points {
        // x = 6 (a facade 6 m right of a camera at the origin looking along +z), points over 10 m
        // along it and 6 m up.
        let mut p = Points::default();
        for i in 0..n {
            let z = 5.0 + (i * 7 % n) as f64 / n as f64 * 10.0;
            let y = -4.0 + (i * 3 % n) as f64 / n as f64 * 6.0;
            let e = if i % 2 == 0 { noise } else { -noise };
            p.push(Vector3::new(6.0 + e, y, z), 0.05 + 0.03 * z);
        }
        p
    }

    #[test]
    fn a_few_points_fit_a_facade_and_a_line_of_them_does_not() {
        let p = facade_points(12, 0.02);
        let fit = fit_free(&p, 1).expect("fit");
        let err = fit.plane.n.dot(&Vector3::x()).abs().acos().to_degrees();
        assert!(err < 1.0, "normal off by {err}°");
        assert!(well_conditioned(&p, &fit, 2.0));
        let mut line = Points::default();
        for i in 0..12 {
            line.push(Vector3::new(6.0, -1.0 + 0.001 * i as f64, 5.0 + i as f64), 0.2);
        }
        if let Some(f) = fit_free(&line, 1) {
            assert!(!well_conditioned(&line, &f, 2.0), "points on a line do not pin a plane down");
        }
    }

    #[test]
    fn priors_fit_from_two_points() {
        let up = Unit::new_normalize(Vector3::new(0.0, -1.0, 0.0));
        let mut p = Points::default();
        p.push(Vector3::new(6.0, -2.0, 8.0), 0.2);
        p.push(Vector3::new(6.1, 0.5, 20.0), 0.4);
        p.push(Vector3::new(0.0, 1.0, 3.0), 0.1); // an outlier on the road
        let fit = fit_vertical(&p, &up, &[], 0.01, 0).expect("vertical fit");
        let err = fit.plane.n.dot(&Vector3::x()).abs().acos().to_degrees();
        assert!(err < 1.0, "normal off by {err}°");
        assert_eq!(fit.inliers, vec![0, 1]);
        let mut g = Points::default();
        for i in 0..5 {
            g.push(Vector3::new(i as f64, 1.5 + 0.01 * (i % 2) as f64, 10.0 + i as f64), 0.1);
        }
        g.push(Vector3::new(0.0, 0.2, 9.0), 0.1);
        let fit = fit_with_normal(&g, &up).expect("horizontal fit");
        assert!((fit.plane.signed_distance(&Vector3::new(0.0, 1.5, 0.0).into())).abs() < 0.02);
        assert_eq!(fit.inliers.len(), 5);
    }
}
