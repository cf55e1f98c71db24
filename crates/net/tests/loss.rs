//! PlaneRecover's loss against values computed by hand and by a plain f64 re-implementation.
use planeforge_net::burn::tensor::{Device, Tensor, TensorData};
use planeforge_net::loss::{plane_loss, LossConfig, Targets};
use planeforge_net::{NetOutput, NUM_PLANES, SEG_CHANNELS};

fn t4(v: Vec<f32>, s: [usize; 4], d: &Device) -> Tensor<4> {
    Tensor::from_data(TensorData::new(v, s), d)
}

/// Network output with constant logits per channel at all four scales of an `h`×`w` input.
fn constant_output(b: usize, h: usize, w: usize, logit: [f32; 6], planes: [[f32; 3]; 5], d: &Device) -> NetOutput {
    let logits = [0, 1, 2, 3].map(|s| {
        let (hs, ws) = (h >> s, w >> s);
        let mut v = Vec::new();
        for _ in 0..b {
            for l in logit {
                v.extend(std::iter::repeat_n(l, hs * ws));
            }
        }
        t4(v, [b, SEG_CHANNELS, hs, ws], d)
    });
    let p: Vec<f32> = (0..b).flat_map(|_| planes.iter().flatten().copied()).collect();
    NetOutput { planes: Tensor::from_data(TensorData::new(p, [b, NUM_PLANES, 3]), d), logits }
}

fn value(out: &NetOutput, t: &Targets, cfg: LossConfig) -> (f64, f64, f64) {
    let parts = plane_loss(out, t, &cfg);
    (
        parts.total.into_scalar::<f32>() as f64,
        parts.depth.into_scalar::<f32>() as f64,
        parts.planar.into_scalar::<f32>() as f64,
    )
}

#[test]
fn hand_computed_uniform_case() {
    // Zero logits: S_p = 1/6 everywhere. Zero planes: |pᵀQ − 1| = 1 for every pixel, so each
    // scale's depth term is Σ_p S_p = 5/6; with every label 1 the cross-entropy is −ln(5/6).
    let d = Device::flex();
    let (h, w) = (16, 24);
    let out = constant_output(2, h, w, [0.0; 6], [[0.0; 3]; 5], &d);
    let targets = Targets {
        depth: t4(vec![7.5; 2 * h * w], [2, 1, h, w], &d),
        label: t4(vec![1.0; 2 * h * w], [2, 1, h, w], &d),
        intrinsics: vec![[20.0, 20.0, 12.0, 8.0]; 2],
    };
    let (total, depth, ce) = value(&out, &targets, LossConfig::default());
    let expect_depth = 4.0 * 5.0 / 6.0;
    let expect_ce = 4.0 * -(5.0f64 / 6.0).ln();
    assert!((depth - expect_depth).abs() < 1e-5, "{depth}");
    assert!((ce - expect_ce).abs() < 1e-5, "{ce}");
    assert!((total - (expect_depth + 0.1 * expect_ce)).abs() < 1e-5, "{total}");
    // 3.40626 by hand: 4·(0.833333 + 0.1·0.182322).
    assert!((total - 3.40626).abs() < 1e-4);

    // All labels 0: cross-entropy −ln(1/6) = ln 6 per scale.
    let targets0 = Targets { label: t4(vec![0.0; 2 * h * w], [2, 1, h, w], &d), ..targets };
    let (_, _, ce0) = value(&out, &targets0, LossConfig::default());
    assert!((ce0 - 4.0 * 6.0f64.ln()).abs() < 1e-5, "{ce0}");
}

