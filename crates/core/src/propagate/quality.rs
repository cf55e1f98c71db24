//! Turning a frame's label map into its records: per-label plane parameters and statistics, and the
//! frame's quality (coverage, residuals, the review flag).
use super::rays::Rays;
use super::source::{FrameInfo, FrameMaps};
use super::PropagateSettings;
use crate::plane::Plane;
use crate::records::{FramePlanes, LabelRecord, Quality};
use crate::sink::FrameResult;
use image::GrayImage;
use std::collections::BTreeMap;

/// One plane of a frame's answer, before numbering.
#[derive(Clone, Debug)]
pub struct Answer {
    pub plane_id: u32,
    pub class: String,
    pub plane_cam: Plane,
    pub plane_world: Plane,
    /// Claimed pixels over predicted visible pixels, when the method predicts visibility.
    pub coverage: Option<f64>,
}

/// Where a frame's answer came from.
#[derive(Clone, Debug, Default)]
pub struct Provenance {
    pub key_stems: Vec<String>,
    /// Signed distance (target − key) to the nearest key frame used.
    pub key_distance: i64,
}

/// Builds the frame's result from `labels` (0 = none, k = `answers[k − 1]`). Labels are renumbered
/// 1..N in ascending plane id; answers without pixels are left out (their coverage stays in the
/// quality record).
pub fn frame_result(
    frame_index: usize,
    info: &FrameInfo,
    maps: &FrameMaps,
    rays: &Rays,
    labels: &[u8],
    answers: &[Answer],
    provenance: Provenance,
    settings: &PropagateSettings,
) -> FrameResult {
    let (w, h) = (maps.width(), maps.height());
    let n = answers.len();
    #[derive(Clone, Default)]
    struct Acc {
        pixels: u64,
        with_depth: u64,
        inliers: u64,
        sq: f64,
        abs_res: f64,
        depth_sum: f64,
    }
    let mut acc = vec![Acc::default(); n];
    let depth = &maps.depth.0.data;
    for r in 0..h {
        let (xs, ys) = rays.row(r);
        for c in 0..w {
            let l = labels[r * w + c] as usize;
            if l == 0 || l > n {
                continue;
            }
            let a = &mut acc[l - 1];
            a.pixels += 1;
            let z = depth[r * w + c] as f64;
            if !(z > 0.0) {
                continue;
            }
            let p = &answers[l - 1].plane_cam;
            let ray = nalgebra::Vector3::new(xs[c] as f64, ys.at(c) as f64, 1.0);
            a.with_depth += 1;
            a.depth_sum += z;
            if let Some(zp) = p.ray_depth(&ray) {
                let res = (z - zp).abs();
                a.abs_res += res;
                if res <= settings.tolerance(z) {
                    a.inliers += 1;
                    let dist = p.signed_distance(&(ray * z).into());
                    a.sq += dist * dist;
                }
            } else {
                a.abs_res += z;
            }
        }
    }
    let mut order: Vec<usize> = (0..n).filter(|&i| acc[i].pixels > 0).collect();
    order.sort_by_key(|&i| answers[i].plane_id);
    order.truncate(255);
    let mut remap = vec![0u8; n + 1];
    let mut records = Vec::with_capacity(order.len());
    for (k, &i) in order.iter().enumerate() {
        remap[i + 1] = (k + 1) as u8;
        let a = &answers[i];
        let s = &acc[i];
        records.push(LabelRecord {
            label: (k + 1) as u32,
            plane_id: a.plane_id,
            class: (!a.class.is_empty()).then(|| a.class.clone()),
            n_world: [a.plane_world.n.x, a.plane_world.n.y, a.plane_world.n.z],
            d_world: a.plane_world.d,
            n_cam: [a.plane_cam.n.x, a.plane_cam.n.y, a.plane_cam.n.z],
            d_cam: a.plane_cam.d,
            pixels: s.pixels,
            inlier_ratio: if s.with_depth > 0 { s.inliers as f64 / s.with_depth as f64 } else { 0.0 },
            rms_m: if s.inliers > 0 { (s.sq / s.inliers as f64).sqrt() } else { 0.0 },
        });
    }
    let mut img = GrayImage::new(w as u32, h as u32);
    for (dst, &l) in img.as_mut().iter_mut().zip(labels) {
        *dst = remap.get(l as usize).copied().unwrap_or(0);
    }
    let total: Acc = acc.iter().fold(Acc::default(), |mut t, a| {
        t.pixels += a.pixels;
        t.with_depth += a.with_depth;
        t.inliers += a.inliers;
        t.abs_res += a.abs_res;
        t.depth_sum += a.depth_sum;
        t
    });
    let mut coverage = BTreeMap::new();
    for a in answers {
        if let Some(c) = a.coverage {
            coverage.insert(a.plane_id, c);
        }
    }
    let mean_res = if total.with_depth > 0 { total.abs_res / total.with_depth as f64 } else { 0.0 };
    let mean_depth = if total.with_depth > 0 { total.depth_sum / total.with_depth as f64 } else { 0.0 };
    let mut reasons = Vec::new();
    let limit = settings.review_residual_m + settings.review_rel * mean_depth;
    if mean_res > limit {
        reasons.push(format!("mean |plane depth − map depth| {mean_res:.3} m > {limit:.3} m"));
    }
    for (id, c) in &coverage {
        if *c < settings.review_min_coverage {
            reasons.push(format!("plane {id} covers {:.0} % of its predicted area", c * 100.0));
        }
    }
    if !answers.is_empty() && total.pixels == 0 {
        reasons.push("no plane pixels".to_string());
    }
    let quality = Quality {
        source_key_frames: provenance.key_stems,
        key_distance: provenance.key_distance,
        planar_fraction: if w * h > 0 { total.pixels as f64 / (w * h) as f64 } else { 0.0 },
        mean_abs_residual_m: mean_res,
        depth_consistent_fraction: if total.with_depth > 0 {
            total.inliers as f64 / total.with_depth as f64
        } else {
            0.0
        },
        coverage,
        review: !reasons.is_empty(),
        review_reasons: reasons,
    };
    let p = &info.cam_from_world;
    let q = p.qvec();
    FrameResult {
        frame_index,
        stem: info.stem.clone(),
        labels: img,
        planes: FramePlanes {
            image: info.name.clone(),
            width: w as u32,
            height: h as u32,
            cam_from_world: Some([q[0], q[1], q[2], q[3], p.translation.x, p.translation.y, p.translation.z]),
            labels: records,
            quality,
        },
    }
}
