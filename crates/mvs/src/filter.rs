//! COLMAP-style filtering of a finished pass: a pixel is kept where enough source views support
//! its plane (NCC, triangulation angle and, for geometric maps, forward-backward error), then
//! small islands of kept pixels are removed (speckles at edges, sky, moving objects).
use crate::ncc::Hyp8;
use crate::ncc::{cost8, Lanes, RefPatch};
use crate::patchmatch::{groups, Problem, State};
use rayon::prelude::*;
use wide::f32x8;

#[derive(Clone, Copy, Debug)]
pub struct FilterParams {
    pub min_ncc: f32,
    pub cos_min_angle: f32,
    /// Geometric maps: most forward-backward error in pixels of a supporting view.
    pub max_geo_err: Option<f32>,
    pub min_consistent: usize,
    pub min_region: usize,
}

/// Number of supporting views of every pixel's plane.
pub fn support_counts(pb: &Problem, st: &State, fp: &FilterParams) -> Vec<u8> {
    let rows: Vec<Vec<u8>> = (0..st.height)
        .into_par_iter()
        .map(|row| {
            let mut out = Vec::with_capacity(st.width);
            for (cols, real) in groups(st.width, row, None) {
                let lanes = Lanes::new(cols, row, &pb.k);
                let patch = RefPatch::new(pb.win, pb.image, &lanes);
                let idx = cols.map(|c| row * st.width + c);
                let g = |f: &dyn Fn(usize) -> f32| f32x8::new(std::array::from_fn(f));
                let hyp = Hyp8 { d: g(&|l| st.depth[idx[l]]), n: [0, 1, 2].map(|c| g(&|l| st.normal[idx[l]][c])) };
                let mut count = [0u8; 8];
                for v in pb.views {
                    let vc = cost8(pb.win, &patch, &pb.k, &lanes, &hyp, v);
                    let (photo, cos, err) = (vc.photo.to_array(), vc.cos_angle.to_array(), vc.geo_err.to_array());
                    for l in 0..8 {
                        let ok = photo[l] <= 1.0 - fp.min_ncc
                            && cos[l] <= fp.cos_min_angle
                            && fp.max_geo_err.is_none_or(|m| err[l] <= m);
                        count[l] += ok as u8;
                    }
                }
                out.extend_from_slice(&count[..real]);
            }
            out
        })
        .collect();
    rows.concat()
}

/// The kept pixels: enough support, then islands smaller than `min_region` removed. Neighbours
/// belong to one island when their depths differ by less than 5 %.
pub fn keep_mask(st: &State, counts: &[u8], fp: &FilterParams) -> Vec<bool> {
    let (w, h) = (st.width, st.height);
    let mut keep: Vec<bool> = (0..w * h)
        .map(|i| counts[i] as usize >= fp.min_consistent && st.depth[i] > 0.0 && st.depth[i].is_finite())
        .collect();
    if fp.min_region == 0 {
        return keep;
    }
    let mut seen = vec![false; w * h];
    let mut stack = Vec::new();
    let mut island = Vec::new();
    for start in 0..w * h {
        if !keep[start] || seen[start] {
            continue;
        }
        island.clear();
        stack.push(start);
        seen[start] = true;
        while let Some(i) = stack.pop() {
            island.push(i);
            let (r, c) = (i / w, i % w);
            let d = st.depth[i];
            let mut visit = |j: usize| {
                if keep[j] && !seen[j] && (st.depth[j] - d).abs() < 0.05 * d.min(st.depth[j]) {
                    seen[j] = true;
                    stack.push(j);
                }
            };
            if c > 0 {
                visit(i - 1);
            }
            if c + 1 < w {
                visit(i + 1);
            }
            if r > 0 {
                visit(i - w);
            }
            if r + 1 < h {
                visit(i + w);
            }
        }
        if island.len() < fp.min_region {
            for &i in &island {
                keep[i] = false;
            }
        }
    }
    keep
}
