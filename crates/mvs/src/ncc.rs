//! The matching cost: 1 − NCC between a bilaterally weighted reference window and the source
//! window it maps to through the plane-induced homography, for eight reference pixels at once
//! (eight lanes), plus the same for one pixel in plain scalar code (the reference the lanes are
//! checked and timed against).
//!
//! NCC = Σ w(r − r̄)(s − s̄) / √(Σ w(r − r̄)² · Σ w(s − s̄)²). As Σ w(r − r̄) = 0, the reference part
//! is folded once per pixel into r̂ = w(r − r̄)/√(Σ w(r − r̄)²), and each source window needs three
//! sums only: Σ r̂s, Σ ws and Σ ws².
use crate::image::{Gray, Sampler};
use crate::view::{Intrinsics, SourceView};
use wide::{f32x8, i32x8};

/// Most samples a window may have (8 × 8).
pub const MAX_SAMPLES: usize = 64;
/// Cost of a view that cannot be matched (outside the image, behind the camera, flat window).
pub const MAX_COST: f32 = 2.0;
/// Below this variance (intensities in [0, 1]) a window is flat and its NCC meaningless.
const MIN_VARIANCE: f32 = 1e-5;

/// Sample offsets and spatial weights of the matching window.
#[derive(Clone, Debug)]
pub struct Window {
    pub dx: Vec<f32>,
    pub dy: Vec<f32>,
    pub spatial: Vec<f32>,
    /// 1 / (2 σ_color²).
    pub color_k: f32,
}

impl Window {
    /// Offsets −radius, −radius + step, …, ≤ radius on each axis.
    pub fn offsets(radius: usize, step: usize) -> Vec<i32> {
        (0..).map(|i| -(radius as i32) + (i * step) as i32).take_while(|&o| o <= radius as i32).collect()
    }
    pub fn count(radius: usize, step: usize) -> usize {
        Self::offsets(radius, step).len().pow(2)
    }
    pub fn new(radius: usize, step: usize, sigma_spatial: f32, sigma_color: f32) -> Window {
        let offs = Self::offsets(radius, step);
        let (mut dx, mut dy, mut spatial) = (Vec::new(), Vec::new(), Vec::new());
        for &oy in &offs {
            for &ox in &offs {
                dx.push(ox as f32);
                dy.push(oy as f32);
                spatial.push((-((ox * ox + oy * oy) as f32) / (2.0 * sigma_spatial * sigma_spatial)).exp());
            }
        }
        assert!(dx.len() <= MAX_SAMPLES);
        Window { dx, dy, spatial, color_k: 1.0 / (2.0 * sigma_color * sigma_color) }
    }
    pub fn len(&self) -> usize {
        self.dx.len()
    }
    pub fn is_empty(&self) -> bool {
        self.dx.is_empty()
    }
}

/// Eight reference pixels of one row: their centres and rays.
#[derive(Clone, Copy)]
pub struct Lanes {
    pub cols: [usize; 8],
    pub row: usize,
    pub px: f32x8,
    pub py: f32x8,
    pub ray: [f32x8; 3],
}

impl Lanes {
    pub fn new(cols: [usize; 8], row: usize, k: &Intrinsics) -> Lanes {
        let px = f32x8::new(cols.map(|c| c as f32 + 0.5));
        let py = f32x8::splat(row as f32 + 0.5);
        let ray = [
            (px - f32x8::splat(k.cx)) / f32x8::splat(k.fx),
            (py - f32x8::splat(k.cy)) / f32x8::splat(k.fy),
            f32x8::ONE,
        ];
        Lanes { cols, row, px, py, ray }
    }
}

/// The reference window of eight pixels, folded as the module comment says.
pub struct RefPatch {
    pub w: [f32x8; MAX_SAMPLES],
    pub rn: [f32x8; MAX_SAMPLES],
    pub inv_sum_w: f32x8,
    /// All-ones lanes where the reference window has texture.
    pub textured: f32x8,
}

