//! One frame: the pixel passes that fill the contingency tables and depth sums, then every
//! per-image metric from them.
use super::depth::{plane_depth, predicted_depth, DepthErrors, DepthSums};
use super::dice::{image_dice, plane_dice};
use super::input::{DepthSource, FrameInput};
use super::matching::match_planes;
use super::recall::{best_match_errors, frame_recall, FrameRecall, PairStats};
use super::segmentation::{global_consistency_error, masked, planerecover, SegScores};
use super::EvalOptions;
use crate::plane::Plane;
use nalgebra::DMatrix;
use serde::Serialize;

/// Every per-image number of one frame. Options are `None` where the metric is undefined for the
/// image (no matched plane, no depth, an empty valid mask); the report counts those.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameEval {
    pub stem: String,
    pub width: usize,
    pub height: usize,
    pub key_distance: Option<i64>,
    pub depth_source: DepthSource,
    /// Ground-truth / predicted planes present in the maps, and matched pairs.
    pub gt_planes: usize,
    pub pred_planes: usize,
    pub matched: usize,
    /// Dissertation (§1), with the report's matching.
    pub dice: Option<f64>,
    pub abs_rel: Option<f64>,
    pub orientation_error_rad: Option<f64>,
    /// planeforge's: mean |d_gt − d_pred| over matched pairs, both facing the camera, metres.
    pub offset_error_m: Option<f64>,
    /// PlaneRecover (§2): all pixels, non-planar one more segment.
    pub planerecover_seg: Option<SegScores>,
    pub planerecover_gce: Option<f64>,
    /// PlaneTR / PlaneRecTR: valid mask = ground-truth planar pixels.
    pub planetr_seg: Option<SegScores>,
    /// PlaneRCNN: valid mask = ground-truth depth > 1e-4.
    pub planercnn_seg: Option<SegScores>,
    pub planerecover_depth: Option<DepthErrors>,
    /// `evaluateDepths` on predicted-planar pixels with valid depth, and the fraction of valid
    /// pixels that are predicted planar.
    pub evaluate_depths: Option<DepthErrors>,
    pub evaluate_depths_coverage: Option<f64>,
    pub recall: FrameRecall,
    /// PlaneRecTR best match: mean angle (deg) and offset (mm).
    pub best_match_normal_deg: Option<f64>,
    pub best_match_offset_mm: Option<f64>,
}

/// Labels present in a map, compacted: index 0 is always label 0 (non-planar), then the other
/// labels ascending. Returns (index → label, label → index).
fn compact(data: &[u16]) -> (Vec<u16>, Vec<u16>) {
    let max = data.iter().copied().max().unwrap_or(0) as usize;
    let mut seen = vec![false; max + 1];
    for &v in data {
        seen[v as usize] = true;
    }
    let mut labels = vec![0u16];
    let mut lut = vec![0u16; max + 1];
    for (v, &s) in seen.iter().enumerate().skip(1) {
        if s {
            lut[v] = labels.len() as u16;
            labels.push(v as u16);
        }
    }
    (labels, lut)
}

/// Checks one frame's input; the message says why a frame is skipped.
fn check(f: &FrameInput) -> Result<(), String> {
    let (w, h) = (f.gt.width, f.gt.height);
    if f.pred.width != w || f.pred.height != h {
        return Err(format!(
            "prediction is {}x{} but ground truth is {w}x{h} (use nearest-neighbour resizing to compare)",
            f.pred.width, f.pred.height
        ));
    }
    if f.gt.data.len() != w * h || f.pred.data.len() != w * h {
        return Err(format!("label map data does not hold {w}x{h} pixels"));
    }
    if w * h == 0 {
        return Err("empty label maps".into());
    }
    if let Some(d) = &f.gt_depth {
        if d.len() != w * h {
            return Err(format!("ground-truth depth has {} values, the maps {}", d.len(), w * h));
        }
    }
    if let Some(r) = &f.rays {
        if r.width != w || r.height != h {
            return Err(format!("camera rays are {}x{}, the maps {w}x{h}", r.width, r.height));
        }
    }
    Ok(())
}

