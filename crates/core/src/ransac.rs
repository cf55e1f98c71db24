//! RANSAC plane estimation: 3-point hypotheses, MSAC-style truncated cost plus normal agreement,
//! early termination by the confidence bound, local optimisation, least-squares refit on inliers.
//!
//! Speed comes from scoring hypotheses on a fixed random subset of the points (stored as centred
//! f32 structure-of-arrays so the scoring loop vectorises), and touching every point only in the
//! verification of the best hypothesis: a few rounds of "inliers → least-squares refit" over the
//! whole set. With 70 % inliers the confidence bound stops after a few dozen hypotheses, so the
//! cost is dominated by those full passes.
use crate::plane::Plane;
use nalgebra::{Matrix3, Vector3};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

/// Inlier tolerance: one distance for all points, or one per point (thresholds that grow with depth).
#[derive(Clone, Copy, Debug)]
pub enum Tolerance<'a> {
    Fixed(f64),
    PerPoint(&'a [f64]),
}

#[derive(Clone, Debug)]
pub struct RansacParams {
    pub max_iterations: usize,
    /// Probability of having drawn one all-inlier sample, for early termination.
    pub confidence: f64,
    /// Minimum |cos| between a point's normal and the plane normal for it to count (when normals are given).
    pub normal_cos_min: f64,
    pub local_optimisation: bool,
    pub seed: u64,
    /// How many points (a seeded random subset) score each hypothesis; 0 = all of them. The best
    /// hypothesis is always verified and refitted on all points. Default 4096.
    pub score_sample: usize,
    /// Refit rounds of the local optimisation (on the scoring subset when a new best appears, and
    /// on all points at the end). Default 4.
    pub lo_rounds: usize,
}

impl Default for RansacParams {
    fn default() -> Self {
        RansacParams {
            max_iterations: 1000,
            confidence: 0.999,
            normal_cos_min: 0.9,
            local_optimisation: true,
            seed: 0,
            score_sample: 4096,
            lo_rounds: 4,
        }
    }
}

#[derive(Clone, Debug)]
pub struct RansacResult {
    pub plane: Plane,
    /// Indices of the inliers of the final plane.
    pub inliers: Vec<u32>,
    pub iterations: usize,
    /// RMS point-to-plane distance of the inliers.
    pub rms: f64,
}

impl RansacResult {
    /// Inliers over all input points.
    pub fn inlier_ratio(&self, num_points: usize) -> f64 {
        if num_points == 0 {
            0.0
        } else {
            self.inliers.len() as f64 / num_points as f64
        }
    }
}

