//! Turning a frame's label map into its records: per-label plane parameters and statistics, and the
//! frame's quality (coverage, residuals, the review flag).
use super::lanes::f32s;
use super::rays::{Rays, RowY};
use super::source::{FrameInfo, FrameMaps};
use super::PropagateSettings;
use crate::plane::Plane;
use crate::records::{FramePlanes, LabelRecord, Quality};
use crate::sink::FrameResult;
use image::GrayImage;
use std::collections::BTreeMap;
use wide::f32x8;

/// One plane of a frame's answer, before numbering.
#[derive(Clone, Debug)]
pub struct Answer {
    pub plane_id: u32,
    pub class: String,
    pub plane_cam: Plane,
    pub plane_world: Plane,
    /// Claimed pixels over predicted visible pixels, when the method predicts visibility.
    pub coverage: Option<f64>,
    /// Where the plane's parameters came from (empty: not known).
    pub fit_source: String,
    /// Pixels claimed without depth of their own.
    pub filled: u64,
    /// Of `filled`, the pixels the image decided (see `holes`).
    pub filled_by_image: u64,
    /// Pixels whose depth lies behind the plane where the plane encloses them (see `through`).
    pub seen_through: u64,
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
    // The labelled runs (pixel index, length, label), to write the renumbered image run by run.
    let mut runs: Vec<(u32, u32, u8)> = Vec::new();
    let depth = &maps.depth.0.data;
    let (rel, abs) = (settings.depth_rel, settings.depth_abs_m);
    for r in 0..h {
        let (xs, ys) = rays.row(r);
        let lrow = &labels[r * w..(r + 1) * w];
        let drow = &depth[r * w..(r + 1) * w];
        // A run of one label is summed in locals first: summing each pixel straight into its
        // label's slot makes every pixel wait for the previous one's store.
        let mut c = 0;
        while c < w {
            let l = lrow[c] as usize;
            let start = c;
            while c < w && lrow[c] as usize == l {
                c += 1;
            }
            if l == 0 || l > n {
                continue;
            }
            runs.push(((r * w + start) as u32, (c - start) as u32, l as u8));
            let p = &answers[l - 1].plane_cam;
            let mut run = Acc { pixels: (c - start) as u64, ..Acc::default() };
            // Eight pixels at a time in f32 (every labelled pixel of every frame passes here), the
            // few left over one by one.
            let mut cc = start;
            {
                let (nx, ny, nz, d) = (p.n.x as f32, p.n.y as f32, p.n.z as f32, p.d as f32);
                let (n0, n1, n2, dv, md) =
                    (f32x8::splat(nx), f32x8::splat(ny), f32x8::splat(nz), f32x8::splat(d), f32x8::splat(-d));
                let (zero, tiny, relv, absv) =
                    (f32x8::ZERO, f32x8::splat(1e-12), f32x8::splat(rel as f32), f32x8::splat(abs as f32));
                let (mut depth_sum, mut abs_res, mut sq) = (f32x8::ZERO, f32x8::ZERO, f32x8::ZERO);
                let (mut with_depth, mut inliers) = (0u64, 0u64);
                let load = f32s;
                while cc + 8 <= c {
                    let z = load(drow, cc);
                    let y = match ys {
                        RowY::Const(y) => f32x8::splat(y),
                        RowY::PerPixel(yr) => load(yr, cc),
                    };
                    let a = n0 * load(xs, cc) + n1 * y + n2;
                    let zp = md / a;
                    let valid = z.simd_gt(zero);
                    let hit = valid & a.abs().simd_ge(tiny) & zp.simd_gt(zero);
                    let res = hit.select((z - zp).abs(), z);
                    let inlier = hit & res.simd_le(relv * z + absv);
                    // Signed distance of the point z·ray to the plane.
                    let dist = a * z + dv;
                    with_depth += valid.to_bitmask().count_ones() as u64;
                    inliers += inlier.to_bitmask().count_ones() as u64;
                    depth_sum += valid.select(z, zero);
                    abs_res += valid.select(res, zero);
                    sq += inlier.select(dist * dist, zero);
                    cc += 8;
                }
                run.with_depth = with_depth;
                run.inliers = inliers;
                run.depth_sum = depth_sum.reduce_add() as f64;
                run.abs_res = abs_res.reduce_add() as f64;
                run.sq = sq.reduce_add() as f64;
            }
            let (nx, ny, nz, d) = (p.n.x, p.n.y, p.n.z, p.d);
            for cc in cc..c {
                let z = drow[cc] as f64;
                if !(z > 0.0) {
                    continue;
                }
                run.with_depth += 1;
                run.depth_sum += z;
                let a = nx * xs[cc] as f64 + ny * ys.at(cc) as f64 + nz;
                let zp = -d / a;
                if a.abs() < 1e-12 || !(zp > 0.0) {
                    run.abs_res += z;
                    continue;
                }
                let res = (z - zp).abs();
                run.abs_res += res;
                if res <= rel * z + abs {
                    run.inliers += 1;
                    let dist = a * z + d;
                    run.sq += dist * dist;
                }
            }
            let t = &mut acc[l - 1];
            t.pixels += run.pixels;
            t.with_depth += run.with_depth;
            t.inliers += run.inliers;
            t.sq += run.sq;
            t.abs_res += run.abs_res;
            t.depth_sum += run.depth_sum;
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
    let buf: &mut [u8] = img.as_mut();
    for &(i, len, l) in &runs {
        buf[i as usize..(i + len) as usize].fill(remap[l as usize]);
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
    let (mut filled, mut by_image, mut fit_source) = (BTreeMap::new(), BTreeMap::new(), BTreeMap::new());
    let mut through = BTreeMap::new();
    for (i, a) in answers.iter().enumerate() {
        if let Some(c) = a.coverage {
            coverage.insert(a.plane_id, c);
        }
        if acc[i].pixels > 0 {
            if a.filled > 0 {
                filled.insert(a.plane_id, a.filled);
            }
            if a.filled_by_image > 0 {
                by_image.insert(a.plane_id, a.filled_by_image);
            }
            if a.seen_through > 0 {
                through.insert(a.plane_id, a.seen_through);
            }
            if !a.fit_source.is_empty() {
                fit_source.insert(a.plane_id, a.fit_source.clone());
            }
        }
    }
    let filled_total: u64 = filled.values().sum();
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
        filled_fraction: if w * h > 0 { filled_total as f64 / (w * h) as f64 } else { 0.0 },
        filled,
        filled_by_image: by_image,
        seen_through: through,
        fit_source,
        key_changes: None,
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
