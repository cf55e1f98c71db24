//! One-to-one matching of ground-truth planes (rows) to predicted planes (columns) from a score
//! matrix (DICE): the optimal assignment, the dissertation's order and a global greedy order
//! (metrics.md §1.3). A pair with score 0 is never a match.
use nalgebra::DMatrix;
use pathfinding::prelude::{kuhn_munkres, Matrix};
use serde::Serialize;

/// How predicted planes are assigned to ground-truth planes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Matching {
    /// Optimal one-to-one assignment maximising the summed DICE (Kuhn–Munkres); order-independent.
    #[default]
    Hungarian,
    /// The dissertation's: ground-truth planes in ascending label order, each taking the unused
    /// prediction with the highest DICE (ties → lower predicted label).
    Dissertation,
    /// Repeatedly the largest unused DICE pair (ties → lower ground-truth, then predicted label).
    GlobalGreedy,
}

impl Matching {
    pub fn name(self) -> &'static str {
        match self {
            Matching::Hungarian => "hungarian",
            Matching::Dissertation => "dissertation",
            Matching::GlobalGreedy => "global-greedy",
        }
    }

    pub fn describe(self) -> &'static str {
        match self {
            Matching::Hungarian => "optimal one-to-one assignment maximising summed DICE (Kuhn-Munkres); DICE-0 pairs unmatched",
            Matching::Dissertation => "dissertation order: GT planes by ascending label, each takes the unused prediction with the highest DICE; DICE-0 unmatched",
            Matching::GlobalGreedy => "global greedy: repeatedly the largest unused DICE pair (ties: lower GT, then predicted label); DICE-0 unmatched",
        }
    }

    pub fn parse(s: &str) -> Option<Matching> {
        match s {
            "hungarian" | "optimal" => Some(Matching::Hungarian),
            "dissertation" => Some(Matching::Dissertation),
            "global-greedy" | "greedy" => Some(Matching::GlobalGreedy),
            _ => None,
        }
    }
}

/// For every row, the matched column.
pub fn match_planes(scores: &DMatrix<f64>, method: Matching) -> Vec<Option<usize>> {
    match method {
        Matching::Hungarian => optimal(scores),
        Matching::Dissertation => row_order_greedy(scores),
        Matching::GlobalGreedy => global_greedy(scores),
    }
}

/// Scores are quantised to integers for Kuhn–Munkres (exact comparisons, no float looping);
/// 2⁻⁴⁰ resolution only breaks ties between sums that agree to 1e-12.
const SCALE: f64 = (1u64 << 40) as f64;

fn optimal(scores: &DMatrix<f64>) -> Vec<Option<usize>> {
    let weights = scores.map(|s| (s.max(0.0) * SCALE).round() as i64);
    let pairs = max_weight_assignment(&weights);
    let mut out = vec![None; scores.nrows()];
    for (r, c) in pairs {
        if weights[(r, c)] > 0 {
            out[r] = Some(c);
        }
    }
    out
}

/// Maximum-weight assignment of min(rows, cols) pairs (row, column).
pub(crate) fn max_weight_assignment(weights: &DMatrix<i64>) -> Vec<(usize, usize)> {
    let (rows, cols) = weights.shape();
    if rows == 0 || cols == 0 {
        return Vec::new();
    }
    // kuhn_munkres needs rows ≤ columns: assign the smaller side.
    let transpose = rows > cols;
    let (nr, nc) = if transpose { (cols, rows) } else { (rows, cols) };
    let mut data = Vec::with_capacity(nr * nc);
    for r in 0..nr {
        for c in 0..nc {
            data.push(if transpose { weights[(c, r)] } else { weights[(r, c)] });
        }
    }
    let Ok(matrix) = Matrix::from_vec(nr, nc, data) else {
        return Vec::new();
    };
    let (_, assignment) = kuhn_munkres(&matrix);
    assignment.into_iter().enumerate().map(|(r, c)| if transpose { (c, r) } else { (r, c) }).collect()
}

fn row_order_greedy(scores: &DMatrix<f64>) -> Vec<Option<usize>> {
    let mut used = vec![false; scores.ncols()];
    let mut out = vec![None; scores.nrows()];
    for (r, slot) in out.iter_mut().enumerate() {
        let mut best: Option<(usize, f64)> = None;
        for c in 0..scores.ncols() {
            let s = scores[(r, c)];
            if !used[c] && s > 0.0 && best.is_none_or(|(_, b)| s > b) {
                best = Some((c, s));
            }
        }
        if let Some((c, _)) = best {
            used[c] = true;
            *slot = Some(c);
        }
    }
    out
}

fn global_greedy(scores: &DMatrix<f64>) -> Vec<Option<usize>> {
    let mut pairs: Vec<(usize, usize, f64)> = Vec::new();
    for r in 0..scores.nrows() {
        for c in 0..scores.ncols() {
            if scores[(r, c)] > 0.0 {
                pairs.push((r, c, scores[(r, c)]));
            }
        }
    }
    // Stable sort by descending score keeps the (row, column) order for ties.
    pairs.sort_by(|a, b| b.2.total_cmp(&a.2));
    let mut row_used = vec![false; scores.nrows()];
    let mut col_used = vec![false; scores.ncols()];
    let mut out = vec![None; scores.nrows()];
    for (r, c, _) in pairs {
        if !row_used[r] && !col_used[c] {
            row_used[r] = true;
            col_used[c] = true;
            out[r] = Some(c);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(rows: usize, cols: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, v)
    }

    #[test]
    fn optimal_beats_greedy_where_greedy_is_wrong() {
        // Row 0 greedily takes column 0 (0.6) and leaves row 1 with 0.1; the optimum is 0.5 + 0.55.
        let s = m(2, 2, &[0.6, 0.5, 0.55, 0.1]);
        assert_eq!(match_planes(&s, Matching::Dissertation), vec![Some(0), Some(1)]);
        assert_eq!(match_planes(&s, Matching::Hungarian), vec![Some(1), Some(0)]);
        assert_eq!(match_planes(&s, Matching::GlobalGreedy), vec![Some(0), Some(1)]);
    }

    #[test]
    fn zero_scores_stay_unmatched_and_shapes_may_differ() {
        let s = m(3, 1, &[0.0, 0.7, 0.2]);
        for method in [Matching::Hungarian, Matching::Dissertation, Matching::GlobalGreedy] {
            let got = match_planes(&s, method);
            assert_eq!(got[1], Some(0), "{method:?}");
            assert_eq!(got[0], None);
            assert_eq!(got[2], None);
        }
        let z = m(2, 2, &[0.0; 4]);
        assert_eq!(match_planes(&z, Matching::Hungarian), vec![None, None]);
        assert_eq!(match_planes(&DMatrix::zeros(0, 3), Matching::Hungarian), Vec::<Option<usize>>::new());
    }
}
