//! A labelled road that is not one plane: the pieces of it its fitted plane leaves.
//!
//! A real road over 40 m has a camber, grade changes and patches; one plane fitted to a polygon
//! drawn over all of it follows the part with most pixels, and the rest (the far side of the
//! crown, say) lies tens of centimetres off it, far outside the depth test. Where the labelled
//! pixels with depth that the plane leaves are themselves mostly on one plane of nearly the same
//! orientation, that plane is a piece of the surface: propagation claims pixels with it as well,
//! under the labelled plane's id, and reports the labelled plane's parameters for them.
use super::refit::RegionSamples;
use super::PropagateSettings;
use crate::plane::Plane;
use crate::ransac::{ransac_plane, RansacParams, Tolerance};
use nalgebra::Vector3;

/// The classes whose surfaces are built to bend (camber, grade): walls, windows and doors are
/// planar, and there a second plane in the depth is noise or another surface.
pub const BENDS: [&str; 1] = ["road"];

/// At most this many pieces besides the fitted plane.
pub const MAX_PIECES: usize = 2;

/// A piece holds at least this share of the region's pixels with depth, and this many of them.
const MIN_SHARE: f64 = 0.05;
const MIN_POINTS: usize = 200;

/// A piece is tilted against the fitted plane by at least and at most this much (degrees): a
/// surface bends (a road's crown, 2 % cross slope each side, folds by about 2.3°) and bends
/// gently; a slab parallel to the plane is its noise or another surface (a window behind its
/// frame), and a car side or a wall inside a sloppy road polygon is not a bend.
const MIN_TILT_DEG: f64 = 1.0;
const MAX_TILT_DEG: f64 = 10.0;

/// At most this many pieces of one plane from all its key frames.
pub const MAX_PIECES_IN_ALL: usize = 4;

/// `pieces` (of one plane, from its key frames) without the ones that repeat the plane or an
/// earlier piece (within 1° and 5 cm at the plane's foot), at most [`MAX_PIECES_IN_ALL`].
pub fn distinct(main: &Plane, pieces: &[Plane]) -> Vec<Plane> {
    let foot = -main.d * main.n.into_inner();
    let same = |a: &Plane, b: &Plane| {
        a.n.dot(&b.n) > 1f64.to_radians().cos()
            && (a.signed_distance(&foot.into()) - b.signed_distance(&foot.into())).abs() < 0.05
    };
    let mut kept: Vec<Plane> = Vec::new();
    for p in pieces {
        if kept.len() < MAX_PIECES_IN_ALL && !same(p, main) && !kept.iter().any(|k| same(p, k)) {
            kept.push(*p);
        }
    }
    kept
}

/// Residual along the ray of camera-frame point `x` from `plane` (∞ when the ray misses it).
fn ray_residual(plane: &Plane, x: &Vector3<f64>) -> f64 {
    let a = plane.n.dot(x) / x.z;
    if !(a.abs() > 1e-12 && x.z > 0.0) {
        return f64::INFINITY;
    }
    let zp = -plane.d / a;
    if zp > 0.0 {
        (x.z - zp).abs()
    } else {
        f64::INFINITY
    }
}

