//! `planeforge train`: PlaneRecover training on a PlaneRecover export (or `--bench`: throughput).
use anyhow::{bail, Context};
use planeforge_net::data::{Augment, Export, Split};
use planeforge_net::device::{device_at, Backend, Precision};
use planeforge_net::loss::LossConfig;
use planeforge_net::train::{bench_train_step, train, Schedule, TrainOptions};
use planeforge_net::NetConfig;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// A PlaneRecover export (`train_<n>.txt`, `SS/FFFFFF.jpg`, `_depth.png`, `_label.png`, `_cam.txt`).
    #[arg(long, value_name = "EXPORT", required_unless_present = "bench")]
    pub data: Option<PathBuf>,
    /// Run folder: checkpoints (model.bpk, optimizer.bpk, run.json) and metrics.csv. An existing
    /// run there is resumed.
    #[arg(long, value_name = "RUN", required_unless_present = "bench")]
    pub out: Option<PathBuf>,
    /// List file to train on instead of the export's `train_<n>.txt`.
    #[arg(long, value_name = "FILE")]
    pub list: Option<PathBuf>,
    /// Total optimiser steps of the run (PlaneRecover trained 500,000).
    #[arg(long, default_value_t = 2000)]
    pub steps: u64,
    #[arg(long, default_value_t = 4)]
    pub batch: usize,
    /// Adam learning rate (PlaneRecover: 1e-4, constant).
    #[arg(long, default_value_t = 1e-4)]
    pub lr: f64,
    /// Start from these weights (a run folder or a model.bpk), e.g. to fine-tune.
    #[arg(long, value_name = "CHECKPOINT")]
    pub init: Option<PathBuf>,
    /// Channel width factor (1.0 = the published 12.74 M-parameter network).
    #[arg(long, default_value_t = 1.0)]
    pub width: f64,
    /// cpu (flex, always available), cuda or wgpu (binaries built with `--features cuda` /
    /// `--features gpu`).
    #[arg(long, default_value = "cpu")]
    pub backend: String,
    /// Float type of the whole network: f32, or bf16 / f16 where the device computes in them
    /// (burn has no mixed-precision training; this is every float at that type).
    #[arg(long, default_value = "f32")]
    pub float: String,
    #[arg(long, default_value_t = 8964)]
    pub seed: u64,
    /// Weight of the planar/non-planar cross-entropy.
    #[arg(long, default_value_t = 0.1)]
    pub alpha: f64,
    /// Leave pixels without depth out of the depth term (PlaneRecover has no such mask).
    #[arg(long)]
    pub mask_invalid: bool,
    /// Weight of the best-plane assignment terms (not in PlaneRecover: 0): each plane is fitted to
    /// the planar pixels it fits best and the segmentation is taught that plane, which keeps a
    /// short run from collapsing onto one plane.
    #[arg(long, default_value_t = 0.0, value_name = "W")]
    pub assign: f64,
    /// Start a fresh network from axis-aligned street planes (ground, walls, above, ahead)
    /// instead of PlaneRecover's zero-bias plane head; helps short runs use more than one plane.
    #[arg(long)]
    pub plane_prior: bool,
    /// Turn off the random scale + crop augmentation.
    #[arg(long)]
    pub no_augment: bool,
    /// Also mirror half of the batches left to right (not in PlaneRecover).
    #[arg(long)]
    pub flip: bool,
    /// Scale of the plane head's output (PlaneRecover: 0.01; kept in run.json for predict).
    #[arg(long, default_value_t = planeforge_net::model::PLANE_SCALE)]
    pub plane_scale: f64,
    /// Learning-rate schedule: constant (PlaneRecover) or cosine (half a cosine down to 5 % of
    /// --lr at the last step).
    #[arg(long, default_value = "constant", value_parser = ["constant", "cosine"])]
    pub lr_schedule: String,
    #[arg(long, default_value_t = 500, value_name = "STEPS")]
    pub checkpoint_every: u64,
    /// Measure training throughput on random 192×320 inputs (batch --batch, width --width)
    /// and print one JSON line instead of training.
    #[arg(long)]
    pub bench: bool,
    /// Timed steps of `--bench` (after two warm-up steps).
    #[arg(long, default_value_t = 5)]
    pub bench_steps: usize,
    /// Timings of `--bench-steps` steps each; the best is reported.
    #[arg(long, default_value_t = 1)]
    pub bench_repeat: usize,
    /// `--bench` with burn's own CPU convolutions instead of planeforge's kernels (comparison).
    #[arg(long)]
    pub burn_conv: bool,
    /// Input size of `--bench`, HEIGHTxWIDTH (multiples of 32).
    #[arg(long, default_value = "192x320", value_name = "HxW")]
    pub bench_size: String,
}