fn planes_of(
    labels: &[u16],
    planes: &std::collections::BTreeMap<u16, Plane>,
    side: &str,
) -> Result<Vec<Plane>, String> {
    let mut missing = Vec::new();
    let mut out = Vec::with_capacity(labels.len());
    for &l in &labels[1..] {
        match planes.get(&l) {
            Some(p) => out.push(*p),
            None => missing.push(l.to_string()),
        }
    }
    if missing.is_empty() {
        Ok(out)
    } else {
        Err(format!("{side} label(s) {} have no plane parameters", missing.join(", ")))
    }
}

/// Evaluates one frame; `Err` carries the reason it cannot be scored.
pub fn evaluate_frame(f: &FrameInput, opts: &EvalOptions) -> Result<FrameEval, String> {
    check(f)?;
    let npix = f.gt.width * f.gt.height;
    let (gl, glut) = compact(&f.gt.data);
    let (pl, plut) = compact(&f.pred.data);
    let gt_planes = planes_of(&gl, &f.gt_planes, "ground-truth")?;
    let pred_planes = planes_of(&pl, &f.pred_planes, "predicted")?;
    let (rows, cols) = (gl.len(), pl.len());
    let gidx: Vec<u16> = f.gt.data.iter().map(|&v| glut[v as usize]).collect();
    let pidx: Vec<u16> = f.pred.data.iter().map(|&v| plut[v as usize]).collect();

    // Ground-truth depth: the exact map, else induced by the ground-truth planes.
    let rays = f.rays.as_deref();
    let (depth_source, gt_depth): (DepthSource, Option<Vec<f64>>) = match (&f.gt_depth, rays) {
        (Some(d), Some(_)) => (DepthSource::Map, Some(d.iter().map(|&z| z as f64).collect())),
        (None, Some(r)) => {
            let z = (0..npix)
                .map(|p| match gidx[p] {
                    0 => 0.0,
                    g => plane_depth(&gt_planes[g as usize - 1], &r.data[p]).unwrap_or(0.0),
                })
                .collect();
            (DepthSource::GtPlanes, Some(z))
        }
        _ => (DepthSource::None, None),
    };

    // Pass 1: contingency tables, per-cell depth differences, depth-error sums.
    let mut counts = vec![0u64; rows * cols];
    let mut valid_counts = vec![0u64; rows * cols];
    let mut diff_sum = vec![0.0f64; rows * cols];
    let mut pr_sums = DepthSums::default();
    let mut ev_sums = DepthSums::default();
    let mut valid_pixels = 0u64;
    match (&gt_depth, rays) {
        (Some(depth), Some(r)) => {
            for p in 0..npix {
                let (g, q) = (gidx[p] as usize, pidx[p] as usize);
                let cell = g * cols + q;
                counts[cell] += 1;
                let dg = depth[p];
                let valid = dg > 1e-4;
                valid_pixels += valid as u64;
                valid_counts[cell] += valid as u64;
                if q == 0 || !valid {
                    continue;
                }
                let dp = predicted_depth(&pred_planes[q - 1], &r.data[p]);
                diff_sum[cell] += (dg - dp).abs();
                let (ln_g, ln_p) = (dg.ln(), dp.ln());
                pr_sums.add_planerecover(dg, dp, ln_g, ln_p);
                ev_sums.add_evaluate_depths(dg, dp, ln_g, ln_p);
            }
        }
        _ => {
            for p in 0..npix {
                counts[gidx[p] as usize * cols + pidx[p] as usize] += 1;
            }
        }
    }
    let table = |v: &[u64]| DMatrix::from_fn(rows, cols, |g, q| v[g * cols + q] as f64);
    let counts_m = table(&counts);
    let has_depth = gt_depth.is_some();

    // Dissertation metrics under the chosen matching.
    let dice_m = plane_dice(&counts_m);
    let matches = match_planes(&dice_m, opts.matching);
    let dice = image_dice(&counts_m, &dice_m, &matches);
    let pairs: Vec<(usize, usize)> = matches.iter().enumerate().filter_map(|(i, m)| m.map(|j| (i, j))).collect();
    let mean = |v: &[f64]| (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64);
    let orient: Vec<f64> = pairs
        .iter()
        .map(|&(i, j)| {
            let (a, b) = (gt_planes[i].facing_origin(), pred_planes[j].facing_origin());
            a.n.dot(&b.n).clamp(-1.0, 1.0).acos()
        })
        .collect();
    let offsets: Vec<f64> =
        pairs.iter().map(|&(i, j)| (gt_planes[i].facing_origin().d - pred_planes[j].facing_origin().d).abs()).collect();

    // Pass 2: ABS_REL of each matched pair over its ground-truth plane, with the predicted
    // plane's own depth (not the argmax map).
    let abs_rel = match (&gt_depth, rays, pairs.is_empty()) {
        (Some(depth), Some(r), false) => {
            let mut sum = vec![0.0f64; rows];
            let mut cnt = vec![0u64; rows];
            for p in 0..npix {
                let g = gidx[p] as usize;
                let dg = depth[p];
                if g == 0 || !(dg > 0.0) {
                    continue;
                }
                if let Some(j) = matches[g - 1] {
                    sum[g] += (dg - predicted_depth(&pred_planes[j], &r.data[p])).abs() / dg;
                    cnt[g] += 1;
                }
            }
            let per_pair: Vec<f64> =
                pairs.iter().filter(|&&(i, _)| cnt[i + 1] > 0).map(|&(i, _)| sum[i + 1] / cnt[i + 1] as f64).collect();
            mean(&per_pair)
        }
        _ => None,
    };

    // Valid-mask segmentation variants.
    let rows_sum = |t: &DMatrix<f64>| t.row_iter().map(|r| r.sum()).collect::<Vec<f64>>();
    let cols_sum = |t: &DMatrix<f64>| t.column_iter().map(|c| c.sum()).collect::<Vec<f64>>();
    let planetr_seg = {
        let mut t = counts_m.clone();
        t.row_mut(0).fill(0.0);
        masked(&t, &rows_sum(&t), &cols_sum(&t))
    };
    let (planercnn_seg, diffs) = if has_depth {
        let tv = table(&valid_counts);
        let seg = masked(&tv, &rows_sum(&counts_m), &cols_sum(&counts_m));
        let m = rows - 1;
        let n = cols - 1;
        let tr = DMatrix::from_fn(m, n, |i, j| {
            let c = (i + 1) * cols + j + 1;
            if valid_counts[c] > 0 {
                diff_sum[c] / valid_counts[c] as f64
            } else {
                1.0
            }
        });
        let rc = DMatrix::from_fn(m, n, |i, j| {
            let c = (i + 1) * cols + j + 1;
            if counts[c] > 0 {
                diff_sum[c] / counts[c] as f64
            } else {
                1e6
            }
        });
        (seg, Some((tr, rc)))
    } else {
        (None, None)
    };

    let recall = frame_recall(&PairStats {
        counts: &counts_m,
        diff_tr: diffs.as_ref().map(|d| &d.0),
        diff_rcnn: diffs.as_ref().map(|d| &d.1),
        gt_planes: &gt_planes,
        pred_planes: &pred_planes,
    });
    let best = best_match_errors(&gt_planes, &pred_planes);

    Ok(FrameEval {
        stem: f.stem.clone(),
        width: f.gt.width,
        height: f.gt.height,
        key_distance: f.key_distance,
        depth_source,
        gt_planes: rows - 1,
        pred_planes: cols - 1,
        matched: pairs.len(),
        dice,
        abs_rel,
        orientation_error_rad: mean(&orient),
        offset_error_m: mean(&offsets),
        planerecover_seg: planerecover(&counts_m),
        planerecover_gce: global_consistency_error(&counts_m),
        planetr_seg,
        planercnn_seg,
        planerecover_depth: pr_sums.finish(),
        evaluate_depths: ev_sums.finish(),
        evaluate_depths_coverage: (has_depth && valid_pixels > 0)
            .then(|| ev_sums.finish().map_or(0, |e| e.pixels) as f64 / valid_pixels as f64),
        recall,
        best_match_normal_deg: best.map(|b| b.0),
        best_match_offset_mm: best.map(|b| b.1),
    })
}
