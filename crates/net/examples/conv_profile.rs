//! Per-layer cost of the convolutions of the full network at 192×320, batch 4, on the CPU:
//! burn flex's own forward and backward against the kernels of `planeforge_net::conv`.
//!
//!     cargo run --release -p planeforge-net --example conv_profile [BATCH]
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
    let b: usize = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(4);
    // (name, cin, cout, k, stride, h_in, w_in)
    let convs = [
        ("cnv1", 3, 32, 7, 2, 192, 320),
        ("cnv1b", 32, 32, 7, 1, 96, 160),
        ("cnv2", 32, 64, 5, 2, 96, 160),
        ("cnv2b", 64, 64, 5, 1, 48, 80),
        ("cnv3", 64, 128, 3, 2, 48, 80),
        ("cnv3b", 128, 128, 3, 1, 24, 40),
        ("cnv4", 128, 256, 3, 2, 24, 40),
        ("cnv4b", 256, 256, 3, 1, 12, 20),
        ("cnv5", 256, 512, 3, 2, 12, 20),
        ("cnv5b", 512, 512, 3, 1, 6, 10),
        ("cnv6", 512, 512, 3, 2, 6, 10),
        ("icnv5", 512, 256, 3, 1, 12, 20),
        ("icnv4", 256, 128, 3, 1, 24, 40),
        ("icnv3", 134, 64, 3, 1, 48, 80),
        ("icnv2", 70, 32, 3, 1, 96, 160),
        ("icnv1", 22, 16, 3, 1, 192, 320),
        ("disp1", 16, 6, 3, 1, 192, 320),
    ];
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
    for (name, cin, cout, k, s, h, w) in convs {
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
        ("upcnv5", 512, 256, 6, 10),
        ("upcnv4", 256, 128, 12, 20),
        ("upcnv3", 128, 64, 24, 40),
        ("upcnv2", 64, 32, 48, 80),
        ("upcnv1", 32, 16, 96, 160),
    ];
    for (name, cin, cout, h, w) in deconvs {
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