impl RefPatch {
    pub fn new(win: &Window, img: &Gray, lanes: &Lanes) -> RefPatch {
        let n = win.len();
        let mut w = [f32x8::ZERO; MAX_SAMPLES];
        let mut r = [f32x8::ZERO; MAX_SAMPLES];
        let row = lanes.row as isize;
        let centre = f32x8::new(lanes.cols.map(|c| img.at(c, lanes.row)));
        let (mut sw, mut swr, mut swr2) = (f32x8::ZERO, f32x8::ZERO, f32x8::ZERO);
        let ck = f32x8::splat(-win.color_k);
        for k in 0..n {
            let (ox, oy) = (win.dx[k] as isize, win.dy[k] as isize);
            let v = f32x8::new(lanes.cols.map(|c| img.at_clamped(c as isize + ox, row + oy)));
            let dc = v - centre;
            let wk = f32x8::splat(win.spatial[k]) * (ck * dc * dc).exp();
            sw += wk;
            swr = wk.mul_add(v, swr);
            swr2 = (wk * v).mul_add(v, swr2);
            w[k] = wk;
            r[k] = v;
        }
        let inv_sum_w = f32x8::ONE / sw;
        let mean = swr * inv_sum_w;
        let var = swr2 * inv_sum_w - mean * mean;
        let textured = var.simd_gt(f32x8::splat(MIN_VARIANCE));
        let norm = f32x8::ONE / (var * sw).fast_max(f32x8::splat(1e-12)).sqrt();
        let mut rn = [f32x8::ZERO; MAX_SAMPLES];
        for k in 0..n {
            rn[k] = w[k] * (r[k] - mean) * norm;
        }
        RefPatch { w, rn, inv_sum_w, textured }
    }
}

/// Eight plane hypotheses: z-depth and unit normal in the reference camera frame.
#[derive(Clone, Copy)]
pub struct Hyp8 {
    pub d: f32x8,
    pub n: [f32x8; 3],
}

/// What one view says of eight hypotheses.
#[derive(Clone, Copy)]
pub struct ViewCost {
    /// 1 − NCC in [0, 2]; MAX_COST where the view cannot match.
    pub photo: f32x8,
    /// Cosine of the triangulation angle at the hypothesis' point.
    pub cos_angle: f32x8,
    /// Forward-backward reprojection error in pixels (geometric pass; f32::MAX where the source
    /// has no depth, 0 in the photometric pass).
    pub geo_err: f32x8,
}

#[inline(always)]
fn dot3(a: &[f32x8; 3], b: &[f32x8; 3]) -> f32x8 {
    a[0].mul_add(b[0], a[1].mul_add(b[1], a[2] * b[2]))
}

/// The homography's image of the reference pixel centre (hc) and its steps along x and y.
struct Warp {
    hc: [f32x8; 3],
    h0: [f32x8; 3],
    h1: [f32x8; 3],
}

#[inline(always)]
fn warp(k_ref: &Intrinsics, lanes: &Lanes, hyp: &Hyp8, v: &SourceView) -> (Warp, [f32x8; 3]) {
    let x = [hyp.d * lanes.ray[0], hyp.d * lanes.ray[1], hyp.d];
    // Plane n·X + p = 0 through X; M = R − t nᵀ / p maps the plane's points to the source frame.
    let p = -dot3(&hyp.n, &x);
    let inv_p = f32x8::ONE / p;
    let s = |v: f32| f32x8::splat(v);
    let mut m = [[f32x8::ZERO; 3]; 3];
    for i in 0..3 {
        let ti = s(v.t[i]) * inv_p;
        for j in 0..3 {
            m[i][j] = s(v.r[i][j]) - ti * hyp.n[j];
        }
    }
    let ks = &v.k;
    let kmul = |a: [f32x8; 3]| [s(ks.fx).mul_add(a[0], s(ks.cx) * a[2]), s(ks.fy).mul_add(a[1], s(ks.cy) * a[2]), a[2]];
    // H·(px, py, 1) = K_s·M·ray; the columns of H scaled by K_ref⁻¹ give the steps per pixel.
    let mr = [0, 1, 2].map(|i| dot3(&m[i], &lanes.ray));
    let (ifx, ify) = (s(1.0 / k_ref.fx), s(1.0 / k_ref.fy));
    let hc = kmul(mr);
    let h0 = kmul([m[0][0] * ifx, m[1][0] * ifx, m[2][0] * ifx]);
    let h1 = kmul([m[0][1] * ify, m[1][1] * ify, m[2][1] * ify]);
    (Warp { hc, h0, h1 }, x)
}