/// Fits one plane to `points`; None with fewer than 3 points or no non-degenerate sample. A point
/// is an inlier when its distance is within its tolerance and, when `normals` are given, its
/// normal agrees with the plane's (|cos| ≥ `normal_cos_min`; a zero or non-finite normal counts as
/// unknown and passes). Non-finite points and points with a non-positive tolerance are never
/// inliers. None as well when `normals` or a per-point tolerance has a different length than
/// `points`. The plane is returned with d ≥ 0 (normal facing the origin of the points' frame).
pub fn ransac_plane(
    points: &[Vector3<f64>],
    tolerance: Tolerance<'_>,
    normals: Option<&[Vector3<f64>]>,
    params: &RansacParams,
) -> Option<RansacResult> {
    let n = points.len();
    if n < 3 || n > u32::MAX as usize {
        return None;
    }
    if let Tolerance::PerPoint(t) = tolerance {
        if t.len() != n {
            return None;
        }
    }
    if normals.is_some_and(|v| v.len() != n) {
        return None;
    }
    let origin = finite_centroid(points)?;
    let all = Soa::build(points, tolerance, normals, &origin, None);
    let mut rng = Pcg64::seed_from_u64(params.seed);
    let cos_min = params.normal_cos_min as f32;

    // Scoring subset: all points when small, else a seeded random sample (with replacement; the
    // repeated picks do not matter at m ≪ n).
    let subset_storage;
    let subset: &Soa = if params.score_sample == 0 || params.score_sample >= n {
        &all
    } else {
        let idx: Vec<u32> = (0..params.score_sample).map(|_| rng.random_range(0..n as u32)).collect();
        subset_storage = Soa::build(points, tolerance, normals, &origin, Some(&idx));
        &subset_storage
    };
    let m = subset.len();

    let mut best: Option<(Hyp, Score)> = None;
    let mut iterations = 0usize;
    let mut needed = params.max_iterations as f64;
    let lo_rounds = if params.local_optimisation { params.lo_rounds } else { 0 };
    while iterations < params.max_iterations && (iterations as f64) < needed {
        iterations += 1;
        let i0 = rng.random_range(0..n);
        let i1 = rng.random_range(0..n);
        let i2 = rng.random_range(0..n);
        if i0 == i1 || i1 == i2 || i0 == i2 {
            continue;
        }
        let Some(h) = Hyp::from_points(all.point(i0), all.point(i1), all.point(i2)) else { continue };
        if all.has_normals && ![i0, i1, i2].iter().all(|&i| all.normal_agrees(i, &h, cos_min)) {
            continue;
        }
        let s = subset.score(&h, cos_min);
        if best.as_ref().is_some_and(|(_, b)| s.cost >= b.cost) {
            continue;
        }
        let mut cand = (h, s);
        if lo_rounds > 0 {
            let mut moments = subset.score_moments(&cand.0, cos_min).1;
            for _ in 0..lo_rounds {
                let Some(h2) = moments.plane_hyp() else { break };
                let (s2, m2) = subset.score_moments(&h2, cos_min);
                if s2.cost < cand.1.cost {
                    cand = (h2, s2);
                    moments = m2;
                } else {
                    break;
                }
            }
        }
        let w = cand.1.count as f64 / m as f64;
        needed = iterations_needed(w, params.confidence);
        best = Some(cand);
    }
    let (mut h, _) = best?;

    // Verification and final refit on all points: inliers → least squares, while the MSAC cost
    // over all points improves.
    let (first, mut moments) = all.score_moments(&h, cos_min);
    let mut cost = first.cost;
    for _ in 0..lo_rounds.max(1) {
        let Some(h2) = moments.plane_hyp() else { break };
        let (s2, m2) = all.score_moments(&h2, cos_min);
        if s2.cost > cost {
            break;
        }
        let converged = cost - s2.cost <= 1e-6 * cost.abs().max(1e-30);
        h = h2;
        cost = s2.cost;
        moments = m2;
        if converged {
            break;
        }
    }
    let (inliers, rms) = all.inliers_rms(&h, cos_min, moments.count as usize);
    let plane = h.to_plane(&origin)?.facing_origin();
    Some(RansacResult { plane, inliers, iterations, rms })
}

/// Hypotheses needed to draw one all-inlier 3-point sample with probability `confidence` when a
/// fraction `w` of the points are inliers: log(1 − p) / log(1 − w³).
pub fn iterations_needed(w: f64, confidence: f64) -> f64 {
    let w3 = w.clamp(0.0, 1.0).powi(3);
    if w3 >= 1.0 - 1e-12 {
        return 1.0;
    }
    if w3 <= 0.0 {
        return f64::INFINITY;
    }
    let p = confidence.clamp(0.0, 1.0 - 1e-15);
    ((1.0 - p).ln() / (1.0 - w3).ln()).max(1.0)
}

/// Least-squares plane through points (centroid + smallest eigenvector of the covariance).
/// Non-finite points are skipped; None with fewer than 3 usable points or collinear points. The
/// plane is returned with d ≥ 0.
pub fn least_squares_plane(points: &[Vector3<f64>]) -> Option<Plane> {
    let c = finite_centroid(points)?;
    let mut m = PointMoments::default();
    for p in points.iter().filter(|p| p.iter().all(|v| v.is_finite())) {
        m.add(&(p - c));
    }
    let local = m.plane()?;
    Plane::new(local.n.into_inner(), local.d - local.n.dot(&c)).map(|p| p.facing_origin())
}

/// Running first and second moments of a point set, for least-squares planes that are built up
/// incrementally (several frames' points of one plane) or merged. Accumulate points near the
/// origin (subtract a rough centre first) for best precision.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PointMoments {
    pub count: f64,
    pub sum: Vector3<f64>,
    /// Σ p pᵀ.
    pub outer: Matrix3<f64>,
}

impl PointMoments {
    #[inline]
    pub fn add(&mut self, p: &Vector3<f64>) {
        self.add_weighted(p, 1.0);
    }

    #[inline]
    pub fn add_weighted(&mut self, p: &Vector3<f64>, w: f64) {
        self.count += w;
        self.sum += p * w;
        self.outer += p * p.transpose() * w;
    }

