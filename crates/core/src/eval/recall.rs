//! Plane and pixel recall of the ScanNet benchmark line (metrics.md §3): depth recall as in
//! PlaneAE/PlaneTR (§3.1) and PlaneRCNN (§3.3, with AP), normal recall (§3.4), offset recall and
//! PlaneRecTR's best-match errors (§3.5). Everything here is one image; pooling is in `report`.
use super::matching::max_weight_assignment;
use crate::plane::Plane;
use nalgebra::{DMatrix, Vector3};
use serde::Serialize;

/// Depth thresholds 0, 0.05, …, 0.60 m (13; hit if diff ≤ t).
pub fn depth_thresholds() -> Vec<f64> {
    (0..13).map(|k| k as f64 * 0.05).collect()
}
/// Normal thresholds 0, 2.5, …, 30° (13; hit if angle < t).
pub fn normal_thresholds() -> Vec<f64> {
    (0..13).map(|k| k as f64 * 2.5).collect()
}
/// Offset thresholds 0, 25, …, 300 mm (13; hit if error < t).
pub fn offset_thresholds() -> Vec<f64> {
    (0..13).map(|k| k as f64 * 25.0).collect()
}
/// PlaneRCNN's depth thresholds 0, 0.05, …, 1.00 m (21; hit if diff ≤ t).
pub fn planercnn_thresholds() -> Vec<f64> {
    (0..21).map(|k| k as f64 * 0.05).collect()
}
/// PlaneRCNN's AP depth thresholds (m; correct if diff < t and IoU > 0.5).
pub const AP_THRESHOLDS: [f64; 4] = [0.2, 0.3, 0.6, 0.9];

/// One image's recall statistics: hit counts for the pooled per-plane curves, ratios for the
/// per-image ones. `None` where the image has no ground-truth plane or no depth.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FrameRecall {
    pub gt_planes: usize,
    pub depth_plane_hits: Option<Vec<u32>>,
    pub depth_pixel: Option<Vec<f64>>,
    pub normal_plane_hits: Vec<u32>,
    pub normal_pixel: Option<Vec<f64>>,
    pub offset_plane_hits: Vec<u32>,
    pub offset_pixel: Option<Vec<f64>>,
    pub planercnn_plane: Option<Vec<f64>>,
    pub planercnn_pixel: Option<Vec<f64>>,
    pub planercnn_ap: Option<Vec<f64>>,
}

/// Per-pair inputs, planes only (row/column i ↔ compact plane i + 1 of the contingency table).
pub struct PairStats<'a> {
    /// Full-image contingency table including row and column 0 (non-planar).
    pub counts: &'a DMatrix<f64>,
    /// PlaneTR's diff_ij: mean |D_gt − D̂| over G_i ∩ P_j (pixels with valid GT depth); 1 when
    /// empty. None without depth.
    pub diff_tr: Option<&'a DMatrix<f64>>,
    /// PlaneRCNN's diff_ij: Σ over the intersection with |D_gt − D̂| = 0 where GT depth is
    /// invalid, divided by I_ij; 10⁶ when empty.
    pub diff_rcnn: Option<&'a DMatrix<f64>>,
    pub gt_planes: &'a [Plane],
    pub pred_planes: &'a [Plane],
}

/// n/d-form direction: the unit normal pointing away from the camera (p = −n/d for n·X + d = 0),
/// the orientation every method in §3 compares.
fn away_normal(p: &Plane) -> Vector3<f64> {
    p.facing_origin().n.into_inner() * -1.0
}

/// Angle between two planes' n/d directions, degrees (clipped cosine).
pub fn normal_angle_deg(a: &Plane, b: &Plane) -> f64 {
    away_normal(a).dot(&away_normal(b)).clamp(-1.0, 1.0).acos().to_degrees()
}

/// |1/‖p_a‖ − 1/‖p_b‖| in millimetres, i.e. the difference of the camera-to-plane distances.
pub fn offset_error_mm(a: &Plane, b: &Plane) -> f64 {
    (a.d.abs() - b.d.abs()).abs() * 1000.0
}

