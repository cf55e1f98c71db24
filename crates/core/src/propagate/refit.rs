//! A key-frame region's plane from its depth and its normals together.
//!
//! The region fit ([`crate::fit::fit_region`]) is a RANSAC on depth. Depth alone goes wrong in
//! two ways that matter here: a narrow strip (kerb face, window reveal) may turn about its long
//! axis, and a far region with a sliver of a nearer parallel surface bled into it (MVS fattens
//! foreground edges) may tilt to pass through both. The map normals settle both. So: candidate
//! planes (the RANSAC plane, and the dominant normal directions of the region with the median
//! offset along them), each scored over every region point by a truncated cost on the depth
//! residual along the ray (relative to the depth tolerance) plus the normal angle (relative to
//! `normal_max_deg`); the best is refined by a few rounds of joint least squares
//! ([`Moments`]) on its inliers.
use super::moments::Moments;
use super::PropagateSettings;
use crate::plane::Plane;
use nalgebra::{Point3, Vector3};
use planeforge_colmap::Pose;

/// A region's points in the camera frame, with depth and (possibly zero) normals facing the camera.
#[derive(Clone, Debug, Default)]
pub struct RegionSamples {
    pub points: Vec<Vector3<f64>>,
    pub normals: Vec<Vector3<f64>>,
}

impl RegionSamples {
    pub fn push(&mut self, x: Vector3<f64>, n: Option<[f32; 3]>) {
        let mut nv = n.map_or(Vector3::zeros(), |n| Vector3::new(n[0] as f64, n[1] as f64, n[2] as f64));
        if !(nv.norm_squared() > 0.25 && nv.norm_squared().is_finite()) {
            nv = Vector3::zeros();
        } else {
            nv = nv.normalize();
            if nv.dot(&x) > 0.0 {
                nv = -nv;
            }
        }
        self.points.push(x);
        self.normals.push(nv);
    }
    pub fn len(&self) -> usize {
        self.points.len()
    }
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }
}

/// Residual of a point along its ray to a camera-frame plane, or None when the ray misses it.
#[inline]
fn depth_residual(p: &Plane, x: &Vector3<f64>) -> Option<f64> {
    let ray = x / x.z;
    p.ray_depth(&ray).map(|zp| (x.z - zp).abs())
}

/// Truncated cost of a candidate over all samples.
fn cost(p: &Plane, s: &RegionSamples, settings: &PropagateSettings) -> f64 {
    let theta = settings.normal_max_deg.to_radians();
    let mut c = 0.0;
    for (x, n) in s.points.iter().zip(&s.normals) {
        let ed = match depth_residual(p, x) {
            Some(r) => (r / settings.tolerance(x.z)).powi(2).min(1.0),
            None => 1.0,
        };
        let en = if n.norm_squared() > 0.0 {
            let a = n.dot(&p.n).abs().min(1.0).acos();
            (a / theta).powi(2).min(1.0)
        } else {
            0.0
        };
        c += ed + en;
    }
    c
}

/// Dominant normal directions: up to `k` modes, each the mean of the sample normals within 10° of
/// the most popular one, at least 20° apart.
fn normal_modes(s: &RegionSamples, k: usize) -> Vec<Vector3<f64>> {
    let normals: Vec<Vector3<f64>> = s.normals.iter().filter(|n| n.norm_squared() > 0.0).copied().collect();
    if normals.len() < 3 {
        return Vec::new();
    }
    let step = (normals.len() / 512).max(1);
    let sample: Vec<Vector3<f64>> = normals.iter().step_by(step).copied().collect();
    let near = (10f64).to_radians().cos();
    let apart = (20f64).to_radians().cos();
    let mut modes: Vec<Vector3<f64>> = Vec::new();
    for _ in 0..k {
        let mut best: Option<(usize, Vector3<f64>)> = None;
        for m in &sample {
            if modes.iter().any(|q| q.dot(m).abs() > apart) {
                continue;
            }
            let count = sample.iter().filter(|n| n.dot(m) > near).count();
            if best.is_none_or(|b| count > b.0) {
                best = Some((count, *m));
            }
        }
        let Some((count, m)) = best else { break };
        if count < 3 {
            break;
        }
        let sum: Vector3<f64> = normals.iter().filter(|n| n.dot(&m) > near).sum();
        modes.push(sum.normalize());
    }
    modes
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    v.select_nth_unstable_by(mid, f64::total_cmp);
    Some(v[mid])
}