#[test]
fn a_plane_that_explains_the_depth_costs_nothing() {
    // Depth 5 m everywhere is the fronto-parallel plane p = (0, 0, 1/5): pᵀQ = 1 at every pixel
    // and every scale whatever the intrinsics, so only the cross-entropy remains.
    let d = Device::flex();
    let (h, w) = (16, 16);
    let p = [0.0, 0.0, 0.2];
    let out = constant_output(1, h, w, [3.0, 0.0, 0.0, 0.0, 0.0, 1.0], [p; 5], &d);
    let targets = Targets {
        depth: t4(vec![5.0; h * w], [1, 1, h, w], &d),
        label: t4(vec![1.0; h * w], [1, 1, h, w], &d),
        intrinsics: vec![[13.0, 17.0, 7.0, 9.0]],
    };
    let (_, depth, ce) = value(&out, &targets, LossConfig::default());
    assert!(depth.abs() < 1e-5, "{depth}");
    let e = [3.0f64, 0.0, 0.0, 0.0, 0.0, 1.0].map(f64::exp);
    let sum: f64 = e.iter().sum();
    let p_plane = (sum - e[5]) / sum;
    assert!((ce - 4.0 * -p_plane.ln()).abs() < 1e-5);
}

/// The loss written out per pixel in f64, independent of the tensor code.
fn reference(
    logits: &[Vec<f64>; 4],
    planes: &[[f64; 3]; 5],
    depth: &[f64],
    label: &[f64],
    k: [f64; 4],
    h: usize,
    w: usize,
    mask: bool,
    assign: f64,
) -> f64 {
    let mut total = 0.0;
    for (s, lg) in logits.iter().enumerate() {
        let f = 1usize << s;
        let (hs, ws) = (h / f, w / f);
        let (fx, fy, cx, cy) = (k[0] / f as f64, k[1] / f as f64, k[2] / f as f64, k[3] / f as f64);
        let (mut dsum, mut dcount, mut ce, mut asum) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for y in 0..hs {
            for x in 0..ws {
                let (mut dm, mut lm, mut valid) = (0.0, 0.0, 0.0);
                for yy in y * f..(y + 1) * f {
                    for xx in x * f..(x + 1) * f {
                        dm += depth[yy * w + xx];
                        lm += label[yy * w + xx];
                        valid += (depth[yy * w + xx] > 0.0) as u8 as f64;
                    }
                }
                let n = (f * f) as f64;
                lm /= n;
                let full = valid == n;
                dm = if mask {
                    if valid > 0.0 {
                        dm / valid
                    } else {
                        0.0
                    }
                } else {
                    dm / n
                };
                let q = [dm * (x as f64 - cx) / fx, dm * (y as f64 - cy) / fy, dm];
                let l: Vec<f64> = (0..6).map(|c| lg[(c * hs + y) * ws + x]).collect();
                let z: f64 = l.iter().map(|v| v.exp()).sum();
                let mut term = 0.0;
                let (mut best, mut best_r) = (0, f64::INFINITY);
                for (p, pl) in planes.iter().enumerate() {
                    let pq = pl[0] * q[0] + pl[1] * q[1] + pl[2] * q[2];
                    term += l[p].exp() / z * (pq - 1.0).abs();
                    if (pq - 1.0).abs() < best_r {
                        (best, best_r) = (p, (pq - 1.0).abs());
                    }
                }
                if lm >= 0.5 && dm > 0.0 {
                    asum += best_r - (l[best].exp() / z).ln();
                }
                if !mask || full {
                    dsum += term;
                    dcount += 1.0;
                }
                let pp: f64 = l[..5].iter().map(|v| v.exp()).sum::<f64>() / z;
                let pn = l[5].exp() / z;
                ce += -lm * pp.ln() - (1.0 - lm) * pn.ln();
            }
        }
        let depth_term = if mask { dsum / dcount.max(1.0) } else { dsum / (hs * ws) as f64 };
        total += depth_term + 0.1 * ce / (hs * ws) as f64 + assign * asum / (hs * ws) as f64;
    }
    total
}

