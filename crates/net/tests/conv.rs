//! The CPU convolution kernels against burn's own results, on random shapes: forward, input,
//! weight and bias gradients of convolutions and transposed convolutions, to 1e-4 relative
//! (the largest difference over the largest magnitude of burn's tensor); and the layers'
//! gradients through autodiff with the backend extension against the plain layers'.
use burn::backend::flex::FlexTensor;
use burn::backend::ops::ModuleOps;
use burn::backend::Flex;
use burn::module::Param;
use burn::nn::conv::{Conv2dConfig, ConvTranspose2dConfig};
use burn::nn::PaddingConfig2d;
use burn::tensor::ops::{ConvOptions, ConvTransposeOptions};
use burn::tensor::{Device, Tensor, TensorData};
use planeforge_net::burn;
use planeforge_net::conv as ours;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

const TOL: f64 = 1e-4;

fn values(rng: &mut Pcg64, n: usize) -> Vec<f32> {
    (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect()
}

fn random(rng: &mut Pcg64, shape: [usize; 4]) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(values(rng, shape.iter().product()), shape))
}

fn data(t: &FlexTensor) -> Vec<f32> {
    ours::f32_data(t).unwrap().into_owned()
}

fn assert_close(what: &str, want: &[f32], got: &[f32]) {
    assert_eq!(want.len(), got.len(), "{what}: sizes differ");
    let scale = want.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-20) as f64;
    let worst = want.iter().zip(got).map(|(a, b)| (a - b).abs() as f64).fold(0.0, f64::max);
    assert!(worst <= TOL * scale, "{what}: largest difference {worst:e} against a scale of {scale:e}");
}

/// One random convolution: batch, channels, size, kernel, stride, padding (begin, end), dilation.
struct Case {
    b: usize,
    cin: usize,
    cout: usize,
    h: usize,
    w: usize,
    k: [usize; 2],
    stride: [usize; 2],
    pad: [(usize, usize); 2],
    dilation: [usize; 2],
}

fn random_case(rng: &mut Pcg64) -> Case {
    random_case_sized(rng, 23, 29)
}

/// Sizes from the smallest with an output up to `max_h`×`max_w`.
fn random_case_sized(rng: &mut Pcg64, max_h: usize, max_w: usize) -> Case {
    let k: [usize; 2] = [[1, 3, 5, 7][rng.random_range(0..4)], [1, 3, 5][rng.random_range(0..3)]];
    let dilation = [rng.random_range(1..=2), rng.random_range(1..=2)];
    let pad = [0, 1].map(|i| {
        let p = rng.random_range(0..=k[i] / 2 * dilation[i]);
        (p, if rng.random_bool(0.25) { p + 1 } else { p })
    });
    // Padded, at least one kernel span: every convolution has an output.
    let least = |i: usize| (dilation[i] * (k[i] - 1) + 1).saturating_sub(pad[i].0 + pad[i].1).max(1);
    let (lh, lw) = (least(0), least(1));
    Case {
        b: rng.random_range(1..=3),
        cin: rng.random_range(1..=9),
        cout: rng.random_range(1..=9),
        h: rng.random_range(lh..=lh.max(max_h)),
        w: rng.random_range(lw..=lw.max(max_w)),
        k,
        stride: [rng.random_range(1..=2), rng.random_range(1..=2)],
        pad,
        dilation,
    }
}

#[test]
fn convolutions_match_burn_on_random_shapes() {
    let mut rng = Pcg64::seed_from_u64(5);
    for case in 0..60 {
        // A third of the cases on inputs of a few pixels (the network's deepest layers).
        let c = if case % 3 == 2 { random_case_sized(&mut rng, 3, 4) } else { random_case(&mut rng) };
        let o = ConvOptions::new_with_padding(c.stride, c.pad, c.dilation, 1);
        let x = random(&mut rng, [c.b, c.cin, c.h, c.w]);
        let w = random(&mut rng, [c.cout, c.cin, c.k[0], c.k[1]]);
        let bias = FlexTensor::from_data(TensorData::new(values(&mut rng, c.cout), [c.cout]));
        let y = Flex::conv2d(x.clone(), w.clone(), Some(bias.clone()), o.clone());
        let dy = random(&mut rng, ours::dims4(&y));
        let name = format!(
            "case {case}: x {:?} k {:?} stride {:?} pad {:?} dilation {:?}",
            ours::dims4(&x),
            c.k,
            c.stride,
            c.pad,
            c.dilation
        );
        let got = ours::conv2d_forward(&x, &w, &bias, &o).expect("covered");
        assert_close(&format!("{name}: forward"), &data(&y), &data(&got));
        let want = Flex::conv2d_x_backward(x.clone(), w.clone(), dy.clone(), o.clone());
        let got = ours::conv2d_input_grad(ours::dims4(&x), &w, &dy, &o).expect("covered");
        assert_close(&format!("{name}: input gradient"), &data(&want), &data(&got));
        let want = Flex::conv2d_weight_backward(x.clone(), w.clone(), dy.clone(), o.clone());
        let got = ours::conv2d_weight_grad(&x, ours::dims4(&w), &dy, &o).expect("covered");
        assert_close(&format!("{name}: weight gradient"), &data(&want), &data(&got));
    }
}