/// The region's plane (camera frame, facing the camera) and the world-frame moments of its
/// inliers, starting from `initial` (the region fit). `world_from_cam` moves inliers to the world.
pub fn refit(
    s: &RegionSamples,
    initial: &Plane,
    world_from_cam: &Pose,
    origin_world: Vector3<f64>,
    settings: &PropagateSettings,
) -> (Plane, Moments, usize) {
    let mut candidates = vec![initial.facing_origin()];
    let near = (10f64).to_radians().cos();
    for m in normal_modes(s, 2) {
        let offsets: Vec<f64> =
            s.points.iter().zip(&s.normals).filter(|(_, n)| n.dot(&m) > near).map(|(x, _)| -m.dot(x)).collect();
        if let Some(d) = median(offsets).and_then(|d| Plane::new(m, d)) {
            candidates.push(d.facing_origin());
        }
    }
    let mut best = candidates[0];
    let mut best_cost = f64::INFINITY;
    for c in &candidates {
        let k = cost(c, s, settings);
        if k < best_cost {
            best_cost = k;
            best = *c;
        }
    }
    let cos_max = settings.normal_max_deg.to_radians().cos();
    let (vn, mut moments, mut inliers) = (settings.normal_weight(), Moments::new(origin_world), 0);
    for _ in 0..3 {
        let mut m = Moments::new(origin_world);
        let mut count = 0;
        for (x, n) in s.points.iter().zip(&s.normals) {
            let Some(r) = depth_residual(&best, x) else { continue };
            if r > settings.tolerance(x.z) {
                continue;
            }
            let has_normal = n.norm_squared() > 0.0;
            if has_normal && n.dot(&best.n).abs() < cos_max {
                continue;
            }
            count += 1;
            let xw = world_from_cam.rotation * x + world_from_cam.translation;
            m.add(&xw, settings.point_weight(x.z));
            if has_normal {
                m.add_normal(&(world_from_cam.rotation * n), vn);
            }
        }
        let Some(pw) = m.plane() else { break };
        moments = m;
        inliers = count;
        let pc = pw.to_cam(&world_from_cam.inverse()).facing_origin();
        if pc.signed_distance(&Point3::origin()).is_finite() {
            best = pc;
        }
    }
    (best, moments, inliers)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A far facade (x = 10, seen 30-45 m ahead) with a sliver of a nearer parallel facade 2 m in
    /// front bled into it: depth alone allows a tilted plane through both, the normals do not.
    #[test]
    fn normals_keep_a_contaminated_region_on_its_plane() {
        let truth = Plane::new(Vector3::new(-1.0, 0.0, 0.0), 10.0).unwrap(); // x = 10
        let mut s = RegionSamples::default();
        for i in 0..400 {
            let z = 30.0 + (i % 40) as f64 * 0.4;
            let y = -3.0 + (i / 40) as f64 * 0.5;
            let x = if i % 4 == 0 { 8.0 } else { 10.0 }; // a quarter on the nearer facade
            s.push(Vector3::new(x, y, z), Some([-1.0, 0.0, 0.0]));
        }
        // A tilted plane through both populations, as depth-only RANSAC can return.
        let tilted = Plane::new(Vector3::new(-1.0, 0.0, 0.12), 10.0 - 0.12 * 37.0).unwrap();
        let settings = PropagateSettings::default();
        let (p, _, inliers) = refit(&s, &tilted, &Pose::identity(), Vector3::new(10.0, 0.0, 35.0), &settings);
        let err = p.n.dot(&truth.n).abs().acos().to_degrees();
        assert!(err < 0.5, "normal off by {err}°");
        assert!((p.d.abs() - 10.0).abs() < 0.05, "offset {}", p.d);
        assert_eq!(inliers, 300);
    }
}
