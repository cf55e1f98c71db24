//! Partition comparisons from a contingency table n_uv (rows: ground-truth segments, columns:
//! predicted segments; pixel counts): PlaneRecover's Rand index, variation of information,
//! segmentation covering and GCE (metrics.md §2), and the valid-mask versions of PlaneRCNN and
//! PlaneTR (§3.6). Empty rows and columns are allowed and contribute nothing.
use nalgebra::DMatrix;
use serde::Serialize;

/// RI / VOI / SC of one image.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct SegScores {
    pub ri: f64,
    pub voi: f64,
    pub sc: f64,
}

fn xlog2x(x: f64) -> f64 {
    if x > 0.0 {
        x * x.log2()
    } else {
        0.0
    }
}

/// Plain Rand index: 1 − (Σa²/2 + Σb²/2 − Σn²) / (N(N−1)/2). None when N < 2.
pub fn rand_index(t: &DMatrix<f64>) -> Option<f64> {
    let n = t.sum();
    if n < 2.0 {
        return None;
    }
    let a2: f64 = t.row_iter().map(|r| r.sum().powi(2)).sum();
    let b2: f64 = t.column_iter().map(|c| c.sum().powi(2)).sum();
    let n2: f64 = t.iter().map(|x| x * x).sum();
    Some(1.0 - (a2 / 2.0 + b2 / 2.0 - n2) / (n * (n - 1.0) / 2.0))
}

/// VOI = H(U) + H(V) − 2·MI(U, V), log base 2, 0·log 0 = 0. None for an empty table.
pub fn variation_of_information(t: &DMatrix<f64>) -> Option<f64> {
    let n = t.sum();
    if n <= 0.0 {
        return None;
    }
    let h_u: f64 = -t.row_iter().map(|r| xlog2x(r.sum() / n)).sum::<f64>();
    let h_v: f64 = -t.column_iter().map(|c| xlog2x(c.sum() / n)).sum::<f64>();
    let h_uv: f64 = -t.iter().map(|&x| xlog2x(x / n)).sum::<f64>();
    // MI = H(U) + H(V) − H(U, V)  ⇒  VOI = 2·H(U, V) − H(U) − H(V).
    Some(2.0 * h_uv - h_u - h_v)
}

/// Global consistency error min(E1, E2), E1 = 1 − Σ_u Σ_v n_uv² / a_u / N.
pub fn global_consistency_error(t: &DMatrix<f64>) -> Option<f64> {
    let n = t.sum();
    if n <= 0.0 {
        return None;
    }
    let e1 = 1.0
        - t.row_iter()
            .map(|r| {
                let a = r.sum();
                if a > 0.0 {
                    r.iter().map(|x| x * x).sum::<f64>() / a
                } else {
                    0.0
                }
            })
            .sum::<f64>()
            / n;
    let e2 = 1.0
        - t.column_iter()
            .map(|c| {
                let b = c.sum();
                if b > 0.0 {
                    c.iter().map(|x| x * x).sum::<f64>() / b
                } else {
                    0.0
                }
            })
            .sum::<f64>()
            / n;
    Some(e1.min(e2))
}

/// PlaneRecover's symmetric covering: ½[Σ_r |r|·max_g IoU(r, g) + Σ_g |g|·max_r IoU(r, g)] / N.
pub fn segmentation_covering(t: &DMatrix<f64>) -> Option<f64> {
    let n = t.sum();
    if n <= 0.0 {
        return None;
    }
    let a: Vec<f64> = t.row_iter().map(|r| r.sum()).collect();
    let b: Vec<f64> = t.column_iter().map(|c| c.sum()).collect();
    let iou = |u: usize, v: usize| {
        let i = t[(u, v)];
        let un = a[u] + b[v] - i;
        if un > 0.0 {
            i / un
        } else {
            0.0
        }
    };
    let gt: f64 = (0..a.len()).map(|u| a[u] * (0..b.len()).map(|v| iou(u, v)).fold(0.0, f64::max)).sum();
    let pr: f64 = (0..b.len()).map(|v| b[v] * (0..a.len()).map(|u| iou(u, v)).fold(0.0, f64::max)).sum();
    Some(0.5 * (gt + pr) / n)
}

/// PlaneRecover's RI / VOI / SC on a full-image table (non-planar is one more segment).
pub fn planerecover(t: &DMatrix<f64>) -> Option<SegScores> {
    Some(SegScores { ri: rand_index(t)?, voi: variation_of_information(t)?, sc: segmentation_covering(t)? })
}

