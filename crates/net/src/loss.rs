//! PlaneRecover's training loss (`RecoverPlane.py::build_train_graph`, spec planerecover.md §3).
//!
//! For each of the four scales s (H/2^s × W/2^s): depth and label are area-downsampled, the
//! intrinsics divided by 2^s, and
//!   L_s = Σ_{p<m} mean_{b,q}( S_p(q)·|p_pᵀQ(q) − 1| ) + α·mean_{b,q}( −y·log P_plane − (1−y)·log P_non )
//! with S = softmax(logits), Q(q) = D(q)·K_s⁻¹[x, y, 1]ᵀ, P_plane = Σ_{p<m} S_p, P_non = S_m.
//! The total is Σ_s L_s with equal weights.
//!
//! Pixel grid: x = 0..W−1, y = 0..H−1 without the +0.5 centre offset, as PlaneRecover's
//! `meshgrid` (this differs from planeforge's pixel-centre convention on purpose: the trained
//! planes must mean the same as the original's).
//!
//! The original has no valid-depth mask (a hole costs 1 for every plane). [`LossConfig::mask_invalid`]
//! adds one: depth is averaged over valid pixels only when downsampling, and the depth term is a
//! mean over pixels whose whole footprint has depth.
//!
//! [`LossConfig::assign`] (not in PlaneRecover) adds, per scale and weighted by it,
//!   A_s = mean_{b,q}( w(q)·( min_p |p_pᵀQ(q) − 1| − log S_{p*(q)}(q) ) ),  p* = argmin_p |p_pᵀQ(q) − 1|,
//! with w = 1 at pixels labelled planar (≥ 0.5) that have depth, 0 elsewhere, and then lets the
//! soft depth term train the segmentation only (the planes are constants in it). Each plane is
//! fitted to the pixels it fits best and the segmentation is taught that plane, as in k-planes
//! clustering. The soft term alone fits every plane to the pixels in proportion to S, which early
//! in a short run is nearly the same for every plane: all five planes then drift to one compromise
//! and the segmentation can only ever pick one of them.
use crate::model::{NetOutput, NUM_PLANES, SEG_CHANNELS};
use burn::tensor::activation::softmax;
use burn::tensor::module::avg_pool2d;
use burn::tensor::ops::AvgPoolOptions;
use burn::tensor::{Device, Tensor, TensorData};

/// Number of output scales the loss sums over.
pub const SCALES: usize = 4;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossConfig {
    /// Weight of the planar/non-planar cross-entropy (`plane_weight`, 0.1).
    pub alpha: f64,
    /// Leave pixels without depth (0) out of the depth term (not in PlaneRecover).
    pub mask_invalid: bool,
    /// Weight of the best-plane assignment terms (module docs); 0 = PlaneRecover's loss.
    pub assign: f64,
}

impl Default for LossConfig {
    fn default() -> Self {
        LossConfig { alpha: 0.1, mask_invalid: false, assign: 0.0 }
    }
}

/// Targets of one batch, full resolution, NCHW.
#[derive(Clone, Debug)]
pub struct Targets {
    /// [B, 1, H, W] metres (0 = no depth).
    pub depth: Tensor<4>,
    /// [B, 1, H, W] 1 = planar, 0 = non-planar (soft values allowed).
    pub label: Tensor<4>,
    /// Per sample (fx, fy, cx, cy) of the full-resolution image.
    pub intrinsics: Vec<[f32; 4]>,
}

/// The loss and its parts (scalars of the autodiff graph; `.into_scalar()` to read).
#[derive(Clone, Debug)]
pub struct LossParts {
    pub total: Tensor<1>,
    pub depth: Tensor<1>,
    pub planar: Tensor<1>,
    /// Σ_s A_s, unweighted (zero when [`LossConfig::assign`] is 0).
    pub assign: Tensor<1>,
}

/// Rays K⁻¹[x, y, 1] per sample at an H × W grid with integer pixel coordinates: [B, 3, H·W].
fn rays(intrinsics: &[[f32; 4]], scale: f32, h: usize, w: usize, device: &Device) -> Tensor<3> {
    let mut v = Vec::with_capacity(intrinsics.len() * 3 * h * w);
    for k in intrinsics {
        let (fx, fy, cx, cy) = (k[0] / scale, k[1] / scale, k[2] / scale, k[3] / scale);
        for _ in 0..h {
            v.extend((0..w).map(|x| (x as f32 - cx) / fx));
        }
        for y in 0..h {
            let ry = (y as f32 - cy) / fy;
            v.extend(std::iter::repeat_n(ry, w));
        }
        v.extend(std::iter::repeat_n(1.0f32, h * w));
    }
    Tensor::from_data(TensorData::new(v, [intrinsics.len(), 3, h * w]), device)
}

