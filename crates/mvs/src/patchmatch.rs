//! PatchMatch over per-pixel slanted planes with red-black checkerboard propagation (ACMH's
//! scheme): all pixels of one colour are independent, so each half-sweep runs rows in parallel
//! and eight pixels of a row at a time. A pixel takes the best plane of eight neighbourhood
//! regions, weighs the source views by how well they agree with those candidates (per-pixel view
//! selection), then refines the winner with random and perturbed planes.
use crate::image::Gray;
use crate::ncc::{cost8, Hyp8, Lanes, RefPatch, ViewCost, Window, MAX_COST};
use crate::prior::Prior;
use crate::rng::Stream;
use crate::view::{Intrinsics, SourceView};
use rayon::prelude::*;
use wide::f32x8;

/// Most source views per reference image.
pub const MAX_VIEWS: usize = 32;
/// Refinement hypotheses per visit: a random depth, a random normal, a perturbed depth, a
/// perturbed plane.
const REFINE: usize = 4;
/// Hypotheses per visit: the current one, eight neighbours, the refinements and the prior's.
const MAX_HYPS: usize = 9 + REFINE + 1;

/// Per-pixel planes and costs at one scale.
#[derive(Clone, Debug)]
pub struct State {
    pub width: usize,
    pub height: usize,
    pub nv: usize,
    pub depth: Vec<f32>,
    pub normal: Vec<[f32; 3]>,
    /// The view-weighted cost of the pixel's plane.
    pub cost: Vec<f32>,
    /// Each view's cost of the pixel's plane (nv per pixel).
    pub vcost: Vec<f32>,
}

/// Everything fixed during one pass at one scale.
pub struct Problem<'a> {
    pub image: &'a Gray,
    pub k: Intrinsics,
    pub views: &'a [SourceView<'a>],
    pub win: &'a Window,
    pub dmin: f32,
    pub dmax: f32,
    /// cos(min triangulation angle): views meeting a pixel's ray at a smaller angle are unusable.
    pub cos_min_angle: f32,
    /// Geometric pass: cost += reg · min(error, max) (reg 0 in the photometric pass).
    pub geom_reg: f32,
    pub geom_max: f32,
    pub prior: Option<&'a Prior>,
    pub stream: Stream,
}

impl Problem<'_> {
    /// The cost of a view that cannot help.
    fn bad(&self) -> f32 {
        MAX_COST + self.geom_reg * self.geom_max
    }
    #[inline(always)]
    fn combine(&self, vc: &ViewCost) -> f32x8 {
        let mut c = vc.photo;
        if self.geom_reg > 0.0 {
            c = f32x8::splat(self.geom_reg).mul_add(vc.geo_err.min(f32x8::splat(self.geom_max)), c);
        }
        let unusable =
            vc.cos_angle.simd_gt(f32x8::splat(self.cos_min_angle)) | vc.photo.simd_ge(f32x8::splat(MAX_COST));
        unusable.select(f32x8::splat(self.bad()), c)
    }
    fn costs(&self, patch: &RefPatch, lanes: &Lanes, hyp: &Hyp8, out: &mut [f32x8]) {
        for (v, o) in self.views.iter().zip(out.iter_mut()) {
            *o = self.combine(&cost8(self.win, patch, &self.k, lanes, hyp, v));
        }
    }
    fn random_depth(&self, u: f32) -> f32 {
        let (a, b) = (1.0 / self.dmax, 1.0 / self.dmin);
        1.0 / (a + u * (b - a))
    }
}

fn normalize(v: [f32; 3]) -> [f32; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt().max(1e-12);
    [v[0] / n, v[1] / n, v[2] / n]
}

/// Turns `n` towards the camera and keeps it from grazing the ray (n·ray/|ray| ≤ −0.05).
fn orient(n: [f32; 3], ray: [f32; 3]) -> [f32; 3] {
    let r = normalize(ray);
    let mut n = normalize(n);
    let mut dot = n[0] * r[0] + n[1] * r[1] + n[2] * r[2];
    if dot > 0.0 {
        n = [-n[0], -n[1], -n[2]];
        dot = -dot;
    }
    if dot > -0.05 {
        let k = dot + 0.05;
        n = normalize([n[0] - k * r[0], n[1] - k * r[1], n[2] - k * r[2]]);
    }
    n
}

