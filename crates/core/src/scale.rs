//! Metric scale. COLMAP reconstructions have an arbitrary scale; planeforge's outputs are metric.
//! Three ways to know it (`[scale]` in planeforge.toml, exactly one):
//! - `factor`: metres per model unit, given;
//! - `camera_height`: the road plane is fitted in the key frames (the plane labelled `road`, else the
//!   largest near-horizontal labelled plane below the camera) and the camera's height above it,
//!   in model units, is matched to the given height in metres (median over key frames);
//! - `poses`: a COLMAP model with metric poses of the same images (matched by name); the camera
//!   centres are aligned by a similarity (Umeyama), and the outputs are expressed in that model's
//!   world frame.
use crate::error::{Error, Result};
use crate::fit::{fit_region, FitSettings};
use crate::labels::raster::{labelled_planes, rasterise};
use crate::propagate::keys::KeyFrameLabels;
use crate::propagate::source::scale_depth;
use crate::scene::Scene;
use crate::settings::ScaleSettings;
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use planeforge_colmap::{Pose, Reconstruction};
use std::collections::HashMap;
use std::path::Path;

/// Model units → metres: X_metric = s·R·X_model + t (R = I, t = 0 unless aligned to known poses).
#[derive(Clone, Debug, PartialEq)]
pub struct Metric {
    pub metres_per_unit: f64,
    /// Rotation and translation of the alignment to a metric reference frame, when there is one.
    pub alignment: Option<(UnitQuaternion<f64>, Vector3<f64>)>,
    /// How the scale was found, for reports.
    pub source: String,
}

impl Metric {
    pub fn identity() -> Metric {
        Metric::factor(1.0, "model units (no scale given)")
    }

    pub fn factor(metres_per_unit: f64, source: &str) -> Metric {
        Metric { metres_per_unit, alignment: None, source: source.to_string() }
    }

    /// Metric `cam_from_world` for a model-unit `cam_from_world`. With X_ref = s·R·X + t and
    /// X_cam = R_c·X + t_c: metric camera coordinates s·X_cam = R_c·Rᵀ·(X_ref − t) + s·t_c.
    pub fn pose(&self, cam_from_model: &Pose) -> Pose {
        let s = self.metres_per_unit;
        match &self.alignment {
            None => Pose { rotation: cam_from_model.rotation, translation: cam_from_model.translation * s },
            Some((r, t)) => {
                let rotation = cam_from_model.rotation * r.inverse();
                Pose { rotation, translation: cam_from_model.translation * s - (rotation * t) }
            }
        }
    }
}

/// Resolves `[scale]`. `fallback` is the scene's own scale (used when nothing is configured).
/// Returns the metric and notes for the user.
pub fn resolve(
    scene: &Scene,
    settings: &ScaleSettings,
    project_dir: &Path,
    keys: &[KeyFrameLabels],
    fit: &FitSettings,
) -> Result<(Metric, Vec<String>)> {
    let set = [settings.factor.is_some(), settings.camera_height.is_some(), settings.poses.is_some()];
    if set.iter().filter(|&&b| b).count() > 1 {
        return Err(Error::Invalid("[scale]: set only one of factor, camera_height and poses".to_string()));
    }
    let mut notes = Vec::new();
    if let Some(f) = settings.factor {
        if !(f.is_finite() && f > 0.0) {
            return Err(Error::Invalid(format!("[scale] factor must be a positive number, got {f}")));
        }
        return Ok((Metric::factor(f, "scale.factor"), notes));
    }
    if let Some(h) = settings.camera_height {
        if !(h.is_finite() && h > 0.0) {
            return Err(Error::Invalid(format!("[scale] camera_height must be a positive number of metres, got {h}")));
        }
        let (metric, mut n) = from_camera_height(scene, keys, fit, h)?;
        notes.append(&mut n);
        return Ok((metric, notes));
    }
    if let Some(p) = &settings.poses {
        let path = if p.is_absolute() { p.clone() } else { project_dir.join(p) };
        let reference = Reconstruction::read(&path)?;
        let metric = from_poses(scene, &reference, &path)?;
        notes.push(format!(
            "scale from {} poses matched by name: {:.6} m per model unit",
            path.display(),
            metric.metres_per_unit
        ));
        return Ok((metric, notes));
    }
    if scene.scale != 1.0 {
        return Ok((Metric::factor(scene.scale, "scene scale"), notes));
    }
    notes.push("no [scale] given: outputs are in model units, not metres".to_string());
    Ok((Metric::identity(), notes))
}

