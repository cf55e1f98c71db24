//! The training loop: Adam on PlaneRecover's loss over an export, checkpoints and resume.
//!
//! Settings follow `train.py` (spec planerecover.md §4): Adam lr 1e-4, β1 0.99, β2 0.9999,
//! ε 1e-8, batch 4, seed 8964, random scale + crop per batch. Sampling is a seeded permutation
//! per epoch and every step's randomness is derived from (seed, step), so a resumed run draws
//! exactly the batches the uninterrupted run would have drawn.
use crate::data::{make_batch, Augment, Batch, Export};
use crate::error::{Error, Result};
use crate::loss::{plane_loss, LossConfig};
use crate::model::{NetConfig, PlaneNet};
use crate::run::{
    load_model, load_optimizer, metrics_csv, parse_metrics, read_info, save_model, save_optimizer, write_info,
    MetricsRow, RunInfo, METRICS_FILE, MODEL_FILE, OPTIM_FILE,
};
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::Device;
use planeforge_core::atomic::write_atomic;
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_pcg::Pcg64;
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Batches decoded ahead of the step that uses them.
const PREFETCH: usize = 2;

/// The learning rate over a run.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Schedule {
    /// PlaneRecover's: the rate throughout.
    Constant,
    /// A linear ramp over `warmup` steps, then half a cosine from the rate down to
    /// `final_fraction` of it at the last step.
    Cosine { warmup: u64, final_fraction: f64 },
}

impl Schedule {
    /// The rate at `step` (0-based) of a run of `steps` steps at base rate `lr`.
    pub fn rate(&self, lr: f64, step: u64, steps: u64) -> f64 {
        match *self {
            Schedule::Constant => lr,
            Schedule::Cosine { warmup, final_fraction } => {
                if step < warmup {
                    return lr * (step + 1) as f64 / warmup as f64;
                }
                let span = steps.saturating_sub(warmup).max(1) as f64;
                let t = ((step - warmup) as f64 / span).min(1.0);
                lr * (final_fraction + (1.0 - final_fraction) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos()))
            }
        }
    }
}

#[derive(Clone, Debug)]
pub struct TrainOptions {
    /// Total optimiser steps of the run (a resumed run continues up to this).
    pub steps: u64,
    pub batch: usize,
    pub lr: f64,
    pub schedule: Schedule,
    pub beta_1: f32,
    pub beta_2: f32,
    pub epsilon: f32,
    pub net: NetConfig,
    pub loss: LossConfig,
    pub augment: Option<Augment>,
    pub seed: u64,
    /// Write a checkpoint every this many steps (and always at the end).
    pub checkpoint_every: u64,
    /// Start from these weights (a `model.bpk` or a run folder) instead of a fresh network.
    pub init: Option<PathBuf>,
    /// Starting planes of a fresh network's plane head (see [`PlaneNet::with_plane_prior`]);
    /// None = PlaneRecover's zero bias.
    pub plane_prior: Option<[[f32; 3]; crate::model::NUM_PLANES]>,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions {
            steps: 1000,
            batch: 4,
            lr: 1e-4,
            schedule: Schedule::Constant,
            beta_1: 0.99,
            beta_2: 0.9999,
            epsilon: 1e-8,
            net: NetConfig::default(),
            loss: LossConfig::default(),
            augment: Some(Augment::default()),
            seed: 8964,
            checkpoint_every: 500,
            init: None,
            plane_prior: None,
        }
    }
}

/// Progress of one step, handed to the caller's callback.
#[derive(Clone, Copy, Debug)]
pub struct StepReport {
    pub step: u64,
    pub steps: u64,
    pub row: MetricsRow,
}

#[derive(Clone, Debug)]
pub struct TrainSummary {
    pub first_step: u64,
    pub last_step: u64,
    pub resumed: bool,
    pub final_loss: f64,
    pub samples_per_s: f64,
}

pub fn adam(opts: &TrainOptions) -> ModuleOptimizer {
    AdamConfig::new().with_beta_1(opts.beta_1).with_beta_2(opts.beta_2).with_epsilon(opts.epsilon).init()
}

/// The weights file that `--init` names: a file, or a run folder's `model.bpk`.
pub fn init_weights_path(p: &Path) -> PathBuf {
    if p.is_dir() {
        p.join(MODEL_FILE)
    } else {
        p.to_path_buf()
    }
}

