//! The network's shapes, size and gradients.
use planeforge_net::burn::module::{Module, ModuleVisitor, Param};
use planeforge_net::burn::tensor::{Device, Distribution, Tensor};
use planeforge_net::loss::{plane_loss, LossConfig, Targets};
use planeforge_net::{NetConfig, NUM_PLANES, SEG_CHANNELS};

#[test]
fn outputs_have_the_right_shape_at_every_scale() {
    let device = Device::flex();
    device.seed(3);
    let net = NetConfig::new(0.125).init(&device);
    let (b, h, w) = (2, 64, 96);
    let out = net.forward(Tensor::random([b, 3, h, w], Distribution::Uniform(-1.0, 1.0), &device));
    assert_eq!(out.planes.dims(), [b, NUM_PLANES, 3]);
    for (s, logits) in out.logits.iter().enumerate() {
        assert_eq!(logits.dims(), [b, SEG_CHANNELS, h >> s, w >> s], "scale {s}");
    }
}

#[test]
fn the_published_network_has_12_74_million_parameters() {
    // Counted from the layer table of the original (spec planerecover.md §2): 12,743,015.
    let device = Device::flex();
    let n = NetConfig::default().init(&device).num_params();
    let expected = 12_743_015f64;
    assert!((n as f64 - expected).abs() / expected < 0.01, "{n} parameters");
    // The width factor shrinks it roughly quadratically.
    let small = NetConfig::new(0.25).init(&device).num_params();
    assert!(small < n / 10 && small > n / 30, "{small} parameters at width 0.25");
}

struct GradCheck<'a> {
    grads: &'a planeforge_net::burn::tensor::Gradients,
    tensors: usize,
    nonzero: usize,
    bad: Vec<String>,
}

impl ModuleVisitor for GradCheck<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        self.tensors += 1;
        match param.val().grad(self.grads) {
            None => self.bad.push(format!("{:?}: no gradient", param.lazy_shape())),
            Some(g) => {
                let data = g.into_data();
                let v = data.as_slice::<f32>().unwrap_or(&[]).to_vec();
                if v.iter().any(|x| !x.is_finite()) {
                    self.bad.push(format!("{:?}: non-finite gradient", param.lazy_shape()));
                }
                if v.iter().any(|x| *x != 0.0) {
                    self.nonzero += 1;
                }
            }
        }
    }
}

#[test]
fn gradients_are_finite_for_every_parameter() {
    let device = Device::flex().autodiff();
    device.seed(5);
    let net = NetConfig::new(0.125).init(&device);
    let (b, h, w) = (2, 64, 64);
    let image = Tensor::random([b, 3, h, w], Distribution::Uniform(-1.0, 1.0), &device);
    // Depth with holes (0) and far values: both must stay finite through the loss.
    let depth = Tensor::random([b, 1, h, w], Distribution::Uniform(-20.0, 80.0), &device).clamp_min(0.0);
    let label = Tensor::random([b, 1, h, w], Distribution::Bernoulli(0.6), &device);
    let targets = Targets { depth, label, intrinsics: vec![[40.0, 40.0, 32.0, 32.0]; b] };
    for mask_invalid in [false, true] {
        let out = net.forward(image.clone());
        let loss = plane_loss(&out, &targets, &LossConfig { alpha: 0.1, mask_invalid, assign: 0.0 }).total;
        let value: f32 = loss.clone().into_scalar();
        assert!(value.is_finite() && value > 0.0);
        let grads = loss.backward();
        let mut check = GradCheck { grads: &grads, tensors: 0, nonzero: 0, bad: Vec::new() };
        net.visit(&mut check);
        assert!(check.bad.is_empty(), "{:?}", check.bad);
        // 27 layers with weight and bias each.
        assert_eq!(check.tensors, 54);
        assert!(check.nonzero >= 50, "only {} parameter tensors got a gradient", check.nonzero);
    }
}

#[test]
fn the_plane_prior_sets_the_starting_planes_and_nothing_else() {
    use planeforge_net::model::STREET_PRIOR;
    let device = Device::flex();
    let net = NetConfig::new(0.125).init(&device);
    let image = Tensor::random([2, 3, 64, 96], Distribution::Uniform(-1.0, 1.0), &device);
    let plain = net.forward(image.clone());
    let primed = net.clone().with_plane_prior(&STREET_PRIOR).forward(image);
    // The head's bias enters after the spatial mean and the × 0.01: the planes move by exactly
    // the prior, the segmentation not at all.
    let (a, b) =
        (plain.planes.into_data().to_vec::<f32>().unwrap(), primed.planes.into_data().to_vec::<f32>().unwrap());
    for (i, (x, y)) in a.iter().zip(&b).enumerate() {
        let want = STREET_PRIOR[(i / 3) % NUM_PLANES][i % 3];
        assert!((y - x - want).abs() < 1e-5, "plane value {i}: {x} → {y}, prior {want}");
    }
    let (a, b) = (
        plain.logits[0].clone().into_data().to_vec::<f32>().unwrap(),
        primed.logits[0].clone().into_data().to_vec::<f32>().unwrap(),
    );
    assert_eq!(a, b);
}