/// Height of the camera above the road plane of each key frame (model units).
pub fn road_heights(scene: &Scene, keys: &[KeyFrameLabels], fit: &FitSettings, scale: f64) -> Vec<(usize, f64)> {
    let mut out = Vec::new();
    for key in keys {
        let Ok(Some(mut depth)) = scene.depth(key.frame) else { continue };
        // Fit in metres under the current guess so that the metric thresholds mean what they say.
        scale_depth(&mut depth, scale);
        let normals = scene.normals(key.frame).ok().flatten().filter(|n| n.width() == depth.width());
        let camera = scene.camera_for_map(key.frame, depth.width(), depth.height());
        let planes = labelled_planes(&key.file);
        let mut best: Option<(bool, usize, f64)> = None; // (is_road_class, labelled pixels, height)
        for lp in &planes {
            let mask = rasterise(lp, key.file.image_width, key.file.image_height, depth.width(), depth.height());
            let Ok(fitted) = fit_region(&mask, &depth, normals.as_ref(), &camera, 1.0, fit) else { continue };
            let p = fitted.plane_cam.facing_origin();
            // Camera y points down: a road below the camera has its normal pointing up (−y) to it.
            let horizontal = -p.n.y >= (20f64).to_radians().cos();
            let is_road = lp.class.eq_ignore_ascii_case("road");
            if !(is_road || horizontal) {
                continue;
            }
            let cand = (is_road, fitted.labelled, p.d);
            if best.is_none_or(|b| (cand.0, cand.1) > (b.0, b.1)) {
                best = Some(cand);
            }
        }
        if let Some((_, _, h)) = best {
            if h > 0.0 {
                out.push((key.frame, h / scale));
            }
        }
    }
    out
}

fn from_camera_height(
    scene: &Scene,
    keys: &[KeyFrameLabels],
    fit: &FitSettings,
    height_m: f64,
) -> Result<(Metric, Vec<String>)> {
    // Two rounds: fit with a unit guess, then again with the scale it gives, so that the metric
    // fit thresholds apply to metric depths.
    let mut scale = if scene.scale > 0.0 { scene.scale } else { 1.0 };
    let mut heights = Vec::new();
    for _ in 0..2 {
        heights = road_heights(scene, keys, fit, scale);
        let Some(h) = median(heights.iter().map(|x| x.1).collect()) else {
            return Err(Error::Invalid(
                "[scale] camera_height: no key frame has a road plane (a plane labelled \"road\" or a \
                 near-horizontal plane below the camera) that could be fitted"
                    .to_string(),
            ));
        };
        scale = height_m / h;
    }
    let notes = vec![format!(
        "scale from camera height {height_m} m over the road in {} key frame(s): {scale:.6} m per model unit",
        heights.len()
    )];
    Ok((Metric::factor(scale, "scale.camera_height"), notes))
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 { v[n / 2] } else { 0.5 * (v[n / 2 - 1] + v[n / 2]) })
}

fn from_poses(scene: &Scene, reference: &Reconstruction, path: &Path) -> Result<Metric> {
    let by_name: HashMap<&str, &Pose> =
        reference.images.values().map(|i| (i.name.as_str(), &i.cam_from_world)).collect();
    let mut src = Vec::new();
    let mut dst = Vec::new();
    let mut rot_pairs = Vec::new();
    for f in &scene.frames {
        if let Some(p) = by_name.get(f.name.as_str()) {
            src.push(f.cam_from_world.center().coords);
            dst.push(p.center().coords);
            rot_pairs.push((f.cam_from_world.rotation, p.rotation));
        }
    }
    if src.len() < 2 {
        return Err(Error::format(
            path,
            format!("only {} image name(s) in common with the scene; at least 2 are needed", src.len()),
        ));
    }
    let sim = align_similarity(&src, &dst, &rot_pairs)
        .ok_or_else(|| Error::format(path, "camera centres do not fix a scale (all at one place?)"))?;
    Ok(Metric { metres_per_unit: sim.0, alignment: Some((sim.1, sim.2)), source: "scale.poses".to_string() })
}