/// The cost of eight hypotheses in one source view.
#[inline]
pub fn cost8(
    win: &Window,
    patch: &RefPatch,
    k_ref: &Intrinsics,
    lanes: &Lanes,
    hyp: &Hyp8,
    v: &SourceView,
) -> ViewCost {
    let s = |v: f32| f32x8::splat(v);
    let (wp, x) = warp(k_ref, lanes, hyp, v);
    // Triangulation angle between the rays from both centres.
    let b = [x[0] - s(v.center[0]), x[1] - s(v.center[1]), x[2] - s(v.center[2])];
    let cos_angle = dot3(&x, &b) / (dot3(&x, &x) * dot3(&b, &b)).sqrt();

    let img: &Sampler = v.image;
    let (wf, hf) = (img.width as f32, img.height as f32);
    let izc = f32x8::ONE / wp.hc[2];
    let (xc, yc) = (wp.hc[0] * izc, wp.hc[1] * izc);
    let inside = wp.hc[2].simd_gt(f32x8::ZERO)
        & xc.simd_gt(f32x8::ZERO)
        & xc.simd_lt(s(wf))
        & yc.simd_gt(f32x8::ZERO)
        & yc.simd_lt(s(hf));
    let valid = inside & patch.textured;
    if !valid.any() {
        return ViewCost { photo: s(MAX_COST), cos_angle, geo_err: s(if v.depth.is_some() { f32::MAX } else { 0.0 }) };
    }

    let (xmax, ymax) = (s(wf - 1.0), s(hf - 1.0));
    let (x0max, y0max) = (i32x8::splat(img.width as i32 - 2), i32x8::splat(img.height as i32 - 2));
    let wv = s(img.width as f32);
    let half = s(0.5);
    let (mut sa, mut sb, mut sc) = (f32x8::ZERO, f32x8::ZERO, f32x8::ZERO);
    for k in 0..win.len() {
        let (dx, dy) = (s(win.dx[k]), s(win.dy[k]));
        let hx = dy.mul_add(wp.h1[0], dx.mul_add(wp.h0[0], wp.hc[0]));
        let hy = dy.mul_add(wp.h1[1], dx.mul_add(wp.h0[1], wp.hc[1]));
        let hz = dy.mul_add(wp.h1[2], dx.mul_add(wp.h0[2], wp.hc[2]));
        // Exact division: `recip` is a 12-bit estimate on SSE, a tenth of a pixel at x = 500.
        let iz = f32x8::ONE / hz;
        let xs = (hx * iz - half).fast_max(f32x8::ZERO).fast_min(xmax);
        let ys = (hy * iz - half).fast_max(f32x8::ZERO).fast_min(ymax);
        let x0 = xs.fast_trunc_int().min(x0max);
        let y0 = ys.fast_trunc_int().min(y0max);
        let (x0f, y0f) = (f32x8::from_i32x8(x0), f32x8::from_i32x8(y0));
        let fx = xs - x0f;
        let fy = ys - y0f;
        // Linear index of the cell's top-left pixel; exact in f32 below 2^24 pixels.
        let i = y0f.mul_add(wv, x0f).fast_trunc_int().to_array();
        let (tl, tr, bl, br) = img.gather(i);
        let top = fx.mul_add(tr - tl, tl);
        let bottom = fx.mul_add(br - bl, bl);
        let val = fy.mul_add(bottom - top, top);
        sa = patch.rn[k].mul_add(val, sa);
        let wval = patch.w[k] * val;
        sb += wval;
        sc = wval.mul_add(val, sc);
    }
    let var_w = sc - sb * sb * patch.inv_sum_w;
    let textured_src = (var_w * patch.inv_sum_w).simd_gt(s(MIN_VARIANCE));
    let ncc = sa / var_w.fast_max(s(1e-12)).sqrt();
    let cost = (f32x8::ONE - ncc).max(f32x8::ZERO).min(s(MAX_COST));
    let photo = (valid & textured_src).select(cost, s(MAX_COST));

    let geo_err = match v.depth {
        None => f32x8::ZERO,
        Some(depth) => {
            // Forward-backward: the source's depth at the projection, back into the reference.
            let (xa, ya, ina) = (xc.to_array(), yc.to_array(), inside.to_bitmask());
            let mut ds = [0f32; 8];
            for l in 0..8 {
                if ina & (1 << l) != 0 {
                    let (c, r) = (xa[l] as usize, ya[l] as usize);
                    if c < img.width && r < img.height {
                        ds[l] = depth[r * img.width + c];
                    }
                }
            }
            let ds = f32x8::new(ds);
            let has = ds.simd_gt(f32x8::ZERO);
            let xsrc = [ds * (xc - s(v.k.cx)) * s(1.0 / v.k.fx), ds * (yc - s(v.k.cy)) * s(1.0 / v.k.fy), ds];
            let back = [0, 1, 2].map(|i| dot3(&v.r_inv[i].map(s), &xsrc) + s(v.t_inv[i]));
            let iz = f32x8::ONE / back[2];
            let xr = s(k_ref.fx).mul_add(back[0] * iz, s(k_ref.cx));
            let yr = s(k_ref.fy).mul_add(back[1] * iz, s(k_ref.cy));
            let (ex, ey) = (xr - lanes.px, yr - lanes.py);
            let err = ex.mul_add(ex, ey * ey).sqrt();
            (has & back[2].simd_gt(f32x8::ZERO)).select(err, s(f32::MAX))
        }
    };
    ViewCost { photo, cos_angle, geo_err }
}