fn random_normal(s: Stream, pixel: usize, k: u32, ray: [f32; 3]) -> [f32; 3] {
    let z = s.signed(pixel, k);
    let phi = std::f32::consts::TAU * s.uniform(pixel, k + 1);
    let r = (1.0 - z * z).max(0.0).sqrt();
    orient([r * phi.cos(), r * phi.sin(), z], ray)
}

/// Eight neighbourhood regions of the other colour (row, column offsets): four near V-shapes and
/// four far strips, as in ACMH.
const NEAR_UP: [(i32, i32); 5] = [(-1, 0), (-2, -1), (-2, 1), (-3, -2), (-3, 2)];
const FAR: [i32; 11] = [3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23];

fn region(k: usize) -> Vec<(i32, i32)> {
    // Rotations of "up" by 0°, 180°, 90°, 270°.
    let rot = |(r, c): (i32, i32)| match k % 4 {
        0 => (r, c),
        1 => (-r, -c),
        2 => (c, -r),
        _ => (-c, r),
    };
    if k < 4 {
        NEAR_UP.iter().map(|&o| rot(o)).collect()
    } else {
        FAR.iter().map(|&f| rot((-f, 0))).collect()
    }
}

/// The eight regions, built once.
pub struct Regions(Vec<Vec<(i32, i32)>>);

impl Regions {
    pub fn new() -> Regions {
        Regions((0..8).map(region).collect())
    }
}

impl Default for Regions {
    fn default() -> Self {
        Self::new()
    }
}

#[inline(always)]
fn gather(f: impl Fn(usize) -> f32) -> f32x8 {
    f32x8::new([f(0), f(1), f(2), f(3), f(4), f(5), f(6), f(7)])
}

fn hyp_of(st: &State, idx: &[usize; 8]) -> Hyp8 {
    Hyp8 { d: gather(|l| st.depth[idx[l]]), n: [0, 1, 2].map(|c| gather(|l| st.normal[idx[l]][c])) }
}

fn hyp_from(d: [f32; 8], n: [[f32; 3]; 8]) -> Hyp8 {
    Hyp8 { d: f32x8::new(d), n: [0, 1, 2].map(|c| f32x8::new(n.map(|v| v[c]))) }
}

/// Results of one row's half-sweep, applied once all rows are done.
#[derive(Default)]
struct RowOut {
    idx: Vec<usize>,
    depth: Vec<f32>,
    normal: Vec<[f32; 3]>,
    cost: Vec<f32>,
    vcost: Vec<f32>,
}

/// Column groups of one row: the pixels of `colour` (every pixel when None), eight at a time,
/// the last group padded by repeating its last pixel; with the number of real lanes.
pub fn groups(width: usize, row: usize, colour: Option<usize>) -> Vec<([usize; 8], usize)> {
    let cols: Vec<usize> = match colour {
        Some(c) => ((row + c) % 2..width).step_by(2).collect(),
        None => (0..width).collect(),
    };
    cols.chunks(8)
        .map(|ch| {
            let mut a = [*ch.last().unwrap(); 8];
            a[..ch.len()].copy_from_slice(ch);
            (a, ch.len())
        })
        .collect()
}

/// Weighted aggregation and view weights for one visit (ACMH): a view is trusted where at least
/// two candidates match well in it and at most three badly; its weight is their mean likelihood.
fn view_weights(costs: &[[f32x8; MAX_VIEWS]], nh: usize, nv: usize, iter: usize, w: &mut [f32x8; MAX_VIEWS]) {
    let tau_good = f32x8::splat(0.8 * (-((iter * iter) as f32) / 90.0).exp());
    let tau_bad = f32x8::splat(1.2);
    let (one, zero) = (f32x8::ONE, f32x8::ZERO);
    let k = f32x8::splat(-1.0 / 0.18);
    let mut total = zero;
    for v in 0..nv {
        let (mut good, mut bad, mut like) = (zero, zero, zero);
        for h in costs.iter().take(nh) {
            let c = h[v];
            let g = c.simd_lt(tau_good);
            good += g.select(one, zero);
            bad += c.simd_gt(tau_bad).select(one, zero);
            like += g.select((k * c * c).exp(), zero);
        }
        let chosen = good.simd_ge(f32x8::splat(2.0)) & bad.simd_le(f32x8::splat(3.0));
        w[v] = chosen.select(like / good.max(one), zero);
        total += w[v];
    }
    // Nothing trusted yet (random planes): every view by its best candidate's likelihood.
    let none = total.simd_le(f32x8::splat(1e-6));
    if none.any() {
        for v in 0..nv {
            let mut best = zero;
            for h in costs.iter().take(nh) {
                best = best.max((k * h[v] * h[v]).exp());
            }
            w[v] = none.select(best, w[v]);
        }
    }
}