#[test]
fn transposed_convolutions_match_burn_on_random_shapes() {
    let mut rng = Pcg64::seed_from_u64(6);
    for case in 0..30 {
        let k = [rng.random_range(1..=4), rng.random_range(1..=4)];
        let stride = [rng.random_range(1..=3), rng.random_range(1..=3)];
        let dilation = [rng.random_range(1..=2), rng.random_range(1..=2)];
        let pad = [0, 1].map(|i| rng.random_range(0..=(k[i] - 1) * dilation[i] / 2));
        let pad_out = [0, 1].map(|i| rng.random_range(0..stride[i].max(dilation[i])));
        let (b, cin, cout) = (rng.random_range(1..=3), rng.random_range(1..=8), rng.random_range(1..=8));
        let (h, w) = (rng.random_range(3..=13), rng.random_range(3..=17));
        let o = ConvTransposeOptions::new(stride, pad, pad_out, dilation, 1);
        let x = random(&mut rng, [b, cin, h, w]);
        let wt = random(&mut rng, [cin, cout, k[0], k[1]]);
        let bias = FlexTensor::from_data(TensorData::new(values(&mut rng, cout), [cout]));
        let y = Flex::conv_transpose2d(x.clone(), wt.clone(), Some(bias.clone()), o.clone());
        let dy = random(&mut rng, ours::dims4(&y));
        let name = format!(
            "case {case}: x {:?} k {k:?} stride {stride:?} pad {pad:?}/{pad_out:?} dilation {dilation:?}",
            ours::dims4(&x)
        );
        let got = ours::conv_transpose2d_forward(&x, &wt, &bias, &o).expect("covered");
        assert_close(&format!("{name}: forward"), &data(&y), &data(&got));
        let want = Flex::conv_transpose2d_x_backward(wt.clone(), dy.clone(), o.clone());
        let got = ours::conv_transpose2d_input_grad(ours::dims4(&x), &wt, &dy, &o).expect("covered");
        assert_close(&format!("{name}: input gradient"), &data(&want), &data(&got));
        let want = Flex::conv_transpose2d_weight_backward(x.clone(), wt.clone(), dy.clone(), o.clone());
        let got = ours::conv_transpose2d_weight_grad(&x, ours::dims4(&wt), &dy, &o).expect("covered");
        assert_close(&format!("{name}: weight gradient"), &data(&want), &data(&got));
    }
}

fn tensor(rng: &mut Pcg64, shape: [usize; 4], device: &Device) -> Tensor<4> {
    Tensor::from_data(TensorData::new(values(rng, shape.iter().product()), shape), device)
}

fn host(t: Tensor<4>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

fn host1(t: Tensor<1>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

#[test]
fn layer_gradients_through_autodiff_match_the_plain_layers() {
    let device = Device::flex().autodiff();
    let mut rng = Pcg64::seed_from_u64(7);
    for (k, stride, pad) in [(3, 1, 1), (5, 2, 2), (7, 1, 3), (1, 1, 0)] {
        let mut layer = Conv2dConfig::new([4, 6], [k, k])
            .with_stride([stride, stride])
            .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
            .init(&device);
        layer.weight = Param::from_tensor(tensor(&mut rng, [6, 4, k, k], &device));
        let x = tensor(&mut rng, [2, 4, 13, 18], &device).require_grad();
        let out = |n: usize| (n + 2 * pad - k) / stride + 1;
        let probe = tensor(&mut rng, [2, 6, out(13), out(18)], &device);
        let run = |y: Tensor<4>| {
            let grads = (y * probe.clone()).sum().backward();
            (
                host(x.grad(&grads).unwrap()),
                host(layer.weight.val().grad(&grads).unwrap()),
                host1(layer.bias.as_ref().unwrap().val().grad(&grads).unwrap()),
            )
        };
        let want = run(layer.forward(x.clone()));
        let got = run(ours::conv2d(&layer, x.clone()));
        assert_close(&format!("conv k{k} s{stride}: dx"), &want.0, &got.0);
        assert_close(&format!("conv k{k} s{stride}: dw"), &want.1, &got.1);
        assert_close(&format!("conv k{k} s{stride}: db"), &want.2, &got.2);
    }
    let mut layer = ConvTranspose2dConfig::new([5, 3], [3, 3])
        .with_stride([2, 2])
        .with_padding([1, 1])
        .with_padding_out([1, 1])
        .init(&device);
    layer.weight = Param::from_tensor(tensor(&mut rng, [5, 3, 3, 3], &device));
    let x = tensor(&mut rng, [2, 5, 6, 9], &device).require_grad();
    let probe = tensor(&mut rng, [2, 3, 12, 18], &device);
    let run = |y: Tensor<4>| {
        let grads = (y * probe.clone()).sum().backward();
        (
            host(x.grad(&grads).unwrap()),
            host(layer.weight.val().grad(&grads).unwrap()),
            host1(layer.bias.as_ref().unwrap().val().grad(&grads).unwrap()),
        )
    };
    let want = run(layer.forward(x.clone()));
    let got = run(ours::conv_transpose2d(&layer, x.clone()));
    assert_close("transposed conv: dx", &want.0, &got.0);
    assert_close("transposed conv: dw", &want.1, &got.1);
    assert_close("transposed conv: db", &want.2, &got.2);
}