    pub fn merge(&mut self, other: &PointMoments) {
        self.count += other.count;
        self.sum += other.sum;
        self.outer += other.outer;
    }

    /// Centroid of the accumulated points.
    pub fn centroid(&self) -> Option<Vector3<f64>> {
        (self.count > 0.0).then(|| self.sum / self.count)
    }

    /// The least-squares plane (any orientation); None for fewer than 3 points or a degenerate
    /// (collinear or non-finite) set.
    pub fn plane(&self) -> Option<Plane> {
        if !(self.count >= 3.0) {
            return None;
        }
        let c = self.sum / self.count;
        let cov = self.outer / self.count - c * c.transpose();
        if !cov.iter().all(|v| v.is_finite()) {
            return None;
        }
        let eig = cov.symmetric_eigen();
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        let (l1, l2) = (eig.eigenvalues[order[1]], eig.eigenvalues[order[2]]);
        // Collinear points: two vanishing eigenvalues, the normal is undetermined.
        if !(l2 > 0.0) || l1 <= 1e-12 * l2 {
            return None;
        }
        let n: Vector3<f64> = eig.eigenvectors.column(order[0]).into_owned();
        Plane::new(n, -n.dot(&c))
    }

    /// Mean squared distance of the accumulated points to `plane`.
    pub fn mean_squared_distance(&self, plane: &Plane) -> Option<f64> {
        if !(self.count > 0.0) {
            return None;
        }
        let n = plane.n.into_inner();
        // E[(n·p + d)²] = nᵀ E[ppᵀ] n + 2 d n·E[p] + d².
        let e_pp = self.outer / self.count;
        let e_p = self.sum / self.count;
        Some(((n.transpose() * e_pp * n)[0] + 2.0 * plane.d * n.dot(&e_p) + plane.d * plane.d).max(0.0))
    }
}

/// Fits one plane to points gathered from several frames (already moved into one frame, e.g. the
/// world frame): least squares over all of them, each frame's points weighted equally per point.
/// None when fewer than 3 usable points or the union is degenerate. d ≥ 0.
pub fn least_squares_plane_multi(sets: &[&[Vector3<f64>]]) -> Option<Plane> {
    let mut all = PointMoments::default();
    let mut n = 0usize;
    let mut c = Vector3::zeros();
    for p in sets.iter().flat_map(|s| s.iter()).filter(|p| p.iter().all(|v| v.is_finite())) {
        c += p;
        n += 1;
    }
    if n < 3 {
        return None;
    }
    c /= n as f64;
    for p in sets.iter().flat_map(|s| s.iter()).filter(|p| p.iter().all(|v| v.is_finite())) {
        all.add(&(p - c));
    }
    let local = all.plane()?;
    Plane::new(local.n.into_inner(), local.d - local.n.dot(&c)).map(|p| p.facing_origin())
}

fn finite_centroid(points: &[Vector3<f64>]) -> Option<Vector3<f64>> {
    let mut c = Vector3::zeros();
    let mut k = 0usize;
    for p in points.iter().filter(|p| p.iter().all(|v| v.is_finite())) {
        c += p;
        k += 1;
    }
    (k >= 3).then(|| c / k as f64)
}

/// A plane hypothesis in the centred f32 frame: a·x + b·y + c·z + d = 0, (a, b, c) unit.
#[derive(Clone, Copy, Debug)]
struct Hyp {
    n: [f32; 3],
    d: f32,
}

impl Hyp {
    fn from_points(p0: [f32; 3], p1: [f32; 3], p2: [f32; 3]) -> Option<Hyp> {
        let v = |p: [f32; 3]| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
        let (a, b, c) = (v(p0), v(p1), v(p2));
        let e1 = b - a;
        let e2 = c - a;
        let n = e1.cross(&e2);
        let nn = n.norm();
        // Near-collinear samples (sine of the angle below 1e-4) give unstable normals.
        if !(nn > 1e-4 * e1.norm() * e2.norm()) {
            return None;
        }
        let n = n / nn;
        Some(Hyp { n: [n.x as f32, n.y as f32, n.z as f32], d: -n.dot(&a) as f32 })
    }

    fn to_plane(self, origin: &Vector3<f64>) -> Option<Plane> {
        let n = Vector3::new(self.n[0] as f64, self.n[1] as f64, self.n[2] as f64);
        let p = Plane::new(n, self.d as f64)?;
        Plane::new(p.n.into_inner(), p.d - p.n.dot(origin))
    }
}