/// The pieces (camera frame, facing the camera) of the region `samples` besides `main`, its
/// fitted plane; empty for a region that is one plane.
pub fn surface_pieces(samples: &RegionSamples, main: &Plane, settings: &PropagateSettings, seed: u64) -> Vec<Plane> {
    let n = samples.points.len();
    let need = ((MIN_SHARE * n as f64).ceil() as usize).max(MIN_POINTS);
    let (on_main, mut left): (Vec<Vector3<f64>>, Vec<Vector3<f64>>) =
        samples.points.iter().partition(|x| ray_residual(main, x) <= settings.tolerance(x.z));
    let (cos_max, cos_min) = (MAX_TILT_DEG.to_radians().cos(), MIN_TILT_DEG.to_radians().cos());
    let mut pieces: Vec<Plane> = Vec::new();
    while pieces.len() < MAX_PIECES && left.len() >= need {
        // The depth test is along the ray; RANSAC's is from the plane: the ray tolerance scaled
        // by the angle between the ray and the (nearly shared) normal.
        let tol: Vec<f64> =
            left.iter().map(|x| settings.tolerance(x.z) * (main.n.dot(x).abs() / x.norm()).max(1e-3)).collect();
        let params =
            RansacParams { seed: seed.wrapping_add(pieces.len() as u64), normal_cos_min: 0.0, ..Default::default() };
        let Some(fit) = ransac_plane(&left, Tolerance::PerPoint(&tol), None, &params) else { break };
        let cos = fit.plane.n.dot(&main.n).abs();
        if fit.inliers.len() < need || cos < cos_max || cos > cos_min {
            break;
        }
        let plane = fit.plane.facing_origin();
        // A bend meets the plane inside the region (the crown of a road): pixels on the plane
        // near the fold lie on the piece too. A recess or a step (a window behind its frame, a
        // sidewalk inside a road polygon) is parallel and apart: another surface, not a piece.
        let shared = on_main.iter().filter(|x| ray_residual(&plane, x) <= settings.tolerance(x.z)).count();
        if shared < need / 4 {
            break;
        }
        // Its pixels are the ones the depth test gives it, as propagation will ask.
        let before = left.len();
        left.retain(|x| ray_residual(&plane, x) > settings.tolerance(x.z));
        if before - left.len() < need {
            break;
        }
        pieces.push(plane);
    }
    pieces
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plane(n: Vector3<f64>, d: f64) -> Plane {
        let u = nalgebra::Unit::new_normalize(n);
        Plane { n: u, d: d / n.norm() }
    }

    /// Points on `p` seen from the origin along a grid of rays below the horizon.
    fn road(p: &Plane, xs: std::ops::Range<i32>, samples: &mut RegionSamples) {
        for i in xs {
            for j in 1..60 {
                let ray = Vector3::new(i as f64 * 0.01, 0.05 + j as f64 * 0.01, 1.0);
                let a = p.n.dot(&ray);
                if a < 0.0 {
                    samples.push(ray * (-p.d / a), None);
                }
            }
        }
    }

    #[test]
    fn a_road_with_two_slopes_has_one_piece_and_a_flat_one_none() {
        // Camera 1.6 m above a road (y down); the left half falls away 4° across.
        let right = plane(Vector3::new(0.0, -1.0, 0.0), 1.6);
        let tilt = 4f64.to_radians();
        let left = plane(Vector3::new(tilt.sin(), -tilt.cos(), 0.0), 1.6);
        let settings = PropagateSettings::default();
        let mut flat = RegionSamples::default();
        road(&right, -40..40, &mut flat);
        assert!(surface_pieces(&flat, &right, &settings, 1).is_empty());
        let mut both = RegionSamples::default();
        road(&right, 0..40, &mut both);
        road(&left, -40..0, &mut both);
        let pieces = surface_pieces(&both, &right, &settings, 1);
        assert_eq!(pieces.len(), 1, "{pieces:?}");
        assert!(pieces[0].n.dot(&left.n) > 0.9999 && (pieces[0].d - left.d).abs() < 0.01, "{pieces:?}");
    }

    #[test]
    fn a_wall_inside_a_road_polygon_is_not_a_piece() {
        let ground = plane(Vector3::new(0.0, -1.0, 0.0), 1.6);
        let wall = plane(Vector3::new(1.0, 0.0, 0.0), 3.0);
        let mut s = RegionSamples::default();
        road(&ground, 0..40, &mut s);
        for i in 0..40 {
            for j in 0..40 {
                let ray = Vector3::new(-0.3 - i as f64 * 0.01, -0.2 + j as f64 * 0.01, 1.0);
                let a = wall.n.dot(&ray);
                s.push(ray * (-wall.d / a), None);
            }
        }
        assert!(surface_pieces(&s, &ground, &PropagateSettings::default(), 1).is_empty());
    }
}