fn aggregate(c: &[f32x8; MAX_VIEWS], w: &[f32x8; MAX_VIEWS], nv: usize) -> f32x8 {
    let (mut num, mut den) = (f32x8::ZERO, f32x8::ZERO);
    for v in 0..nv {
        num = w[v].mul_add(c[v], num);
        den += w[v];
    }
    den.simd_gt(f32x8::splat(1e-6)).select(num / den.max(f32x8::splat(1e-6)), f32x8::splat(MAX_COST))
}

/// The prior's preference (ACMP): likelihood of the cost times 0.5 + agreement with the prior
/// plane, turned into a cost to minimise. Lanes without a prior keep the plain cost.
struct PriorLanes {
    has: f32x8,
    d: f32x8,
    n: [f32x8; 3],
}

const PRIOR_SIGMA_DEPTH: f32 = 0.03;
const PRIOR_SIGMA_NORMAL: f32 = 0.087; // 5°

impl PriorLanes {
    fn key(&self, agg: f32x8, h: &Hyp8) -> f32x8 {
        let rel = (h.d - self.d) / self.d.max(f32x8::splat(1e-6));
        let gd = (rel * rel * f32x8::splat(-0.5 / (PRIOR_SIGMA_DEPTH * PRIOR_SIGMA_DEPTH))).exp();
        let cos = h.n[0] * self.n[0] + h.n[1] * self.n[1] + h.n[2] * self.n[2];
        let gn = ((f32x8::ONE - cos) * f32x8::splat(-1.0 / (PRIOR_SIGMA_NORMAL * PRIOR_SIGMA_NORMAL))).exp();
        let like = (agg * agg * f32x8::splat(-1.0 / 0.18)).exp();
        let score = like * (f32x8::splat(0.5) + gd * gn) * f32x8::splat(1.0 / 1.5);
        self.has.select(f32x8::ONE - score, agg)
    }
}