/// Index of the sample at position `pos` of the endless, per-epoch shuffled sample order.
fn sample_at(order_cache: &mut Option<(u64, Vec<usize>)>, n: usize, seed: u64, pos: u64) -> usize {
    let epoch = pos / n as u64;
    let fresh = !matches!(order_cache, Some((e, _)) if *e == epoch);
    if fresh {
        let mut order: Vec<usize> = (0..n).collect();
        let mut rng = Pcg64::seed_from_u64(seed ^ epoch.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        order.shuffle(&mut rng);
        *order_cache = Some((epoch, order));
    }
    match order_cache {
        Some((_, order)) => order[(pos % n as u64) as usize],
        None => 0,
    }
}

/// Trains on `export` into `run_dir`. If `run_dir` holds a checkpoint of a compatible run it
/// resumes from it; `on_step` sees every step (progress bars, logs).
pub fn train(
    export: &Export,
    opts: &TrainOptions,
    run_dir: &Path,
    device: &Device,
    on_step: &mut dyn FnMut(&StepReport),
) -> Result<TrainSummary> {
    if export.is_empty() {
        return Err(Error::Invalid(format!("{}: no training samples", export.list.display())));
    }
    if opts.batch == 0 {
        return Err(Error::Invalid("batch must be at least 1".into()));
    }
    std::fs::create_dir_all(run_dir).map_err(|e| Error::io(run_dir, e))?;
    let train_device = device.clone().autodiff();

    let mut info = RunInfo {
        width_factor: opts.net.width,
        plane_scale: opts.net.plane_scale,
        height: export.height,
        width: export.width,
        alpha: opts.loss.alpha,
        mask_invalid: opts.loss.mask_invalid,
        assign: opts.loss.assign,
        step: 0,
        seed: opts.seed,
        data: Some(export.root.clone()),
    };
    let mut optim = adam(opts);
    let mut rows: Vec<MetricsRow> = Vec::new();
    let resumed = run_dir.join(crate::run::RUN_FILE).is_file() && run_dir.join(MODEL_FILE).is_file();
    let model: PlaneNet = if resumed {
        let old = read_info(run_dir)?;
        if (old.width_factor, old.plane_scale, old.height, old.width)
            != (info.width_factor, info.plane_scale, info.height, info.width)
        {
            return Err(Error::Invalid(format!(
                "{}: holds a run of width {} at {}×{}; this one is width {} at {}×{} (use another --out)",
                run_dir.display(),
                old.width_factor,
                old.width,
                old.height,
                info.width_factor,
                info.width,
                info.height
            )));
        }
        info.step = old.step;
        let m = load_model(&opts.net, &run_dir.join(MODEL_FILE), &train_device)?;
        let op = run_dir.join(OPTIM_FILE);
        if op.is_file() {
            optim = load_optimizer(optim, &op)?;
        }
        let mp = run_dir.join(METRICS_FILE);
        if mp.is_file() {
            let text = std::fs::read_to_string(&mp).map_err(|e| Error::io(&mp, e))?;
            rows = parse_metrics(&mp, &text)?;
            rows.retain(|r| r.step <= info.step);
        }
        m
    } else {
        train_device.seed(opts.seed);
        match &opts.init {
            Some(p) => load_model(&opts.net, &init_weights_path(p), &train_device)?,
            None => match &opts.plane_prior {
                Some(planes) => opts.net.init(&train_device).with_plane_prior(planes),
                None => opts.net.init(&train_device),
            },
        }
    };

    let first_step = info.step;
    let n = export.len();
    let started = Instant::now();
    let mut last_loss = f64::NAN;
    let save = |model: &PlaneNet, optim: &ModuleOptimizer, info: &RunInfo, rows: &[MetricsRow]| -> Result<()> {
        save_model(model, &run_dir.join(MODEL_FILE))?;
        save_optimizer(optim, &run_dir.join(OPTIM_FILE))?;
        write_atomic(&run_dir.join(METRICS_FILE), metrics_csv(rows).as_bytes())?;
        write_info(run_dir, info)
    };

    // The next batches are decoded and augmented on another thread (each on the rayon pool)
    // while the device runs the current step. Every step's samples and randomness come from
    // (seed, step) alone, so prefetching changes nothing in what is trained.
    let (tx, rx) = std::sync::mpsc::sync_channel::<Result<Batch>>(PREFETCH);
    let mut holder = Some(model);
    std::thread::scope(|scope| -> Result<()> {
        scope.spawn(move || {
            let mut order = None;
            for step in first_step..opts.steps {
                let batch = (|| -> Result<Batch> {
                    let idx: Vec<usize> = (0..opts.batch)
                        .map(|j| sample_at(&mut order, n, opts.seed, step * opts.batch as u64 + j as u64))
                        .collect();
                    let data = idx.par_iter().map(|&i| export.load(i)).collect::<Result<Vec<_>>>()?;
                    let mut rng =
                        Pcg64::seed_from_u64(opts.seed.wrapping_add(step.wrapping_mul(0xA24B_AED4_963E_E407)));
                    Ok(make_batch(&data, export.height, export.width, opts.augment, &mut rng))
                })();
                if tx.send(batch).is_err() {
                    break;
                }
            }
        });
        // Owned here: returning early drops it, which stops the loader.
        let rx = rx;
        while info.step < opts.steps {
            let t0 = Instant::now();
            let step = info.step;
            let batch = rx.recv().map_err(|_| Error::Invalid("the batch loader stopped".into()))??;
            let model = holder.take().ok_or_else(|| Error::Invalid("no model".into()))?;
            let out = model.forward(batch.image_tensor(&train_device));
            let parts = plane_loss(&out, &batch.targets(&train_device), &opts.loss);
            let loss: f64 = parts.total.clone().into_scalar::<f32>() as f64;
            if !loss.is_finite() {
                return Err(Error::Invalid(format!("loss became {loss} at step {step}; lower --lr")));
            }
            let grads = GradientsParams::from_grads(parts.total.backward(), &model);
            let lr = opts.schedule.rate(opts.lr, step, opts.steps);
            let model = &*holder.insert(optim.step(lr, model, grads));

            info.step += 1;
            last_loss = loss;
            let dt = t0.elapsed().as_secs_f64();
            let row = MetricsRow {
                step: info.step,
                loss,
                depth: parts.depth.into_scalar::<f32>() as f64,
                planar: parts.planar.into_scalar::<f32>() as f64,
                samples_per_s: opts.batch as f64 / dt.max(1e-9),
                seconds: started.elapsed().as_secs_f64(),
            };
            rows.push(row);
            on_step(&StepReport { step: info.step, steps: opts.steps, row });
            if info.step % opts.checkpoint_every.max(1) == 0 || info.step == opts.steps {
                save(model, &optim, &info, &rows)?;
            }
        }
        Ok(())
    })?;
    let model = holder.ok_or_else(|| Error::Invalid("no model".into()))?;
    if info.step == first_step {
        // Nothing to do (already trained this far); make sure the files exist all the same.
        if !resumed {
            save(&model, &optim, &info, &rows)?;
        }
    }
    let done = info.step - first_step;
    let secs = started.elapsed().as_secs_f64();
    Ok(TrainSummary {
        first_step,
        last_step: info.step,
        resumed,
        final_loss: last_loss,
        samples_per_s: if done > 0 { (done as f64 * opts.batch as f64) / secs } else { 0.0 },
    })
}

/// What [`bench_train_step`] measured.
#[derive(Clone, Debug)]
pub struct BenchResult {
    /// The best of the timings, samples per second.
    pub samples_per_s: f64,
    /// Every timing of `steps` steps, samples per second.
    pub all: Vec<f64>,
    /// The fewest CPU seconds (all threads of the process) one step took over the timings; None
    /// where the system does not say (not Linux). On a machine busy with other work this is the
    /// steadier figure: wall time then depends on the share of the cores the run is given.
    pub cpu_s_per_step: Option<f64>,
}

/// CPU seconds used by this process so far, all threads (Linux: `/proc/self/stat`, whose times
/// are in USER_HZ = 100 ticks per second on every Linux ABI).
fn process_cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name, which is in parentheses and may hold spaces: state is
    // field 3, utime field 14 and stime field 15.
    let rest = &stat[stat.rfind(')')? + 1..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<u64>().ok()? + f.get(12)?.parse::<u64>().ok()?;
    Some(ticks as f64 / 100.0)
}

/// Training throughput on random inputs: after `warmup` steps, `repeat` timings of `steps`
/// steps of batch `batch` at `h`×`w` (Adam, PlaneRecover's loss). The best timing is reported.
#[allow(clippy::too_many_arguments)]
pub fn bench_train_step(
    net: NetConfig,
    batch: usize,
    h: usize,
    w: usize,
    warmup: usize,
    steps: usize,
    repeat: usize,
    device: &Device,
) -> BenchResult {
    use burn::tensor::{Distribution, Tensor};
    let device = device.clone().autodiff();
    device.seed(1);
    let mut model = Some(net.init(&device));
    let mut optim = adam(&TrainOptions::default());
    let image = Tensor::<4>::random([batch, 3, h, w], Distribution::Uniform(-1.0, 1.0), &device);
    let depth = Tensor::<4>::random([batch, 1, h, w], Distribution::Uniform(2.0, 30.0), &device);
    let label = Tensor::<4>::random([batch, 1, h, w], Distribution::Bernoulli(0.7), &device);
    let k = [w as f32 * 0.5, w as f32 * 0.5, w as f32 * 0.5, h as f32 * 0.5];
    let targets = crate::loss::Targets { depth, label, intrinsics: vec![k; batch] };
    let mut step = || {
        let Some(m) = model.take() else { return };
        let out = m.forward(image.clone());
        let parts = plane_loss(&out, &targets, &LossConfig::default());
        let grads = GradientsParams::from_grads(parts.total.backward(), &m);
        let m = optim.step(1e-4, m, grads);
        // Reading a parameter back waits for the step to finish on lazy backends.
        let _ = m.num_params();
        model = Some(m);
    };
    for _ in 0..warmup {
        step();
    }
    let _ = device.sync();
    let mut all = Vec::new();
    let mut cpu: Option<f64> = None;
    for _ in 0..repeat.max(1) {
        let (t0, c0) = (Instant::now(), process_cpu_seconds());
        for _ in 0..steps.max(1) {
            step();
        }
        let _ = device.sync();
        all.push((steps.max(1) * batch) as f64 / t0.elapsed().as_secs_f64().max(1e-9));
        if let (Some(c0), Some(c1)) = (c0, process_cpu_seconds()) {
            let per = (c1 - c0) / steps.max(1) as f64;
            cpu = Some(cpu.map_or(per, |c| c.min(per)));
        }
    }
    BenchResult { samples_per_s: all.iter().copied().fold(0.0, f64::max), all, cpu_s_per_step: cpu }
}
