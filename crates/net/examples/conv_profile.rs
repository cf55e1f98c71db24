//! Per-layer cost of the convolutions of the full network at 192×320, batch 4, on the CPU:
//! burn flex's own forward and backward against the kernels of `planeforge_net::conv`.
//!
//!     cargo run --release -p planeforge-net --example conv_profile [BATCH [WIDTH [HEIGHT WIDTH_PX]]]
//!
//! WIDTH is the network's channel factor (1 = the published network), the input 192×320 unless
//! given.
use burn::backend::flex::FlexTensor;
use burn::backend::ops::ModuleOps;
use burn::backend::Flex;
use burn::tensor::ops::{ConvOptions, ConvTransposeOptions};
use burn::tensor::TensorData;
use planeforge_net::burn;
use planeforge_net::conv as ours;
use std::time::Instant;

fn rand(shape: Vec<usize>) -> FlexTensor {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_pcg::Pcg64::seed_from_u64(shape.iter().product::<usize>() as u64);
    let n = shape.iter().product::<usize>();
    let v: Vec<f32> = (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    FlexTensor::from_data(TensorData::new(v, shape))
}

/// Largest difference relative to the largest magnitude of `a`.
fn rel(a: &FlexTensor, b: &FlexTensor) -> f64 {
    let (a, b) = (ours::f32_data(a).unwrap(), ours::f32_data(b).unwrap());
    assert_eq!(a.len(), b.len());
    let scale = a.iter().fold(0f32, |m, v| m.max(v.abs())) as f64;
    a.iter().zip(b.iter()).map(|(x, y)| (x - y).abs() as f64).fold(0.0, f64::max) / scale.max(1e-30)
}

/// Best of three, seconds.
fn time<T>(f: impl Fn() -> T) -> f64 {
    let _ = f();
    (0..3)
        .map(|_| {
            let t0 = Instant::now();
            let _ = f();
            t0.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let arg = |i: usize| std::env::args().nth(i);
    let b: usize = arg(1).and_then(|s| s.parse().ok()).unwrap_or(4);
    let f: f64 = arg(2).and_then(|s| s.parse().ok()).unwrap_or(1.0);
    let in_h: usize = arg(3).and_then(|s| s.parse().ok()).unwrap_or(192);
    let in_w: usize = arg(4).and_then(|s| s.parse().ok()).unwrap_or(320);
    let c = |n: usize| ((n as f64 * f).round() as usize).max(2);
    let k6 = 6;
    // (name, cin, cout, k, stride, h_in, w_in)
    let (h1, w1) = (in_h / 2, in_w / 2);
    let at = |s: usize| (in_h >> s, in_w >> s);
    let convs = [
        ("cnv1", 3, c(32), 7, 2, at(0)),
        ("cnv1b", c(32), c(32), 7, 1, at(1)),
        ("cnv2", c(32), c(64), 5, 2, at(1)),
        ("cnv2b", c(64), c(64), 5, 1, at(2)),
        ("cnv3", c(64), c(128), 3, 2, at(2)),
        ("cnv3b", c(128), c(128), 3, 1, at(3)),
        ("cnv4", c(128), c(256), 3, 2, at(3)),
        ("cnv4b", c(256), c(256), 3, 1, at(4)),
        ("cnv5", c(256), c(512), 3, 2, at(4)),
        ("cnv5b", c(512), c(512), 3, 1, at(5)),
        ("cnv6", c(512), c(512), 3, 2, at(5)),
        ("icnv5", 2 * c(256), c(256), 3, 1, at(4)),
        ("icnv4", 2 * c(128), c(128), 3, 1, at(3)),
        ("icnv3", 2 * c(64) + k6, c(64), 3, 1, at(2)),
        ("icnv2", 2 * c(32) + k6, c(32), 3, 1, at(1)),
        ("icnv1", c(16) + k6, c(16), 3, 1, at(0)),
        ("disp1", c(16), k6, 3, 1, at(0)),
    ];
    let _ = (h1, w1);
    let mut tot = [0.0f64; 6];
    println!("layer    flex: fwd_ms  xbwd_ms  wbwd_ms | ours: fwd_ms  xbwd_ms  wbwd_ms");
    let mut row = |name: &str, t: [f64; 6]| {
        for (a, b) in tot.iter_mut().zip(t) {
            *a += b;
        }
        println!(
            "{name:8} {:12.1} {:8.1} {:8.1} | {:12.1} {:8.1} {:8.1}",
            t[0] * 1e3,
            t[1] * 1e3,
            t[2] * 1e3,
            t[3] * 1e3,
            t[4] * 1e3,
            t[5] * 1e3
        );
    };
    for (name, cin, cout, k, s, (h, w)) in convs {
        let p = k / 2;
        let o = ConvOptions::new([s, s], [p, p], [1, 1], 1);
        let x = rand(vec![b, cin, h, w]);
        let wt = rand(vec![cout, cin, k, k]);
        let bias = rand(vec![cout]);
        let y = Flex::conv2d(x.clone(), wt.clone(), Some(bias.clone()), o.clone());
        let g = rand(y.layout().shape().to_vec());
        let xs = ours::dims4(&x);
        let err = [
            rel(&y, &ours::conv2d_forward(&x, &wt, &bias, &o).unwrap()),
            rel(
                &Flex::conv2d_x_backward(x.clone(), wt.clone(), g.clone(), o.clone()),
                &ours::conv2d_input_grad(xs, &wt, &g, &o).unwrap(),
            ),
            rel(
                &Flex::conv2d_weight_backward(x.clone(), wt.clone(), g.clone(), o.clone()),
                &ours::conv2d_weight_grad(&x, ours::dims4(&wt), &g, &o).unwrap(),
            ),
        ];
        eprintln!("{name}: relative differences {:.1e} {:.1e} {:.1e}", err[0], err[1], err[2]);
        row(
            name,
            [
                time(|| Flex::conv2d(x.clone(), wt.clone(), Some(bias.clone()), o.clone())),
                time(|| Flex::conv2d_x_backward(x.clone(), wt.clone(), g.clone(), o.clone())),
                time(|| Flex::conv2d_weight_backward(x.clone(), wt.clone(), g.clone(), o.clone())),
                time(|| ours::conv2d_forward(&x, &wt, &bias, &o)),
                time(|| ours::conv2d_input_grad(xs, &wt, &g, &o)),
                time(|| ours::conv2d_weight_grad(&x, ours::dims4(&wt), &g, &o)),
            ],
        );
    }
    let deconvs = [
        ("upcnv5", c(512), c(256), at(5)),
        ("upcnv4", c(256), c(128), at(4)),
        ("upcnv3", c(128), c(64), at(3)),
        ("upcnv2", c(64), c(32), at(2)),
        ("upcnv1", c(32), c(16), at(1)),
    ];
    for (name, cin, cout, (h, w)) in deconvs {
        let o = ConvTransposeOptions::new([2, 2], [1, 1], [1, 1], [1, 1], 1);
        let x = rand(vec![b, cin, h, w]);
        let wt = rand(vec![cin, cout, 3, 3]);
        let bias = rand(vec![cout]);
        let y = Flex::conv_transpose2d(x.clone(), wt.clone(), Some(bias.clone()), o.clone());
        let g = rand(y.layout().shape().to_vec());
        let xs = ours::dims4(&x);
        let err = [
            rel(&y, &ours::conv_transpose2d_forward(&x, &wt, &bias, &o).unwrap()),
            rel(
                &Flex::conv_transpose2d_x_backward(wt.clone(), g.clone(), o.clone()),
                &ours::conv_transpose2d_input_grad(xs, &wt, &g, &o).unwrap(),
            ),
            rel(
                &Flex::conv_transpose2d_weight_backward(x.clone(), wt.clone(), g.clone(), o.clone()),
                &ours::conv_transpose2d_weight_grad(&x, ours::dims4(&wt), &g, &o).unwrap(),
            ),
        ];
        eprintln!("{name}: relative differences {:.1e} {:.1e} {:.1e}", err[0], err[1], err[2]);
        row(
            name,
            [
                time(|| Flex::conv_transpose2d(x.clone(), wt.clone(), Some(bias.clone()), o.clone())),
                time(|| Flex::conv_transpose2d_x_backward(wt.clone(), g.clone(), o.clone())),
                time(|| Flex::conv_transpose2d_weight_backward(x.clone(), wt.clone(), g.clone(), o.clone())),
                time(|| ours::conv_transpose2d_forward(&x, &wt, &bias, &o)),
                time(|| ours::conv_transpose2d_input_grad(xs, &wt, &g, &o)),
                time(|| ours::conv_transpose2d_weight_grad(&x, ours::dims4(&wt), &g, &o)),
            ],
        );
    }
    row("total", [0.0; 6]);
    let t = tot;
    println!(
        "flex {:.0} ms, ours {:.0} ms (ratio {:.2})",
        (t[0] + t[1] + t[2]) * 1e3,
        (t[3] + t[4] + t[5]) * 1e3,
        (t[0] + t[1] + t[2]) / (t[3] + t[4] + t[5])
    );
}