#[test]
fn matches_a_per_pixel_reference_with_and_without_the_mask() {
    let d = Device::flex();
    let (h, w) = (16, 24);
    // Deterministic pseudo-random inputs.
    let mut state = 12345u64;
    let mut rnd = || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((state >> 33) as f64) / (1u64 << 31) as f64
    };
    let depth: Vec<f64> = (0..h * w).map(|_| if rnd() < 0.1 { 0.0 } else { 1.0 + 30.0 * rnd() }).collect();
    let label: Vec<f64> = (0..h * w).map(|_| (rnd() < 0.7) as u8 as f64).collect();
    let planes: [[f64; 3]; 5] = std::array::from_fn(|_| [rnd() - 0.5, rnd() - 0.5, rnd()]);
    let logits: [Vec<f64>; 4] =
        std::array::from_fn(|s| (0..6 * (h >> s) * (w >> s)).map(|_| 4.0 * rnd() - 2.0).collect());
    let k = [21.0, 19.0, 11.5, 8.25];

    let f32v = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<_>>();
    let out = NetOutput {
        planes: Tensor::from_data(TensorData::new(f32v(planes.as_flattened()), [1, 5, 3]), &d),
        logits: std::array::from_fn(|s| t4(f32v(&logits[s]), [1, 6, h >> s, w >> s], &d)),
    };
    let targets = Targets {
        depth: t4(f32v(&depth), [1, 1, h, w], &d),
        label: t4(f32v(&label), [1, 1, h, w], &d),
        intrinsics: vec![k.map(|v| v as f32)],
    };
    for mask in [false, true] {
        for assign in [0.0, 0.7] {
            let expect = reference(&logits, &planes, &depth, &label, k, h, w, mask, assign);
            let (got, _, _) = value(&out, &targets, LossConfig { alpha: 0.1, mask_invalid: mask, assign });
            assert!(
                (got - expect).abs() < 1e-4 * expect.abs().max(1.0),
                "mask {mask} assign {assign}: {got} vs {expect}"
            );
        }
    }
}

/// Gradient of the total loss with respect to the five planes.
fn plane_gradients(planes: [[f32; 3]; 5], cfg: LossConfig) -> Vec<f32> {
    let d = Device::flex().autodiff();
    let (h, w) = (16, 16);
    let plain = constant_output(1, h, w, [0.5, 0.4, 0.3, 0.2, 0.1, 0.0], planes, &d);
    let planes = plain.planes.require_grad();
    let out = NetOutput { planes: planes.clone(), logits: plain.logits };
    let targets = Targets {
        depth: t4(vec![5.0; h * w], [1, 1, h, w], &d),
        label: t4(vec![1.0; h * w], [1, 1, h, w], &d),
        intrinsics: vec![[13.0, 17.0, 7.0, 9.0]],
    };
    let grads = plane_loss(&out, &targets, &cfg).total.backward();
    let g = planes.grad(&grads).expect("the planes take part in the loss");
    g.into_data().as_slice::<f32>().expect("f32").to_vec()
}

#[test]
fn with_assignment_only_the_best_fitting_plane_is_fitted() {
    // Depth 5 m everywhere: plane 0 (6 m) fits every pixel best, the others (10, 20, 25, 50 m)
    // worse. PlaneRecover's soft term pulls every plane towards the pixels in proportion to S, so
    // all five move; with the assignment terms the soft term trains the segmentation only and
    // the planes are fitted by the pixels they fit best: plane 0 moves, the others do not.
    let planes = [[0.0, 0.0, 1.0 / 6.0], [0.0, 0.0, 0.1], [0.0, 0.0, 0.05], [0.0, 0.0, 0.04], [0.0, 0.0, 0.02]];
    let soft = plane_gradients(planes, LossConfig::default());
    assert!(soft.chunks(3).all(|p| p[2].abs() > 1e-3), "{soft:?}");
    let assigned = plane_gradients(planes, LossConfig { assign: 1.0, ..LossConfig::default() });
    assert!(assigned[2].abs() > 1e-3, "{assigned:?}");
    assert!(assigned[3..].iter().all(|g| *g == 0.0), "{assigned:?}");
}