fn visit(
    pb: &Problem,
    st: &State,
    regions: &Regions,
    cols: [usize; 8],
    row: usize,
    iter: usize,
    colour: usize,
    out: &mut RowOut,
    real: usize,
) {
    let (w, h, nv) = (st.width, st.height, pb.views.len());
    let lanes = Lanes::new(cols, row, &pb.k);
    let patch = RefPatch::new(pb.win, pb.image, &lanes);
    let idx = cols.map(|c| row * w + c);
    let s = pb.stream;
    let draw_base = (iter as u32 * 2 + colour as u32) * 32;

    let mut hyps: Vec<Hyp8> = Vec::with_capacity(MAX_HYPS);
    let mut costs = [[f32x8::ZERO; MAX_VIEWS]; MAX_HYPS];
    hyps.push(hyp_of(st, &idx));
    for v in 0..nv {
        costs[0][v] = gather(|l| st.vcost[idx[l] * nv + v]);
    }
    // The best plane of each region, re-intersected with this pixel's ray.
    for reg in &regions.0 {
        let mut d = [0f32; 8];
        let mut n = [[0f32; 3]; 8];
        for l in 0..8 {
            let (c0, r0) = (cols[l] as i32, row as i32);
            let mut best = (f32::INFINITY, idx[l], cols[l], row);
            for &(dr, dc) in reg {
                let (r, c) = (r0 + dr, c0 + dc);
                if r < 0 || c < 0 || r >= h as i32 || c >= w as i32 {
                    continue;
                }
                let i = r as usize * w + c as usize;
                if st.cost[i] < best.0 {
                    best = (st.cost[i], i, c as usize, r as usize);
                }
            }
            let (_, i, c, r) = best;
            let nn = st.normal[i];
            let rn = pb.k.ray(c, r);
            let rh = pb.k.ray(cols[l], row);
            let a = nn[0] * rn[0] + nn[1] * rn[1] + nn[2] * rn[2];
            let b = nn[0] * rh[0] + nn[1] * rh[1] + nn[2] * rh[2];
            let di = st.depth[i] * a / b;
            d[l] = if b < -0.01 && di > 0.5 * st.depth[i] && di < 2.0 * st.depth[i] { di } else { st.depth[i] };
            n[l] = nn;
        }
        let hy = hyp_from(d, n);
        let k = hyps.len();
        pb.costs(&patch, &lanes, &hy, &mut costs[k]);
        hyps.push(hy);
    }
    let mut wts = [f32x8::ZERO; MAX_VIEWS];
    view_weights(&costs, hyps.len(), nv, iter, &mut wts);

    let prior = pb.prior.map(|p| PriorLanes {
        has: gather(|l| p.depth[idx[l]]).simd_gt(f32x8::ZERO),
        d: gather(|l| p.depth[idx[l]]),
        n: [0, 1, 2].map(|c| gather(|l| p.normal[idx[l]][c])),
    });
    let key = |agg: f32x8, hy: &Hyp8| match &prior {
        Some(p) => p.key(agg, hy),
        None => agg,
    };

    let mut best_agg = aggregate(&costs[0], &wts, nv);
    let mut best_key = key(best_agg, &hyps[0]);
    let mut best_h = [0usize; 8];
    let pick =
        |k: usize, agg: f32x8, kk: f32x8, best_agg: &mut f32x8, best_key: &mut f32x8, best_h: &mut [usize; 8]| {
            let better = kk.simd_lt(*best_key);
            let m = better.to_bitmask();
            if m != 0 {
                *best_key = better.select(kk, *best_key);
                *best_agg = better.select(agg, *best_agg);
                for (l, b) in best_h.iter_mut().enumerate() {
                    if m & (1 << l) != 0 {
                        *b = k;
                    }
                }
            }
        };
    for k in 1..hyps.len() {
        let agg = aggregate(&costs[k], &wts, nv);
        let kk = key(agg, &hyps[k]);
        pick(k, agg, kk, &mut best_agg, &mut best_key, &mut best_h);
    }

    // Refinement around the winner: random and perturbed depths and normals.
    let lane = |hy: &Hyp8, l: usize| {
        (hy.d.as_array()[l], [hy.n[0].as_array()[l], hy.n[1].as_array()[l], hy.n[2].as_array()[l]])
    };
    let cur: [(f32, [f32; 3]); 8] = std::array::from_fn(|l| lane(&hyps[best_h[l]], l));
    let pd = 0.1 * 0.5f32.powi(iter as i32);
    let pn = 0.3 * 0.5f32.powi(iter as i32);
    let mut refine: Vec<([f32; 8], [[f32; 3]; 8])> = Vec::with_capacity(6);
    {
        let mut d = [[0f32; 8]; REFINE];
        let mut n = [[[0f32; 3]; 8]; REFINE];
        for l in 0..8 {
            let px = idx[l];
            let ray = pb.k.ray(cols[l], row);
            let (d0, n0) = cur[l];
            let dr = pb.random_depth(s.uniform(px, draw_base));
            let nr = random_normal(s, px, draw_base + 1, ray);
            let dp = d0 * (1.0 + pd * s.signed(px, draw_base + 3));
            let np = orient(
                [
                    n0[0] + pn * s.signed(px, draw_base + 4),
                    n0[1] + pn * s.signed(px, draw_base + 5),
                    n0[2] + pn * s.signed(px, draw_base + 6),
                ],
                ray,
            );
            let combos = [(dr, n0), (d0, nr), (dp, n0), (dp, np)];
            for (k, (dd, nn)) in combos.into_iter().enumerate() {
                d[k][l] = dd;
                n[k][l] = nn;
            }
        }
        for k in 0..REFINE {
            refine.push((d[k], n[k]));
        }
    }
    if let Some(p) = pb.prior {
        let mut d = [0f32; 8];
        let mut n = [[0f32; 3]; 8];
        for l in 0..8 {
            let pd = p.depth[idx[l]];
            (d[l], n[l]) = if pd > 0.0 { (pd, p.normal[idx[l]]) } else { cur[l] };
        }
        refine.push((d, n));
    }
    for (d, n) in refine {
        let hy = hyp_from(d, n);
        let k = hyps.len();
        pb.costs(&patch, &lanes, &hy, &mut costs[k]);
        let agg = aggregate(&costs[k], &wts, nv);
        let kk = key(agg, &hy);
        hyps.push(hy);
        pick(k, agg, kk, &mut best_agg, &mut best_key, &mut best_h);
    }

    let agg = best_agg.to_array();
    for l in 0..real {
        let b = best_h[l];
        let (d, n) = lane(&hyps[b], l);
        out.idx.push(idx[l]);
        out.depth.push(d);
        out.normal.push(n);
        out.cost.push(agg[l]);
        for v in 0..nv {
            out.vcost.push(costs[b][v].as_array()[l]);
        }
    }
}