#[derive(Clone, Copy, Debug)]
struct Score {
    /// Σ min((dist / tol)², 1), outliers by normal cost 1.
    cost: f64,
    count: u32,
}

const LANES: usize = 8;
const MLANES: usize = 8;

/// Centred points as f32 structure of arrays, with 1/tol² (one value when the tolerance is fixed,
/// else one per point) and optional unit normals. `nfree` is 2 for points whose normal is
/// unknown, so |cos| + nfree ≥ cos_min always holds.
struct Soa {
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    /// Per-point 1/tol²; empty when `w_fixed` applies to all.
    w: Vec<f32>,
    w_fixed: f32,
    nx: Vec<f32>,
    ny: Vec<f32>,
    nz: Vec<f32>,
    nfree: Vec<f32>,
    has_normals: bool,
    /// Original index of each entry (subset) or None for the identity.
    index: Option<Vec<u32>>,
}

fn inv_sq(t: f64) -> f32 {
    if t > 0.0 && t.is_finite() {
        (1.0 / (t * t)) as f32
    } else {
        f32::NAN
    }
}

impl Soa {
    fn build(
        points: &[Vector3<f64>],
        tolerance: Tolerance<'_>,
        normals: Option<&[Vector3<f64>]>,
        origin: &Vector3<f64>,
        subset: Option<&[u32]>,
    ) -> Soa {
        let len = subset.map_or(points.len(), |s| s.len());
        let idx = |k: usize| subset.map_or(k, |s| s[k] as usize);
        let (o0, o1, o2) = (origin.x, origin.y, origin.z);
        let mut s = Soa {
            x: (0..len).map(|k| (points[idx(k)].x - o0) as f32).collect(),
            y: (0..len).map(|k| (points[idx(k)].y - o1) as f32).collect(),
            z: (0..len).map(|k| (points[idx(k)].z - o2) as f32).collect(),
            w: Vec::new(),
            w_fixed: 0.0,
            nx: Vec::new(),
            ny: Vec::new(),
            nz: Vec::new(),
            nfree: Vec::new(),
            has_normals: normals.is_some(),
            index: subset.map(|s| s.to_vec()),
        };
        match tolerance {
            Tolerance::Fixed(t) => s.w_fixed = inv_sq(t),
            Tolerance::PerPoint(t) => s.w = (0..len).map(|k| inv_sq(t[idx(k)])).collect(),
        }
        if let Some(normals) = normals {
            s.nx.reserve(len);
            s.ny.reserve(len);
            s.nz.reserve(len);
            s.nfree.reserve(len);
            for k in 0..len {
                let v = normals[idx(k)];
                let norm = v.norm();
                if norm > 1e-12 && norm.is_finite() {
                    let u = v / norm;
                    s.nx.push(u.x as f32);
                    s.ny.push(u.y as f32);
                    s.nz.push(u.z as f32);
                    s.nfree.push(0.0);
                } else {
                    s.nx.push(0.0);
                    s.ny.push(0.0);
                    s.nz.push(0.0);
                    s.nfree.push(2.0);
                }
            }
        }
        s
    }

    fn len(&self) -> usize {
        self.x.len()
    }

    #[inline]
    fn point(&self, k: usize) -> [f32; 3] {
        [self.x[k], self.y[k], self.z[k]]
    }

    #[inline]
    fn weight(&self, k: usize) -> f32 {
        if self.w.is_empty() {
            self.w_fixed
        } else {
            self.w[k]
        }
    }

    #[inline]
    fn normal_agrees(&self, k: usize, h: &Hyp, cos_min: f32) -> bool {
        (h.n[0] * self.nx[k] + h.n[1] * self.ny[k] + h.n[2] * self.nz[k]).abs() + self.nfree[k] >= cos_min
    }

    /// Normalised squared residual of entry k: (dist/tol)², +∞ when the normal disagrees, NaN for
    /// unusable points (never an inlier, cost 1).
    #[inline(always)]
    fn residual(&self, k: usize, h: &Hyp, cos_min: f32) -> f32 {
        let d = h.n[0] * self.x[k] + h.n[1] * self.y[k] + h.n[2] * self.z[k] + h.d;
        let r = d * d * self.weight(k);
        if self.has_normals && !self.normal_agrees(k, h, cos_min) {
            f32::INFINITY
        } else {
            r
        }
    }

