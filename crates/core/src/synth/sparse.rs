//! The sparse model: surface points seen in several nearby frames, as sequential matching
//! finds them. Each point is observed where it projects in the true cameras (plus keypoint
//! noise) in every frame of a window that sees it unoccluded; the model's point is then
//! re-triangulated from the noisy poses and observations, so reprojection errors are what the
//! noise makes them, as after bundle adjustment.
use super::hash::{gauss3, stream, unit3};
use super::render::{sample, View, World};
use super::rig::Rig;
use crate::error::Result;
use nalgebra::{Matrix3, Point3, Vector2, Vector3};
use planeforge_colmap::{Camera, Image, Point2D, Point3D, Pose, Reconstruction, TrackElement};
use rayon::prelude::*;

/// Frames on either side of a point's source frame in which it may be matched.
const WINDOW: usize = 12;
/// Points seeded per frame (before visibility filtering), for a 1280×720 image.
const SEEDS_PER_FRAME: f64 = 160.0;
/// Farthest matched point, metres.
const MAX_RANGE: f64 = 70.0;
/// Observations reprojecting worse than this are dropped, as COLMAP's mapper filters them.
const MAX_ERROR_PX: f64 = 4.0;

struct Track {
    world: Point3<f64>,
    rgb: [u8; 3],
    /// (frame, observed pixel, exact pixel)
    obs: Vec<(usize, Vector2<f64>, Vector2<f64>)>,
}

fn project(camera: &Camera, pose: &Pose, x: &Point3<f64>) -> Option<Vector2<f64>> {
    let pc = pose.transform(x);
    if pc.z < 0.1 {
        return None;
    }
    camera.project(&pc.coords).ok()
}

/// Linear triangulation (closest point to all viewing rays) refined by Gauss–Newton on the
/// reprojection error.
fn triangulate(camera: &Camera, poses: &[Pose], obs: &[(usize, Vector2<f64>)], start: Point3<f64>) -> Point3<f64> {
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for (f, px) in obs {
        let Ok(ray) = camera.unproject(px) else { continue };
        let pose = &poses[*f];
        let d = (pose.rotation.inverse() * ray).normalize();
        let c = pose.center().coords;
        let p = Matrix3::identity() - d * d.transpose();
        a += p;
        b += p * c;
    }
    let mut x = a.try_inverse().map(|inv| Point3::from(inv * b)).unwrap_or(start);
    let cost = |x: &Point3<f64>| -> f64 {
        obs.iter().map(|(f, px)| project(camera, &poses[*f], x).map_or(1e12, |p| (p - px).norm_squared())).sum()
    };
    let mut best = cost(&x);
    for _ in 0..6 {
        let mut jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        for (f, px) in obs {
            let Some(p0) = project(camera, &poses[*f], &x) else { continue };
            let r = p0 - px;
            let step = 1e-6 * (1.0 + x.coords.norm());
            let mut j = nalgebra::Matrix2x3::zeros();
            for k in 0..3 {
                let mut xp = x;
                xp[k] += step;
                let mut xm = x;
                xm[k] -= step;
                if let (Some(a), Some(b)) = (project(camera, &poses[*f], &xp), project(camera, &poses[*f], &xm)) {
                    j.set_column(k, &((a - b) / (2.0 * step)));
                }
            }
            jtj += j.transpose() * j;
            jtr += j.transpose() * r;
        }
        let Some(inv) = jtj.try_inverse() else { break };
        let next = x - inv * jtr;
        let c = cost(&next);
        if !(c < best) {
            break;
        }
        best = c;
        x = next;
    }
    x
}

/// The noisy model (model units: metres / `metres_per_unit`) and the true metric model.
pub struct Sparse {
    pub model: Reconstruction,
    pub truth: Reconstruction,
}