/// One iteration: a red and a black half-sweep.
pub fn iterate(pb: &Problem, st: &mut State, regions: &Regions, iter: usize) {
    let nv = st.nv;
    for colour in 0..2 {
        let outs: Vec<RowOut> = (0..st.height)
            .into_par_iter()
            .map(|row| {
                let mut out = RowOut::default();
                for (cols, real) in groups(st.width, row, Some(colour)) {
                    visit(pb, st, regions, cols, row, iter, colour, &mut out, real);
                }
                out
            })
            .collect();
        for o in outs {
            for (k, &i) in o.idx.iter().enumerate() {
                st.depth[i] = o.depth[k];
                st.normal[i] = o.normal[k];
                st.cost[i] = o.cost[k];
                st.vcost[i * nv..(i + 1) * nv].copy_from_slice(&o.vcost[k * nv..(k + 1) * nv]);
            }
        }
    }
}

/// Random planes everywhere (the coarsest scale's start).
pub fn random_state(pb: &Problem, width: usize, height: usize) -> State {
    let n = width * height;
    let s = pb.stream;
    let mut depth = Vec::with_capacity(n);
    let mut normal = Vec::with_capacity(n);
    for row in 0..height {
        for col in 0..width {
            let px = row * width + col;
            depth.push(pb.random_depth(s.uniform(px, 0)));
            normal.push(random_normal(s, px, 1, pb.k.ray(col, row)));
        }
    }
    let nv = pb.views.len();
    State { width, height, nv, depth, normal, cost: vec![MAX_COST; n], vcost: vec![MAX_COST; n * nv] }
}

/// Each view's cost and the weighted cost of every pixel's current plane.
pub fn compute_costs(pb: &Problem, st: &mut State) {
    let nv = st.nv;
    let rows: Vec<(Vec<f32>, Vec<f32>)> = (0..st.height)
        .into_par_iter()
        .map(|row| {
            let mut cost = Vec::with_capacity(st.width);
            let mut vcost = Vec::with_capacity(st.width * nv);
            let mut c = [[f32x8::ZERO; MAX_VIEWS]; 1];
            for (cols, real) in groups(st.width, row, None) {
                let lanes = Lanes::new(cols, row, &pb.k);
                let patch = RefPatch::new(pb.win, pb.image, &lanes);
                let idx = cols.map(|c| row * st.width + c);
                pb.costs(&patch, &lanes, &hyp_of(st, &idx), &mut c[0]);
                let mut w = [f32x8::ZERO; MAX_VIEWS];
                view_weights(&c, 1, nv, 0, &mut w);
                let agg = aggregate(&c[0], &w, nv).to_array();
                for l in 0..real {
                    cost.push(agg[l]);
                    for v in 0..nv {
                        vcost.push(c[0][v].as_array()[l]);
                    }
                }
            }
            (cost, vcost)
        })
        .collect();
    for (row, (cost, vcost)) in rows.into_iter().enumerate() {
        st.cost[row * st.width..(row + 1) * st.width].copy_from_slice(&cost);
        st.vcost[row * st.width * nv..(row + 1) * st.width * nv].copy_from_slice(&vcost);
    }
}

/// Restarts pixels without a plane (depth ≤ 0) with random ones, e.g. holes of a filtered map.
pub fn fill_random(pb: &Problem, st: &mut State) {
    let s = pb.stream;
    for row in 0..st.height {
        for col in 0..st.width {
            let px = row * st.width + col;
            if !(st.depth[px] > 0.0) {
                st.depth[px] = pb.random_depth(s.uniform(px, 0));
                st.normal[px] = random_normal(s, px, 1, pb.k.ray(col, row));
            }
        }
    }
}
