//! Depth from planes and the depth-error families: PlaneRecover's `test_SYNTHIA.py` errors
//! (metrics.md §2) and PlaneRCNN/PlaneTR's `evaluateDepths` (§3.7).
use crate::plane::Plane;
use nalgebra::Vector3;
use serde::Serialize;

/// Stand-in depth where a predicted plane is parallel to the ray or behind the camera
/// (PlaneRecover's lower clip, metres).
pub const MIN_DEPTH: f64 = 0.1;

/// z-depth where the camera-frame plane n·X + d = 0 meets the z = 1 ray, z = −d / (n·ray);
/// None when parallel, behind the camera or not finite.
#[inline]
pub fn plane_depth(plane: &Plane, ray: &Vector3<f64>) -> Option<f64> {
    let z = -plane.d / plane.n.dot(ray);
    (z > 0.0 && z.is_finite()).then_some(z)
}

/// A predicted plane's depth for scoring: [`plane_depth`], or [`MIN_DEPTH`] where undefined.
#[inline]
pub fn predicted_depth(plane: &Plane, ray: &Vector3<f64>) -> f64 {
    plane_depth(plane, ray).unwrap_or(MIN_DEPTH)
}

/// Per-image depth errors over the pixels a variant selects.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct DepthErrors {
    pub abs_rel: f64,
    pub sq_rel: f64,
    pub rmse: f64,
    pub rmse_log: f64,
    pub log10: f64,
    pub delta1: f64,
    pub delta2: f64,
    pub delta3: f64,
    pub pixels: u64,
}

/// Running sums of one variant.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct DepthSums {
    n: u64,
    abs_rel: f64,
    sq_rel: f64,
    se: f64,
    se_log: f64,
    log10: f64,
    d: [u64; 3],
}

const LN_10: f64 = std::f64::consts::LN_10;
const D1: f64 = 1.25;
const D2: f64 = 1.25 * 1.25;
const D3: f64 = 1.25 * 1.25 * 1.25;

impl DepthSums {
    /// g: ground truth, p: prediction (both already clamped as the variant wants), with their
    /// natural logs; `rel_den` is the denominator of the relative errors.
    #[inline]
    fn add(&mut self, g: f64, p: f64, ln_g: f64, ln_p: f64, rel_den: f64, ratio: f64) {
        let e = g - p;
        self.n += 1;
        self.abs_rel += e.abs() / rel_den;
        self.sq_rel += e * e / rel_den;
        self.se += e * e;
        self.se_log += (ln_g - ln_p) * (ln_g - ln_p);
        self.log10 += (ln_p - ln_g).abs() / LN_10;
        self.d[0] += (ratio < D1) as u64;
        self.d[1] += (ratio < D2) as u64;
        self.d[2] += (ratio < D3) as u64;
    }

    /// PlaneRecover: pixels predicted planar with 0.1 < g < 100 m, prediction clipped to [0.1, 100].
    #[inline]
    pub fn add_planerecover(&mut self, g: f64, p: f64, ln_g: f64, ln_p: f64) {
        if !(g > 0.1 && g < 100.0) {
            return;
        }
        let pc = p.clamp(0.1, 100.0);
        let ln_pc = if pc == p { ln_p } else { pc.ln() };
        self.add(g, pc, ln_g, ln_pc, g, (g / pc).max(pc / g));
    }

    /// `evaluateDepths`: pixels with g > 1e-4; logs and ratios with both sides floored at 1e-4.
    #[inline]
    pub fn add_evaluate_depths(&mut self, g: f64, p: f64, ln_g: f64, ln_p: f64) {
        if !(g > 1e-4) {
            return;
        }
        let pf = p.max(1e-4);
        let ln_pf = if pf == p { ln_p } else { pf.ln() };
        self.add(g, p, ln_g, ln_pf, g, (p / g).max(g / pf));
    }

    /// Pixel means; None where no pixel qualified (such images are dropped, and counted).
    pub fn finish(&self) -> Option<DepthErrors> {
        if self.n == 0 {
            return None;
        }
        let n = self.n as f64;
        Some(DepthErrors {
            abs_rel: self.abs_rel / n,
            sq_rel: self.sq_rel / n,
            rmse: (self.se / n).sqrt(),
            rmse_log: (self.se_log / n).sqrt(),
            log10: self.log10 / n,
            delta1: self.d[0] as f64 / n,
            delta2: self.d[1] as f64 / n,
            delta3: self.d[2] as f64 / n,
            pixels: self.n,
        })
    }
}