fn area_down(x: Tensor<4>, factor: usize) -> Tensor<4> {
    if factor == 1 {
        return x;
    }
    avg_pool2d(x, AvgPoolOptions::new([factor, factor]).with_stride([factor, factor]))
}

/// log Σ exp over dim 1, stable.
fn logsumexp(x: Tensor<4>) -> Tensor<4> {
    let m = x.clone().max_dim(1).detach();
    (x - m.clone()).exp().sum_dim(1).log() + m
}

/// The loss of one scale, unweighted: (depth term, cross-entropy, assignment term; the last is
/// None when [`LossConfig::assign`] is 0).
pub fn scale_loss(
    logits: Tensor<4>,
    planes: Tensor<3>,
    targets: &Targets,
    s: usize,
    cfg: &LossConfig,
) -> (Tensor<1>, Tensor<1>, Option<Tensor<1>>) {
    let [b, k, h, w] = logits.dims();
    assert_eq!(k, SEG_CHANNELS, "segmentation logits must have m + 1 channels");
    let device = logits.device();
    let factor = 1usize << s;
    let m = NUM_PLANES;

    let label = area_down(targets.label.clone(), factor);
    let (depth, weight) = if cfg.mask_invalid {
        let valid_full = targets.depth.clone().greater_elem(0.0).float();
        let valid = area_down(valid_full, factor);
        let depth = area_down(targets.depth.clone(), factor) / valid.clone().clamp_min(1e-6);
        (depth, Some(valid.greater_equal_elem(1.0 - 1e-4).float()))
    } else {
        (area_down(targets.depth.clone(), factor), None)
    };
    debug_assert_eq!(depth.dims(), [b, 1, h, w]);

    // Q = D·K⁻¹[x, y, 1]; pᵀQ for every plane: [B, m, H·W].
    let q = rays(&targets.intrinsics, factor as f32, h, w, &device) * depth.clone().reshape([b, 1, h * w]);
    let pq = planes.matmul(q).reshape([b, m, h, w]);
    let resid = (pq - 1.0).abs();

    let prob = softmax(logits.clone(), 1);
    let soft_resid = if cfg.assign > 0.0 { resid.clone().detach() } else { resid.clone() };
    let per_pixel = (prob.narrow(1, 0, m) * soft_resid).sum_dim(1);
    let depth_term = match weight {
        None => per_pixel.mean(),
        Some(wt) => {
            let count = wt.clone().sum().clamp_min(1.0);
            (per_pixel * wt).sum() / count
        }
    };

    let lse = logsumexp(logits.clone());
    let log_plane = logsumexp(logits.clone().narrow(1, 0, m)) - lse.clone();
    let log_non = logits.clone().narrow(1, m, 1) - lse.clone();
    let assign = (cfg.assign > 0.0).then(|| {
        let fit = label.clone().greater_equal_elem(0.5).float() * depth.clone().greater_elem(0.0).float();
        // min_dim's gradient reaches the best plane only.
        let best = resid.clone().min_dim(1);
        let is_best = resid.detach().lower_equal(best.clone().detach()).float();
        let log_s = logits.narrow(1, 0, m) - lse;
        let ce_best = (is_best * log_s).sum_dim(1).neg();
        ((best + ce_best) * fit).mean()
    });
    let ce = (label.clone().neg() * log_plane - (label.neg() + 1.0) * log_non).mean();
    (depth_term, ce, assign)
}

/// Σ over the four scales of depth term + α·cross-entropy (+ assign·assignment term).
pub fn plane_loss(out: &NetOutput, targets: &Targets, cfg: &LossConfig) -> LossParts {
    let mut depth: Option<Tensor<1>> = None;
    let mut planar: Option<Tensor<1>> = None;
    let mut assign: Option<Tensor<1>> = None;
    for (s, logits) in out.logits.iter().enumerate() {
        let (d, c, a) = scale_loss(logits.clone(), out.planes.clone(), targets, s, cfg);
        if let Some(a) = a {
            assign = Some(match assign {
                None => a,
                Some(acc) => acc + a,
            });
        }
        depth = Some(match depth {
            None => d,
            Some(acc) => acc + d,
        });
        planar = Some(match planar {
            None => c,
            Some(acc) => acc + c,
        });
    }
    let (depth, planar) = match (depth, planar) {
        (Some(d), Some(p)) => (d, p),
        _ => unreachable!("NetOutput always has four scales"),
    };
    let mut total = depth.clone() + planar.clone().mul_scalar(cfg.alpha);
    let assign = match assign {
        Some(a) => {
            total = total + a.clone().mul_scalar(cfg.assign);
            a
        }
        None => depth.zeros_like(),
    };
    LossParts { total, depth, planar, assign }
}