    /// MSAC cost and inlier count of `h`.
    fn score(&self, h: &Hyp, cos_min: f32) -> Score {
        self.pass::<false>(h, cos_min).0
    }

    /// Cost, count and the inliers' moments (centred frame) in one pass.
    fn score_moments(&self, h: &Hyp, cos_min: f32) -> (Score, PointMoments) {
        self.pass::<true>(h, cos_min)
    }

    fn pass<const MOMENTS: bool>(&self, h: &Hyp, cos_min: f32) -> (Score, PointMoments) {
        // Ten moment accumulators per lane must stay in registers: fewer lanes when they are on.
        if MOMENTS {
            match (self.has_normals, self.w.is_empty()) {
                (false, true) => self.pass_impl::<MOMENTS, false, false, MLANES>(h, cos_min),
                (false, false) => self.pass_impl::<MOMENTS, false, true, MLANES>(h, cos_min),
                (true, true) => self.pass_impl::<MOMENTS, true, false, MLANES>(h, cos_min),
                (true, false) => self.pass_impl::<MOMENTS, true, true, MLANES>(h, cos_min),
            }
        } else {
            match (self.has_normals, self.w.is_empty()) {
                (false, true) => self.pass_impl::<MOMENTS, false, false, LANES>(h, cos_min),
                (false, false) => self.pass_impl::<MOMENTS, false, true, LANES>(h, cos_min),
                (true, true) => self.pass_impl::<MOMENTS, true, false, LANES>(h, cos_min),
                (true, false) => self.pass_impl::<MOMENTS, true, true, LANES>(h, cos_min),
            }
        }
    }

    /// Lane-blocked so the reductions vectorise (f32 sums are not reassociated otherwise); lane
    /// sums are flushed into f64 every block, which keeps them exact enough for the refit.
    fn pass_impl<const MOMENTS: bool, const NORMALS: bool, const PER_POINT: bool, const L: usize>(
        &self,
        h: &Hyp,
        cos_min: f32,
    ) -> (Score, PointMoments) {
        const BLOCK: usize = 256;
        let n = self.len();
        let (a, b, c, d) = (h.n[0], h.n[1], h.n[2], h.d);
        let wf = self.w_fixed;
        let mut total_cost = 0f64;
        let mut count = 0u64;
        // count, x, y, z, xx, xy, xz, yy, yz, zz
        let mut mom = [0f64; 10];
        let full = n / L * L;
        let (xs, ys, zs) = (&self.x[..], &self.y[..], &self.z[..]);
        let ws = &self.w[..];
        let (nxs, nys, nzs, nfs) = (&self.nx[..], &self.ny[..], &self.nz[..], &self.nfree[..]);
        let mut k0 = 0;
        while k0 < full {
            let k1 = (k0 + BLOCK).min(full);
            let mut cost = [0f32; L];
            let mut cnt = [0u32; L];
            let (mut m0, mut m1, mut m2, mut m3, mut m4) = ([0f32; L], [0f32; L], [0f32; L], [0f32; L], [0f32; L]);
            let (mut m5, mut m6, mut m7, mut m8, mut m9) = ([0f32; L], [0f32; L], [0f32; L], [0f32; L], [0f32; L]);
            let mut k = k0;
            while k < k1 {
                // Fixed-length sub-slices: one bounds check per chunk, none per lane, so the
                // lane loop vectorises.
                let (bx, by, bz) = (&xs[k..k + L], &ys[k..k + L], &zs[k..k + L]);
                let bw = &ws[k * PER_POINT as usize..k * PER_POINT as usize + L * PER_POINT as usize];
                let nk = k * NORMALS as usize;
                let nl = L * NORMALS as usize;
                let (bnx, bny, bnz, bnf) = (&nxs[nk..nk + nl], &nys[nk..nk + nl], &nzs[nk..nk + nl], &nfs[nk..nk + nl]);
                for l in 0..L {
                    let (x, y, z) = (bx[l], by[l], bz[l]);
                    let dist = a * x + b * y + c * z + d;
                    let w = if PER_POINT { bw[l] } else { wf };
                    let mut r = dist * dist * w;
                    if NORMALS {
                        let cs = (a * bnx[l] + b * bny[l] + c * bnz[l]).abs() + bnf[l];
                        r = if cs >= cos_min { r } else { f32::INFINITY };
                    }
                    cost[l] += r.min(1.0);
                    let inl = r <= 1.0;
                    cnt[l] += inl as u32;
                    if MOMENTS {
                        let (mx, my, mz) = if inl { (x, y, z) } else { (0.0, 0.0, 0.0) };
                        m0[l] += if inl { 1.0 } else { 0.0 };
                        m1[l] += mx;
                        m2[l] += my;
                        m3[l] += mz;
                        m4[l] += mx * x;
                        m5[l] += mx * y;
                        m6[l] += mx * z;
                        m7[l] += my * y;
                        m8[l] += my * z;
                        m9[l] += mz * z;
                    }
                }
                k += L;
            }
            total_cost += cost.iter().map(|&v| v as f64).sum::<f64>();
            count += cnt.iter().map(|&v| v as u64).sum::<u64>();
            if MOMENTS {
                for (m, lanes) in mom.iter_mut().zip([m0, m1, m2, m3, m4, m5, m6, m7, m8, m9]) {
                    *m += lanes.iter().map(|&v| v as f64).sum::<f64>();
                }
            }
            k0 = k1;
        }
        for i in full..n {
            let r = self.residual(i, h, cos_min);
            total_cost += r.min(1.0) as f64;
            if r <= 1.0 {
                count += 1;
                if MOMENTS {
                    let (x, y, z) = (self.x[i] as f64, self.y[i] as f64, self.z[i] as f64);
                    let add = [1.0, x, y, z, x * x, x * y, x * z, y * y, y * z, z * z];
                    mom.iter_mut().zip(add).for_each(|(m, v)| *m += v);
                }
            }
        }
        let m = PointMoments {
            count: mom[0],
            sum: Vector3::new(mom[1], mom[2], mom[3]),
            outer: Matrix3::new(mom[4], mom[5], mom[6], mom[5], mom[7], mom[8], mom[6], mom[8], mom[9]),
        };
        (Score { cost: total_cost, count: count as u32 }, m)
    }

