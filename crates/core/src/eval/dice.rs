//! DICE (Sørensen–Dice) on one-hot label masks, the dissertation's third metric (metrics.md §1.2–1.4).
use nalgebra::DMatrix;

/// DICE_ij = 2·I_ij / (|G_i| + |P_j|) between ground-truth plane i and predicted plane j, from a
/// contingency table whose row and column 0 are the non-planar label (left out here).
pub fn plane_dice(counts: &DMatrix<f64>) -> DMatrix<f64> {
    let (rows, cols) = counts.shape();
    let a: Vec<f64> = counts.row_iter().map(|r| r.sum()).collect();
    let b: Vec<f64> = counts.column_iter().map(|c| c.sum()).collect();
    DMatrix::from_fn(rows.saturating_sub(1), cols.saturating_sub(1), |i, j| {
        let den = a[i + 1] + b[j + 1];
        if den > 0.0 {
            2.0 * counts[(i + 1, j + 1)] / den
        } else {
            0.0
        }
    })
}

/// The image's DICE: mean over the ground-truth labels present — non-planar (paired with the
/// predicted non-planar label) and every plane (its matched prediction's DICE, 0 when unmatched).
/// None for an empty image.
pub fn image_dice(counts: &DMatrix<f64>, dice: &DMatrix<f64>, matches: &[Option<usize>]) -> Option<f64> {
    let a0: f64 = counts.row(0).sum();
    let b0: f64 = counts.column(0).sum();
    let mut sum = 0.0;
    let mut labels = 0usize;
    if a0 > 0.0 {
        sum += 2.0 * counts[(0, 0)] / (a0 + b0);
        labels += 1;
    }
    for (i, m) in matches.iter().enumerate() {
        sum += m.map_or(0.0, |j| dice[(i, j)]);
        labels += 1;
    }
    (labels > 0).then(|| sum / labels as f64)
}