/// The same cost for one pixel, written plainly: the reference for tests and for timing the lanes.
pub fn cost1(
    win: &Window,
    img_ref: &Gray,
    k_ref: &Intrinsics,
    col: usize,
    row: usize,
    d: f32,
    n: [f32; 3],
    v: &SourceView,
) -> f32 {
    let ray = k_ref.ray(col, row);
    let x = [d * ray[0], d * ray[1], d];
    let p = -(n[0] * x[0] + n[1] * x[1] + n[2] * x[2]);
    let mut m = [[0f32; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            m[i][j] = v.r[i][j] - v.t[i] * n[j] / p;
        }
    }
    let centre = img_ref.at(col, row);
    let img = v.image;
    let (mut sw, mut swr, mut swr2, mut sws, mut sws2, mut swrs) = (0f32, 0f32, 0f32, 0f32, 0f32, 0f32);
    let mut inside = true;
    for k in 0..win.len() {
        let r = img_ref.at_clamped(col as isize + win.dx[k] as isize, row as isize + win.dy[k] as isize);
        let w = win.spatial[k] * (-(r - centre) * (r - centre) * win.color_k).exp();
        // The sample's ray, mapped through M and projected with the source intrinsics.
        let q = [
            (col as f32 + 0.5 + win.dx[k] - k_ref.cx) / k_ref.fx,
            (row as f32 + 0.5 + win.dy[k] - k_ref.cy) / k_ref.fy,
            1.0,
        ];
        let y = [0, 1, 2].map(|i| m[i][0] * q[0] + m[i][1] * q[1] + m[i][2] * q[2]);
        let (u, vv) = (v.k.fx * y[0] / y[2] + v.k.cx, v.k.fy * y[1] / y[2] + v.k.cy);
        if k == 0 {
            // Validity is judged at the pixel centre, as in the lanes.
            let yc = [0, 1, 2].map(|i| m[i][0] * ray[0] + m[i][1] * ray[1] + m[i][2]);
            let (uc, vc) = (v.k.fx * yc[0] / yc[2] + v.k.cx, v.k.fy * yc[1] / yc[2] + v.k.cy);
            inside = yc[2] > 0.0 && uc > 0.0 && uc < img.width as f32 && vc > 0.0 && vc < img.height as f32;
        }
        let s = img.sample(u, vv);
        sw += w;
        swr += w * r;
        swr2 += w * r * r;
        sws += w * s;
        sws2 += w * s * s;
        swrs += w * r * s;
    }
    let (mr, ms) = (swr / sw, sws / sw);
    let (vr, vs) = (swr2 / sw - mr * mr, sws2 / sw - ms * ms);
    if !inside || vr <= MIN_VARIANCE || vs <= MIN_VARIANCE {
        return MAX_COST;
    }
    let ncc = (swrs / sw - mr * ms) / (vr * vs).sqrt();
    (1.0 - ncc).clamp(0.0, MAX_COST)
}
