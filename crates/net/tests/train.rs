//! Training end to end on a tiny export: one batch over-fitted, checkpoints resumed exactly,
//! predictions converted to planeforge's plane convention.
mod common;
use common::{write_export, Fixture};
use planeforge_net::burn::tensor::Device;
use planeforge_net::data::{Export, Split};
use planeforge_net::loss::LossConfig;
use planeforge_net::predict::{plane_depth, plane_from_p};
use planeforge_net::run::{open_trained, read_info, METRICS_FILE};
use planeforge_net::train::{train, TrainOptions};
use planeforge_net::NetConfig;
use std::sync::Mutex;

/// Burn's backend seed is process-wide: two trainings running on parallel test threads would
/// draw from one generator in an unpredictable interleaving and neither could be reproduced.
static BACKEND_RNG: Mutex<()> = Mutex::new(());

fn tiny(steps: u64, batch: usize) -> TrainOptions {
    TrainOptions {
        steps,
        batch,
        lr: 1e-3,
        net: NetConfig::new(0.125),
        loss: LossConfig::default(),
        augment: None,
        seed: 11,
        checkpoint_every: 1000,
        ..TrainOptions::default()
    }
}

#[test]
fn one_batch_is_overfitted() {
    let _rng = BACKEND_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("export");
    write_export(&data, &Fixture { width: 64, height: 32, frames: 2 });
    let export = Export::open(&data, Split::Train).unwrap();
    let mut losses = Vec::new();
    let run = dir.path().join("run");
    // A higher rate than PlaneRecover's 1e-4: the ×0.01 plane head needs ~60 raw units to reach the
    // road's p = 1/1.5 m⁻¹, and the test must finish in well under two minutes.
    let opts = TrainOptions { lr: 3e-3, ..tiny(1200, 2) };
    train(&export, &opts, &run, &Device::flex(), &mut |r| losses.push(r.row.loss)).unwrap();
    let first = losses[0];
    let last = losses[losses.len() - 5..].iter().sum::<f64>() / 5.0;
    assert!(last < 0.1 * first, "loss {first} → {last}");

    // The trained run predicts the planes it was fitted to: the road's p ≈ (0, 1/1.5, 0).
    let (info, model) = open_trained(&run, &Device::flex()).unwrap();
    assert_eq!((info.width, info.height, info.step), (64, 32, opts.steps));
    let s = export.load(0).unwrap();
    let pred =
        planeforge_net::predict::predict(&model, planeforge_net::data::image_input(&s.rgb, 32, 64, &Device::flex()));
    let depth = pred.depth(s.k);
    let mut err = Vec::new();
    for (q, &z) in depth.iter().enumerate() {
        if s.label[q] == 1 && z > 0.0 {
            err.push((z - s.depth[q]).abs() / s.depth[q]);
        }
    }
    err.sort_by(f32::total_cmp);
    assert!(err.len() > 32 * 64 / 3, "only {} planar pixels predicted", err.len());
    let median = err[err.len() / 2];
    // Where a short run of this tiny network ends is chaotic: at 1200 steps the median is 0.047
    // with burn's convolutions and 0.100 with ours (same gradients to 1e-6, other rounding),
    // between 0.03 and 0.10 over other seeds. The bar says "fitted", not "this seed's value".
    assert!(median < 0.15, "median relative depth error {median}");
}