pub fn frame_recall(s: &PairStats) -> FrameRecall {
    let c = s.counts;
    let m = c.nrows() - 1;
    let n = c.ncols() - 1;
    let a: Vec<f64> = c.row_iter().map(|r| r.sum()).collect();
    let b: Vec<f64> = c.column_iter().map(|col| col.sum()).collect();
    let inter = |i: usize, j: usize| c[(i + 1, j + 1)];
    let iou = |i: usize, j: usize| {
        let x = inter(i, j);
        let u = a[i + 1] + b[j + 1] - x;
        if u > 0.0 {
            x / u
        } else {
            0.0
        }
    };
    let plane_pixels: f64 = a[1..].iter().sum();
    // With disjoint predicted masks at most one j has IoU > 0.5 with G_i, so PlaneTR's "first
    // hit in index order" and PlaneAE's "min over matches" pick the same prediction.
    let hit: Vec<Option<usize>> = (0..m).map(|i| (0..n).find(|&j| iou(i, j) > 0.5)).collect();

    let curve = |values: &[Option<f64>], thresholds: &[f64], strict: bool| -> (Vec<u32>, Option<Vec<f64>>) {
        let mut hits = vec![0u32; thresholds.len()];
        let mut pixels = vec![0.0; thresholds.len()];
        for (i, v) in values.iter().enumerate() {
            let (Some(v), Some(j)) = (v, hit[i]) else { continue };
            for (k, &t) in thresholds.iter().enumerate() {
                if if strict { *v < t } else { *v <= t } {
                    hits[k] += 1;
                    pixels[k] += inter(i, j);
                }
            }
        }
        let pixel = (plane_pixels > 0.0).then(|| pixels.iter().map(|p| p / plane_pixels).collect());
        (hits, pixel)
    };

    let mut out = FrameRecall { gt_planes: m, ..Default::default() };
    if let Some(diff) = s.diff_tr {
        let v: Vec<Option<f64>> = (0..m).map(|i| hit[i].map(|j| diff[(i, j)])).collect();
        let (hits, pixel) = curve(&v, &depth_thresholds(), false);
        out.depth_plane_hits = Some(hits);
        out.depth_pixel = pixel;
    }
    let angles: Vec<Option<f64>> =
        (0..m).map(|i| hit[i].map(|j| normal_angle_deg(&s.gt_planes[i], &s.pred_planes[j]))).collect();
    (out.normal_plane_hits, out.normal_pixel) = curve(&angles, &normal_thresholds(), true);
    let offsets: Vec<Option<f64>> =
        (0..m).map(|i| hit[i].map(|j| offset_error_mm(&s.gt_planes[i], &s.pred_planes[j]))).collect();
    (out.offset_plane_hits, out.offset_pixel) = curve(&offsets, &offset_thresholds(), true);

    if let (Some(diff), true) = (s.diff_rcnn, m > 0) {
        let ts = planercnn_thresholds();
        let matched = |i: usize, j: usize| iou(i, j) > 0.5;
        let min_diff: Vec<f64> = (0..m)
            .map(|i| (0..n).map(|j| if matched(i, j) { diff[(i, j)] } else { 1e6 }).fold(1e6, f64::min))
            .collect();
        out.planercnn_plane =
            Some(ts.iter().map(|&t| min_diff.iter().filter(|&&d| d <= t).count() as f64 / m as f64).collect());
        out.planercnn_pixel = Some(
            ts.iter()
                .map(|&t| {
                    (0..m)
                        .map(|i| {
                            let covered: f64 =
                                (0..n).filter(|&j| matched(i, j) && diff[(i, j)] <= t).map(|j| inter(i, j)).sum();
                            covered.min(a[i + 1])
                        })
                        .sum::<f64>()
                        / plane_pixels
                })
                .collect(),
        );
        out.planercnn_ap = Some(
            AP_THRESHOLDS.iter().map(|&t| average_precision(m, n, |i, j| diff[(i, j)] < t && matched(i, j))).collect(),
        );
    }
    out
}

/// PlaneRCNN's VOC-style AP: predictions ranked in their given (label) order; after rank k,
/// precision = matched GT / k, recall = matched GT / #GT; area under the running-max envelope.
fn average_precision(m: usize, n: usize, correct: impl Fn(usize, usize) -> bool) -> f64 {
    let mut matched = vec![false; m];
    let mut recalls = Vec::with_capacity(n);
    let mut precisions = Vec::with_capacity(n);
    for rank in 0..n {
        for (i, mi) in matched.iter_mut().enumerate() {
            *mi |= correct(i, rank);
        }
        let hits = matched.iter().filter(|&&x| x).count() as f64;
        precisions.push(hits / (rank + 1) as f64);
        recalls.push(hits / m as f64);
    }
    let (mut ap, mut max_precision, mut prev_recall) = (0.0, 0.0f64, 1.0);
    for (r, p) in recalls.iter().zip(&precisions).rev() {
        ap += (prev_recall - r) * max_precision;
        max_precision = max_precision.max(*p);
        prev_recall = *r;
    }
    ap + prev_recall * max_precision
}

/// PlaneRecTR's best-match errors: optimal assignment on the L1 distance between n/d vectors
/// (masks ignored); mean angle (degrees) and mean offset difference (mm) over the pairs.
pub fn best_match_errors(gt: &[Plane], pred: &[Plane]) -> Option<(f64, f64)> {
    if gt.is_empty() || pred.is_empty() {
        return None;
    }
    // p = −n/d; a plane through the camera centre has no n/d form: its distance is capped.
    let p = |pl: &Plane| away_normal(pl) / pl.d.abs().max(1e-6);
    let weights = DMatrix::from_fn(gt.len(), pred.len(), |i, j| {
        let l1 = (p(&gt[i]) - p(&pred[j])).abs().sum().min(1e6);
        -(l1 * (1u64 << 20) as f64).round() as i64
    });
    let pairs = max_weight_assignment(&weights);
    let k = pairs.len() as f64;
    let angle = pairs.iter().map(|&(i, j)| normal_angle_deg(&gt[i], &pred[j])).sum::<f64>() / k;
    let offset = pairs.iter().map(|&(i, j)| offset_error_mm(&gt[i], &pred[j])).sum::<f64>() / k;
    Some((angle, offset))
}