/// Similarity dst ≈ s·R·src + t. Umeyama's closed form when the centres span more than a line;
/// for a straight drive (centres nearly collinear, rotation about the line undetermined) the
/// rotation comes from the camera orientations (R = R_refᵀ·R_model, averaged) and s, t from the
/// centres by least squares.
pub fn align_similarity(
    src: &[Vector3<f64>],
    dst: &[Vector3<f64>],
    rotations: &[(UnitQuaternion<f64>, UnitQuaternion<f64>)],
) -> Option<(f64, UnitQuaternion<f64>, Vector3<f64>)> {
    let n = src.len();
    if n < 2 || dst.len() != n {
        return None;
    }
    let ms = src.iter().sum::<Vector3<f64>>() / n as f64;
    let md = dst.iter().sum::<Vector3<f64>>() / n as f64;
    let mut cov = Matrix3::zeros();
    let mut var_s = 0.0;
    for (a, b) in src.iter().zip(dst) {
        cov += (b - md) * (a - ms).transpose();
        var_s += (a - ms).norm_squared();
    }
    cov /= n as f64;
    var_s /= n as f64;
    if !(var_s > 0.0) {
        return None;
    }
    let svd = cov.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let sv = svd.singular_values;
    let well_spread = sv[1] > 1e-3 * sv[0];
    let r = if well_spread && n >= 3 {
        let mut sgn = Matrix3::identity();
        if (u.determinant() * v_t.determinant()) < 0.0 {
            sgn[(2, 2)] = -1.0;
        }
        let r = u * sgn * v_t;
        let s = (sv[0] * sgn[(0, 0)] + sv[1] * sgn[(1, 1)] + sv[2] * sgn[(2, 2)]) / var_s;
        let rq = UnitQuaternion::from_matrix(&r);
        let t = md - s * (rq * ms);
        return (s > 0.0).then_some((s, rq, t));
    } else {
        // Chordal mean of the per-camera rotations.
        let mut m = Matrix3::zeros();
        for (model, reference) in rotations {
            m += (reference.inverse() * model).to_rotation_matrix().into_inner();
        }
        let svd = m.svd(true, true);
        let (u, v_t) = (svd.u?, svd.v_t?);
        let mut sgn = Matrix3::identity();
        if (u.determinant() * v_t.determinant()) < 0.0 {
            sgn[(2, 2)] = -1.0;
        }
        UnitQuaternion::from_matrix(&(u * sgn * v_t))
    };
    let mut num = 0.0;
    for (a, b) in src.iter().zip(dst) {
        num += (b - md).dot(&(r * (a - ms)));
    }
    let s = num / (var_s * n as f64);
    let t = md - s * (r * ms);
    (s > 0.0 && s.is_finite()).then_some((s, r, t))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    fn random_pose(i: usize) -> Pose {
        let a = i as f64;
        let rotation = UnitQuaternion::from_euler_angles(0.1 * a.sin(), 0.3 + 0.05 * a, -0.2 * a.cos());
        Pose { rotation, translation: Vector3::new(a.cos() * 2.0, 0.5 * a, a.sin()) }
    }

    #[test]
    fn metric_pose_matches_transformed_points() {
        let s = 3.7;
        let r = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1);
        let t = Vector3::new(1.0, -4.0, 2.5);
        let metric = Metric { metres_per_unit: s, alignment: Some((r, t)), source: String::new() };
        let pose = random_pose(3);
        let x_model = Point3::new(0.4, -1.2, 5.0);
        let x_ref = Point3::from(s * (r * x_model.coords) + t);
        let cam_model = pose.transform(&x_model);
        let cam_metric = metric.pose(&pose).transform(&x_ref);
        assert!((cam_metric.coords - s * cam_model.coords).norm() < 1e-9);
    }

    #[test]
    fn similarity_is_recovered_for_spread_and_collinear_centres() {
        let s = 0.25;
        let r = UnitQuaternion::from_euler_angles(0.2, 0.7, -0.4);
        let t = Vector3::new(10.0, 3.0, -2.0);
        for collinear in [false, true] {
            let mut src = Vec::new();
            let mut dst = Vec::new();
            let mut rots = Vec::new();
            for i in 0..12 {
                let pose = random_pose(i);
                let c = if collinear { Vector3::new(i as f64, 0.0, 0.0) } else { pose.center().coords };
                src.push(c);
                dst.push(s * (r * c) + t);
                // Reference rotation of the same camera: R_ref = R_model·Rᵀ.
                rots.push((pose.rotation, pose.rotation * r.inverse()));
            }
            let (s2, r2, t2) = align_similarity(&src, &dst, &rots).expect("alignment");
            assert!((s2 - s).abs() < 1e-9, "collinear={collinear}: s {s2}");
            assert!(r2.angle_to(&r) < 1e-9, "collinear={collinear}: rotation off by {}", r2.angle_to(&r));
            assert!((t2 - t).norm() < 1e-7, "collinear={collinear}: t {t2}");
        }
    }
}