/// PlaneRCNN / PlaneTR `evaluateMasks` on a table restricted to the valid mask V.
///
/// `areas` are the weights of the covering: the row and column sums of `t_valid` (PlaneTR,
/// areas inside V) or of the whole-image table (PlaneRCNN). VOI drops the log term wherever
/// min(joint, product of marginals) ≤ 1e-8, as their code does. None when V holds < 2 pixels.
pub fn masked(t_valid: &DMatrix<f64>, row_areas: &[f64], col_areas: &[f64]) -> Option<SegScores> {
    let n = t_valid.sum();
    let ri = rand_index(t_valid)?;
    let joint = t_valid / n;
    let m1: Vec<f64> = joint.row_iter().map(|r| r.sum()).collect();
    let m2: Vec<f64> = joint.column_iter().map(|c| c.sum()).collect();
    let h1: f64 = -m1.iter().map(|&m| xlog2x(m)).sum::<f64>();
    let h2: f64 = -m2.iter().map(|&m| xlog2x(m)).sum::<f64>();
    let mut mi = 0.0;
    for (u, &mu) in m1.iter().enumerate() {
        for (v, &mv) in m2.iter().enumerate() {
            let j = joint[(u, v)];
            let b = mu * mv;
            if j.min(b) > 1e-8 {
                mi += j * (j.max(1e-8) / b.max(1e-8)).log2();
            }
        }
    }
    let voi = h1 + h2 - 2.0 * mi;
    let a: Vec<f64> = t_valid.row_iter().map(|r| r.sum()).collect();
    let b: Vec<f64> = t_valid.column_iter().map(|c| c.sum()).collect();
    let iou = |u: usize, v: usize| {
        let i = t_valid[(u, v)];
        i / (a[u] + b[v] - i).max(1.0)
    };
    let gt: f64 =
        (0..a.len()).map(|u| (0..b.len()).map(|v| iou(u, v)).fold(0.0, f64::max) * row_areas[u].max(1e-4)).sum();
    let pr: f64 =
        (0..b.len()).map(|v| (0..a.len()).map(|u| iou(u, v)).fold(0.0, f64::max) * col_areas[v].max(1e-4)).sum();
    Some(SegScores { ri, voi, sc: (gt / n + pr / n) / 2.0 })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_partitions_score_perfectly() {
        let t = DMatrix::from_row_slice(3, 3, &[5.0, 0.0, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0, 2.0]);
        let s = planerecover(&t).unwrap();
        assert_eq!(s.ri, 1.0);
        assert!(s.voi.abs() < 1e-12);
        assert_eq!(s.sc, 1.0);
        assert_eq!(global_consistency_error(&t), Some(0.0));
    }

    #[test]
    fn planercnn_covering_exceeds_one_when_masks_leave_the_valid_mask() {
        // Two segments predicted exactly inside V (IoU 1 each), but each mask has as many pixels
        // again where GT depth is missing: whole-image areas 2·|inside V| over N inside V give 2.
        let t = DMatrix::from_row_slice(2, 2, &[3.0, 0.0, 0.0, 5.0]);
        let whole = [6.0, 10.0];
        let s = masked(&t, &whole, &whole).unwrap();
        assert!((s.sc - 2.0).abs() < 1e-12, "{}", s.sc);
        // With the areas inside V (PlaneTR's weights) the same table scores exactly 1.
        let inside = [3.0, 5.0];
        assert!((masked(&t, &inside, &inside).unwrap().sc - 1.0).abs() < 1e-12);
    }

    #[test]
    fn one_segment_split_in_two_halves() {
        // 4 GT pixels in one segment, predicted as 2 + 2: RI = 1 − (16/2 + 8/2 − 8)/6 = 1/3,
        // VOI = H(V) = 1 bit, SC = ½(2·½ + 2·½ + 4·½)/4 = ½.
        let t = DMatrix::from_row_slice(1, 2, &[2.0, 2.0]);
        let s = planerecover(&t).unwrap();
        assert!((s.ri - 1.0 / 3.0).abs() < 1e-15);
        assert!((s.voi - 1.0).abs() < 1e-15);
        assert!((s.sc - 0.5).abs() < 1e-15);
        assert_eq!(global_consistency_error(&t), Some(0.0));
    }
}