fn parse_size(s: &str) -> anyhow::Result<(usize, usize)> {
    let (h, w) = s.split_once('x').with_context(|| format!("--bench-size {s:?}: expected HEIGHTxWIDTH"))?;
    let (h, w): (usize, usize) = (h.parse()?, w.parse()?);
    if h == 0 || w == 0 || h % 32 != 0 || w % 32 != 0 {
        bail!("--bench-size {s}: both sides must be positive multiples of 32");
    }
    Ok((h, w))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let backend: Backend = args.backend.parse()?;
    let precision: Precision = args.float.parse()?;
    let dev = device_at(backend, precision)?;
    let net = NetConfig::new(args.width).with_plane_scale(args.plane_scale);
    if !(args.plane_scale > 0.0 && args.plane_scale.is_finite()) {
        bail!("--plane-scale must be positive");
    }
    if !(args.width > 0.0 && args.width <= 4.0) {
        bail!("--width must be in (0, 4]");
    }
    if args.bench {
        let (h, w) = parse_size(&args.bench_size)?;
        planeforge_net::conv::use_kernels(!args.burn_conv);
        let r = bench_train_step(net, args.batch, h, w, 2, args.bench_steps.max(1), args.bench_repeat, &dev);
        let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
        println!(
            "{}",
            serde_json::json!({
                "bench": "train_step",
                "impl": "planeforge-burn",
                "backend": backend.name(),
                "float": precision.name(),
                "conv": if args.burn_conv || backend != Backend::Cpu { "burn" } else { "planeforge" },
                "width_factor": args.width,
                "params": planeforge_net::burn::module::Module::num_params(&net.init(&dev)),
                "input": [args.batch, 3, h, w],
                "steps": args.bench_steps,
                "repeat": r.all.len(),
                "samples_per_s": r.samples_per_s,
                "s_per_step": args.batch as f64 / r.samples_per_s,
                "all_samples_per_s": r.all,
                "cpu_s_per_step": r.cpu_s_per_step,
                "loadavg": load.split_whitespace().take(3).collect::<Vec<_>>().join(" "),
            })
        );
        return Ok(());
    }
    let (Some(data), Some(out)) = (args.data.as_ref(), args.out.as_ref()) else {
        bail!("--data and --out are required");
    };
    let export = match &args.list {
        Some(list) => Export::open_list(data, list),
        None => Export::open(data, Split::Train),
    }
    .with_context(|| format!("checking the export {}", data.display()))?;
    eprintln!(
        "training on {} samples of {}×{} from {} (width {}, batch {}, {} steps)",
        export.len(),
        export.width,
        export.height,
        export.list.display(),
        args.width,
        args.batch,
        args.steps
    );
    let opts = TrainOptions {
        steps: args.steps,
        batch: args.batch,
        lr: args.lr,
        net,
        loss: LossConfig { alpha: args.alpha, mask_invalid: args.mask_invalid, assign: args.assign },
        augment: (!args.no_augment).then_some(Augment { flip: args.flip, ..Augment::default() }),
        schedule: match args.lr_schedule.as_str() {
            "cosine" => Schedule::Cosine { warmup: 0, final_fraction: 0.05 },
            _ => Schedule::Constant,
        },
        seed: args.seed,
        checkpoint_every: args.checkpoint_every,
        init: args.init.clone(),
        plane_prior: args.plane_prior.then_some(planeforge_net::model::STREET_PRIOR),
        ..TrainOptions::default()
    };
    let bar = crate::progress::bar(args.steps, "train");
    let summary = train(&export, &opts, out, &dev, &mut |r| {
        bar.set_position(r.step);
        bar.set_message(format!("loss {:.4} ({:.1} samples/s)", r.row.loss, r.row.samples_per_s));
    })
    .with_context(|| format!("training into {}", out.display()))?;
    bar.finish();
    if summary.resumed {
        eprintln!("resumed at step {}", summary.first_step);
    }
    println!(
        "trained steps {}..{} into {}: final loss {:.4}, {:.2} samples/s",
        summary.first_step,
        summary.last_step,
        out.display(),
        summary.final_loss,
        summary.samples_per_s
    );
    Ok(())
}