#[allow(clippy::too_many_arguments)]
pub fn build(
    world: &World,
    rig: &Rig,
    names: &[String],
    truth: &[Pose],
    noisy: &[Pose],
    metres_per_unit: f64,
    pixel_sigma: f64,
    seed: u64,
) -> Result<Sparse> {
    let n = truth.len();
    let camera = &rig.camera;
    let (w, h) = (rig.width as f64, rig.height as f64);
    let seeds = ((SEEDS_PER_FRAME * (w * h / (1280.0 * 720.0)).sqrt()).round() as usize).max(20);
    let per_frame: Vec<Vec<Track>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let key = stream(seed, 0x5a2e, i as u64);
            let view = View::new(&truth[i], i, seed);
            let mut out = Vec::new();
            for k in 0..seeds as i64 {
                let col = ((unit3(key, k, 0, 0) * w) as usize).min(rig.width - 1);
                let row = ((unit3(key, k, 1, 0) * h) as usize).min(rig.height - 1);
                let ray = rig.rays[row * rig.width + col];
                let c = truth[i].center();
                let dir = truth[i].rotation.inverse() * ray;
                let Some(hit) = world.trace(&c, &dir) else { continue };
                if hit.t * dir.norm() > MAX_RANGE {
                    continue;
                }
                let x = c + dir * hit.t;
                let s = sample(world, rig, &view, col, row);
                let mut obs = Vec::new();
                for j in i.saturating_sub(WINDOW)..(i + WINDOW + 1).min(n) {
                    let Some(px) = project(camera, &truth[j], &x) else { continue };
                    if px.x < 0.0 || px.y < 0.0 || px.x >= w || px.y >= h {
                        continue;
                    }
                    let cj = truth[j].center();
                    let d = x - cj;
                    if d.norm() > MAX_RANGE {
                        continue;
                    }
                    // Unoccluded: the first surface along the ray is the point itself.
                    match world.trace(&cj, &d) {
                        Some(hj) if hj.t > 1.0 - 1e-6 && (hj.normal.dot(&d) / d.norm()).abs() > 0.15 => {}
                        _ => continue,
                    }
                    let jitter = Vector2::new(
                        gauss3(key, k, j as i64, 10) * pixel_sigma,
                        gauss3(key, k, j as i64, 11) * pixel_sigma,
                    );
                    let seen = px + jitter;
                    let seen = Vector2::new(seen.x.clamp(0.0, w - 1e-6), seen.y.clamp(0.0, h - 1e-6));
                    obs.push((j, seen, px));
                }
                if obs.len() >= 2 {
                    out.push(Track { world: x, rgb: s.rgb, obs });
                }
            }
            out
        })
        .collect();
    let tracks: Vec<Track> = per_frame.into_iter().flatten().collect();

    let scaled = |p: &Pose| Pose { rotation: p.rotation, translation: p.translation / metres_per_unit };
    let mut model = Reconstruction::default();
    let mut gt = Reconstruction::default();
    model.cameras.insert(camera.id, camera.clone());
    gt.cameras.insert(camera.id, camera.clone());
    for (i, name) in names.iter().enumerate() {
        let id = i as u32 + 1;
        model.images.insert(
            id,
            Image { id, cam_from_world: scaled(&noisy[i]), camera_id: camera.id, name: name.clone(), points2d: vec![] },
        );
        gt.images.insert(
            id,
            Image { id, cam_from_world: truth[i], camera_id: camera.id, name: name.clone(), points2d: vec![] },
        );
    }
    // Triangulate from the noisy poses; drop observations the result explains badly and points
    // left with fewer than two.
    let exact = pixel_sigma == 0.0 && noisy == truth;
    let refined: Vec<Option<(Track, Point3<f64>)>> = tracks
        .into_par_iter()
        .map(|mut t| {
            if exact {
                let x = t.world;
                return Some((t, x));
            }
            for _ in 0..2 {
                let obs: Vec<(usize, Vector2<f64>)> = t.obs.iter().map(|(f, seen, _)| (*f, *seen)).collect();
                let x = triangulate(camera, noisy, &obs, t.world);
                let before = t.obs.len();
                t.obs.retain(|(f, seen, _)| {
                    project(camera, &noisy[*f], &x).is_some_and(|p| (p - seen).norm() <= MAX_ERROR_PX)
                });
                if t.obs.len() < 2 {
                    return None;
                }
                if t.obs.len() == before {
                    return Some((t, x));
                }
            }
            let obs: Vec<(usize, Vector2<f64>)> = t.obs.iter().map(|(f, seen, _)| (*f, *seen)).collect();
            let x = triangulate(camera, noisy, &obs, t.world);
            let ok = t
                .obs
                .iter()
                .all(|(f, seen, _)| project(camera, &noisy[*f], &x).is_some_and(|p| (p - seen).norm() <= MAX_ERROR_PX));
            ok.then_some((t, x))
        })
        .collect();
    let (tracks, triangulated): (Vec<Track>, Vec<Point3<f64>>) = refined.into_iter().flatten().unzip();
    for (k, (t, x)) in tracks.iter().zip(&triangulated).enumerate() {
        let id = k as u64 + 1;
        let mut track = Vec::new();
        let mut gt_track = Vec::new();
        let mut err = 0.0;
        for (f, seen, exact) in &t.obs {
            let image_id = *f as u32 + 1;
            let img = model.images.get_mut(&image_id).expect("image inserted above");
            track.push(TrackElement { image_id, point2d_idx: img.points2d.len() as u32 });
            img.points2d.push(Point2D { xy: *seen, point3d_id: Some(id) });
            if let Some(p) = project(camera, &noisy[*f], x) {
                err += (p - seen).norm();
            }
            let img = gt.images.get_mut(&image_id).expect("image inserted above");
            gt_track.push(TrackElement { image_id, point2d_idx: img.points2d.len() as u32 });
            img.points2d.push(Point2D { xy: *exact, point3d_id: Some(id) });
        }
        let error = err / t.obs.len() as f64;
        model.points3d.insert(id, Point3D { id, xyz: x.coords / metres_per_unit, rgb: t.rgb, error, track });
        gt.points3d.insert(id, Point3D { id, xyz: t.world.coords, rgb: t.rgb, error: 0.0, track: gt_track });
    }
    // Keypoints that matched nothing, as every real image has.
    for (i, img) in model.images.values_mut().enumerate() {
        let key = stream(seed, 0x7e2f, i as u64);
        let extra = img.points2d.len() * 3 / 10;
        for k in 0..extra as i64 {
            let xy = Vector2::new(unit3(key, k, 0, 0) * w, unit3(key, k, 1, 0) * h);
            img.points2d.push(Point2D { xy, point3d_id: None });
        }
    }
    Ok(Sparse { model, truth: gt })
}