#[test]
fn a_resumed_run_continues_where_it_stopped() {
    let _rng = BACKEND_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("export");
    write_export(&data, &Fixture { width: 64, height: 32, frames: 3 });
    let export = Export::open(&data, Split::Train).unwrap();
    let mut opts = tiny(6, 2);
    opts.augment = Some(Default::default());
    let device = Device::flex();

    let mut straight = Vec::new();
    train(&export, &opts, &dir.path().join("a"), &device, &mut |r| straight.push(r.row.loss)).unwrap();

    let mut resumed = Vec::new();
    let b = dir.path().join("b");
    train(&export, &TrainOptions { steps: 3, ..opts.clone() }, &b, &device, &mut |r| resumed.push(r.row.loss)).unwrap();
    assert_eq!(read_info(&b).unwrap().step, 3);
    let summary = train(&export, &opts, &b, &device, &mut |r| resumed.push(r.row.loss)).unwrap();
    assert!(summary.resumed && summary.first_step == 3 && summary.last_step == 6);
    assert_eq!(resumed.len(), 6);
    for (a, b) in straight.iter().zip(&resumed) {
        assert!((a - b).abs() <= 1e-4 * a.abs(), "{straight:?} vs {resumed:?}");
    }
    let csv = std::fs::read_to_string(b.join(METRICS_FILE)).unwrap();
    assert_eq!(csv.lines().count(), 7, "{csv}");
    assert!(csv.starts_with("step,loss,depth,planar,samples_per_s,seconds\n1,"));

    // A run folder of another network shape is refused rather than overwritten.
    let other = TrainOptions { net: NetConfig::new(0.25), ..opts };
    let err = train(&export, &other, &b, &device, &mut |_| {}).unwrap_err().to_string();
    assert!(err.contains("width"), "{err}");
}

#[test]
fn a_training_run_is_bit_identical_for_the_same_seed() {
    let _rng = BACKEND_RNG.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("export");
    write_export(&data, &Fixture { width: 64, height: 32, frames: 3 });
    let export = Export::open(&data, Split::Train).unwrap();
    // Augmented, with the plane prior: every source of randomness of a real run.
    let opts = TrainOptions {
        augment: Some(Default::default()),
        plane_prior: Some(planeforge_net::model::STREET_PRIOR),
        ..tiny(4, 2)
    };
    let mut runs = Vec::new();
    for name in ["a", "b"] {
        let mut losses = Vec::new();
        let run = dir.path().join(name);
        train(&export, &opts, &run, &Device::flex(), &mut |r| losses.push(r.row.loss.to_bits())).unwrap();
        runs.push((losses, weight_bits(&run)));
    }
    assert_eq!(runs[0].0, runs[1].0, "losses differ");
    assert!(runs[0].1.len() > 1000);
    assert!(runs[0].1 == runs[1].1, "the weights of two runs with the same seed differ");
    // And the seed matters.
    let other = dir.path().join("c");
    train(&export, &TrainOptions { seed: 12, ..opts }, &other, &Device::flex(), &mut |_| {}).unwrap();
    assert!(weight_bits(&other) != runs[0].1);
}

/// Every weight of a run's network, as bits, in the module's order (the checkpoint file also
/// holds parameter ids, which are drawn afresh for every network).
fn weight_bits(run: &std::path::Path) -> Vec<u32> {
    use planeforge_net::burn::module::{Module, ModuleVisitor, Param};
    use planeforge_net::burn::tensor::Tensor;
    struct Collect(Vec<u32>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let v = param.val().into_data().try_to_vec::<f32>().unwrap();
            self.0.extend(v.iter().map(|x| x.to_bits()));
        }
    }
    let (_, model) = open_trained(run, &Device::flex()).unwrap();
    let mut c = Collect(Vec::new());
    model.visit(&mut c);
    c.0
}

#[test]
fn planes_convert_to_the_n_x_plus_d_convention() {
    // p = n/d with pᵀX = 1 → unit n and d with n·X + d = 0.
    let p = [0.1f32, -0.5, 0.2];
    let plane = plane_from_p(p).unwrap();
    let k = [50.0, 50.0, 32.0, 16.0];
    for (x, y) in [(3usize, 4usize), (40, 30), (60, 2)] {
        if let Some(z) = plane_depth(p, k, x, y) {
            let xyz = nalgebra::Point3::new(
                z as f64 * (x as f64 - 32.0) / 50.0,
                z as f64 * (y as f64 - 16.0) / 50.0,
                z as f64,
            );
            assert!(plane.signed_distance(&xyz).abs() < 1e-4 * z as f64);
        }
    }
    assert!((plane.n.norm() - 1.0).abs() < 1e-12);
    assert!(plane.d < 0.0);
    assert!(plane_from_p([0.0; 3]).is_none());
}