    /// Indices of the inliers of `h` and the RMS of their distances. Residuals are computed a
    /// block at a time by the vectorised kernel, then the block's inliers are collected.
    fn inliers_rms(&self, h: &Hyp, cos_min: f32, expected: usize) -> (Vec<u32>, f64) {
        const BLOCK: usize = 256;
        let n = self.len();
        let mut out = Vec::with_capacity(expected);
        let mut ss = 0f64;
        let mut dist = [0f32; BLOCK];
        let mut res = [0f32; BLOCK];
        let mut k0 = 0;
        while k0 < n {
            let len = BLOCK.min(n - k0);
            self.residual_block(h, cos_min, k0, &mut dist[..len], &mut res[..len]);
            for l in 0..len {
                if res[l] <= 1.0 {
                    let k = k0 + l;
                    out.push(self.index.as_ref().map_or(k as u32, |ix| ix[k]));
                    ss += (dist[l] as f64).powi(2);
                }
            }
            k0 += len;
        }
        let rms = if out.is_empty() { 0.0 } else { (ss / out.len() as f64).sqrt() };
        (out, rms)
    }

    /// Signed distances and normalised squared residuals of entries k0.. into the buffers.
    fn residual_block(&self, h: &Hyp, cos_min: f32, k0: usize, dist: &mut [f32], res: &mut [f32]) {
        let len = dist.len().min(res.len());
        let (a, b, c, d) = (h.n[0], h.n[1], h.n[2], h.d);
        let (xs, ys, zs) = (&self.x[k0..k0 + len], &self.y[k0..k0 + len], &self.z[k0..k0 + len]);
        for l in 0..len {
            dist[l] = a * xs[l] + b * ys[l] + c * zs[l] + d;
        }
        if self.w.is_empty() {
            let w = self.w_fixed;
            for l in 0..len {
                res[l] = dist[l] * dist[l] * w;
            }
        } else {
            let ws = &self.w[k0..k0 + len];
            for l in 0..len {
                res[l] = dist[l] * dist[l] * ws[l];
            }
        }
        if self.has_normals {
            for l in 0..len {
                let k = k0 + l;
                let cs = (a * self.nx[k] + b * self.ny[k] + c * self.nz[k]).abs() + self.nfree[k];
                if cs < cos_min {
                    res[l] = f32::INFINITY;
                }
            }
        }
    }
}

impl PointMoments {
    fn plane_hyp(&self) -> Option<Hyp> {
        let p = self.plane()?;
        Some(Hyp { n: [p.n.x as f32, p.n.y as f32, p.n.z as f32], d: p.d as f32 })
    }
}
