//! The dissertation's re-training experiment (chapter 5.1, Table 5.1) on synthetic streets,
//! once per street seed:
//!
//! 1. Street A ("before", like SYNTHIA): clean maps, near-exact propagated labels; the network
//!    is pre-trained on its PlaneRecover export.
//! 2. Street B (seed + 1, 0.8× focal length): COLMAP-like maps with holes, key frames labelled,
//!    propagated by the pipeline, exported with whole key-frame windows held out for testing.
//! 3. "after": the pre-trained network fine-tuned on B's training frames (propagated labels).
//! 4. Both networks predict B's held-out frames, scored against B's exact ground truth
//!    resampled to the export geometry.
//!
//! Everything lands under `out/seed-<n>/`; finished stages are reused when run again with the
//! same settings (training resumes from its checkpoints). [`retrain`] returns the per-seed
//! rows and their mean and spread; [`RetrainReport::table`] formats them.
pub mod plan;
pub mod score;
pub mod stages;
pub mod truth;

pub use plan::{Plan, RetrainOptions};
pub use score::{PlaneUse, Row};

use crate::data::{Export, Split};
use crate::error::{Error, Result};
use crate::experiment::Progress;
use crate::model::STREET_PRIOR;
use burn::tensor::Device;
use planeforge_core::atomic::{write_atomic, write_json};
use planeforge_core::export::sample::DepthSource;
use planeforge_core::project::OutDir;
use planeforge_core::synth::NoisePreset;
use serde::Serialize;
use stages::{Street, Training};
use std::path::Path;
use std::time::Instant;

/// The two rows of one street seed and how long its stages took.
#[derive(Clone, Debug, Serialize)]
pub struct SeedResult {
    pub seed: u64,
    pub before: Row,
    pub after: Row,
    /// (stage, seconds), in order.
    pub seconds: Vec<(String, f64)>,
}

impl SeedResult {
    /// Whether "after" beats "before" on ABS_REL, OrienError and DICE.
    pub fn wins(&self) -> [bool; 3] {
        let lower = |b: Option<f64>, a: Option<f64>| matches!((b, a), (Some(b), Some(a)) if a < b);
        [
            lower(self.before.abs_rel, self.after.abs_rel),
            lower(self.before.orientation_error_rad, self.after.orientation_error_rad),
            lower(self.after.dice_percent, self.before.dice_percent),
        ]
    }
}

/// Mean and sample standard deviation over the seeds of one row's numbers.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Spread {
    pub mean: f64,
    pub sd: f64,
}

fn spread(v: &[f64]) -> Option<Spread> {
    if v.is_empty() {
        return None;
    }
    let n = v.len() as f64;
    let mean = v.iter().sum::<f64>() / n;
    let sd = if v.len() > 1 { (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt() } else { 0.0 };
    Some(Spread { mean, sd })
}

/// The numbers of the summary rows.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub model: String,
    pub abs_rel: Option<Spread>,
    pub orientation_error_rad: Option<Spread>,
    pub dice_percent: Option<Spread>,
    pub ri: Option<Spread>,
    pub voi: Option<Spread>,
    pub sc: Option<Spread>,
    pub planes_used: Option<Spread>,
}

impl Summary {
    fn of(model: &str, rows: &[&Row]) -> Summary {
        let col = |f: &dyn Fn(&Row) -> Option<f64>| {
            let v: Vec<f64> = rows.iter().filter_map(|r| f(r)).collect();
            if v.len() == rows.len() {
                spread(&v)
            } else {
                None
            }
        };
        Summary {
            model: model.to_string(),
            abs_rel: col(&|r| r.abs_rel),
            orientation_error_rad: col(&|r| r.orientation_error_rad),
            dice_percent: col(&|r| r.dice_percent),
            ri: col(&|r| r.ri),
            voi: col(&|r| r.voi),
            sc: col(&|r| r.sc),
            planes_used: col(&|r| Some(r.planes_used)),
        }
    }
}

/// What [`retrain`] returns.
#[derive(Clone, Debug, Serialize)]
pub struct RetrainReport {
    pub plan: Plan,
    pub seeds: Vec<SeedResult>,
    pub before: Summary,
    pub after: Summary,
    pub seconds: f64,
}

fn fmt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "–".to_string(), |v| format!("{v:.digits$}"))
}

fn fmt_spread(v: Option<Spread>, digits: usize) -> String {
    v.map_or_else(|| "–".to_string(), |s| format!("{:.digits$} ± {:.digits$}", s.mean, s.sd))
}

impl RetrainReport {
    /// The table: one row per network and seed, then the mean ± standard deviation over seeds.
    pub fn table(&self) -> String {
        let mut s = String::from(
            "| | ABS_REL | OrienError (rad) | DICE % | RI | VOI | SC | planes used | frames |\n\
             |---|---|---|---|---|---|---|---|---|\n",
        );
        for r in &self.seeds {
            for (name, row) in [("before", &r.before), ("after", &r.after)] {
                s.push_str(&format!(
                    "| seed {} {name} | {} | {} | {} | {} | {} | {} | {:.2} | {} |\n",
                    r.seed,
                    fmt(row.abs_rel, 4),
                    fmt(row.orientation_error_rad, 4),
                    fmt(row.dice_percent, 1),
                    fmt(row.ri, 3),
                    fmt(row.voi, 3),
                    fmt(row.sc, 3),
                    row.planes_used,
                    row.frames
                ));
            }
        }
        if self.seeds.len() > 1 {
            for m in [&self.before, &self.after] {
                s.push_str(&format!(
                    "| **{}** (mean ± sd) | {} | {} | {} | {} | {} | {} | {} | |\n",
                    m.model,
                    fmt_spread(m.abs_rel, 4),
                    fmt_spread(m.orientation_error_rad, 4),
                    fmt_spread(m.dice_percent, 1),
                    fmt_spread(m.ri, 3),
                    fmt_spread(m.voi, 3),
                    fmt_spread(m.sc, 3),
                    fmt_spread(m.planes_used, 2),
                ));
            }
        }
        s
    }

    /// One line per seed: which of the three metrics "after" improves.
    pub fn verdict(&self) -> String {
        let mut s = String::new();
        for r in &self.seeds {
            let [a, o, d] = r.wins();
            let total: f64 = r.seconds.iter().map(|(_, t)| t).sum();
            s.push_str(&format!(
                "seed {}: after beats before on ABS_REL: {a}, OrienError: {o}, DICE: {d} ({total:.0} s)\n",
                r.seed
            ));
        }
        s
    }
}

/// Runs the experiment for every seed of `options` on `device` (training and inference).
pub fn retrain(options: &RetrainOptions, device: &Device, progress: &dyn Progress) -> Result<RetrainReport> {
    if options.seeds.is_empty() {
        return Err(Error::Invalid("no street seed given".into()));
    }
    let started = Instant::now();
    let plan = Plan::new(options);
    let out = &options.out;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    write_json(&out.join("plan.json"), &plan)?;
    let mut seeds = Vec::new();
    for &seed in &options.seeds {
        let r = run_seed(&plan, seed, &out.join(format!("seed-{seed}")), options.fresh, device, progress)?;
        seeds.push(r);
    }
    let before: Vec<&Row> = seeds.iter().map(|s| &s.before).collect();
    let after: Vec<&Row> = seeds.iter().map(|s| &s.after).collect();
    let report = RetrainReport {
        before: Summary::of("Before re-training", &before),
        after: Summary::of("After re-training", &after),
        plan,
        seeds,
        seconds: started.elapsed().as_secs_f64(),
    };
    write_atomic(&out.join("table.md"), report.table().as_bytes())?;
    write_json(&out.join("results.json"), &report)?;
    Ok(report)
}

/// Runs `f` as a named stage, recording its time.
fn stage<T>(
    times: &mut Vec<(String, f64)>,
    name: &str,
    progress: &dyn Progress,
    f: impl FnOnce() -> Result<T>,
) -> Result<T> {
    let t0 = Instant::now();
    progress.stage(name);
    let r = f().map_err(|e| Error::Invalid(format!("stage `{name}`: {e}")))?;
    let dt = t0.elapsed().as_secs_f64();
    progress.stage_done(name, dt);
    times.push((name.to_string(), dt));
    Ok(r)
}

fn run_seed(
    plan: &Plan,
    seed: u64,
    dir: &Path,
    fresh: bool,
    device: &Device,
    progress: &dyn Progress,
) -> Result<SeedResult> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let (street_a, street_b) = (dir.join("street_a"), dir.join("street_b"));
    let (export_a, export_b) = (dir.join("export_a"), dir.join("export_b"));
    let (run_before, run_after) = (dir.join("run_before"), dir.join("run_after"));
    let (seed_a, seed_b) = (seed, seed + 1);

    // What each stage depends on; a stage is redone when its key changes.
    let street_key = |seed: u64, frames: usize, noise: &str, focal: f64| {
        serde_json::json!({"seed": seed, "frames": frames, "size": plan.synth_size, "noise": noise,
            "focal_scale": focal, "keyframe_every": plan.keyframe_every})
    };
    let synth_a = street_key(seed_a, plan.frames_a, "clean", 1.0);
    let synth_b = street_key(seed_b, plan.frames_b, "colmap", plan.focal_scale_b);
    let export_a_key = serde_json::json!({"street": synth_a, "size": plan.export_size, "depth": "map"});
    let export_b_key = serde_json::json!({"street": synth_b, "size": plan.export_size, "depth": plan.depth_b,
        "test_every": plan.test_every});
    let mut before_key = serde_json::json!({"data": export_a_key, "steps": plan.pretrain_steps, "lr": plan.lr,
        "width": plan.width_factor, "batch": plan.batch, "seed": seed});
    // Settings added later enter the key only when they differ from what runs had before them,
    // so that finished runs stay reusable.
    if plan.plane_scale != crate::model::PLANE_SCALE {
        before_key["plane_scale"] = serde_json::json!(plan.plane_scale);
    }
    if plan.schedule != crate::train::Schedule::Constant {
        before_key["schedule"] = serde_json::json!(plan.schedule);
    }
    if plan.flip {
        before_key["flip"] = serde_json::json!(true);
    }
    if plan.assign != 0.0 {
        before_key["assign"] = serde_json::json!(plan.assign);
    }
    if plan.plane_prior {
        before_key["plane_prior"] = serde_json::json!(STREET_PRIOR);
    }
    let mut after_key = serde_json::json!({"init": before_key, "data": export_b_key, "steps": plan.finetune_steps,
        "lr": plan.finetune_lr, "mask_invalid": plan.mask_invalid});
    for k in ["schedule", "flip", "assign"] {
        if let Some(v) = before_key.get(k) {
            after_key[k] = v.clone();
        }
    }

    let mut t = Vec::new();
    let p = progress;
    let a = Street { dir: &street_a, seed: seed_a, frames: plan.frames_a, noise: NoisePreset::Clean, focal_scale: 1.0 };
    stage(&mut t, "synth street A (clean maps)", p, || stages::synth_street(&a, plan, &synth_a.to_string(), fresh, p))?;
    stage(&mut t, "propagate street A", p, || stages::propagate_street(&street_a, &synth_a.to_string(), fresh, p))?;
    stage(&mut t, "export street A", p, || {
        stages::export_street(&street_a, &export_a, plan, None, DepthSource::Map, &export_a_key.to_string(), fresh, p)
    })?;
    let b = Street {
        dir: &street_b,
        seed: seed_b,
        frames: plan.frames_b,
        noise: NoisePreset::Colmap,
        focal_scale: plan.focal_scale_b,
    };
    stage(&mut t, "synth street B (COLMAP-like maps, other camera)", p, || {
        stages::synth_street(&b, plan, &synth_b.to_string(), fresh, p)
    })?;
    stage(&mut t, "propagate street B", p, || stages::propagate_street(&street_b, &synth_b.to_string(), fresh, p))?;
    stage(&mut t, "export street B", p, || {
        let key = export_b_key.to_string();
        stages::export_street(&street_b, &export_b, plan, Some(plan.test_every), plan.depth_b, &key, fresh, p)
    })?;
    stage(&mut t, "pre-train on street A (before)", p, || {
        let tr = Training {
            steps: plan.pretrain_steps,
            lr: plan.lr,
            seed,
            init: None,
            plane_prior: plan.plane_prior,
            mask_invalid: false,
            key: before_key.to_string(),
            fresh,
        };
        stages::train_run(&export_a, &run_before, plan, &tr, device, p)
    })?;
    stage(&mut t, "fine-tune on street B's propagated labels (after)", p, || {
        let tr = Training {
            steps: plan.finetune_steps,
            lr: plan.finetune_lr,
            seed,
            init: Some(run_before.clone()),
            plane_prior: false,
            mask_invalid: plan.mask_invalid,
            key: after_key.to_string(),
            fresh,
        };
        stages::train_run(&export_b, &run_after, plan, &tr, device, p)
    })?;
    let (before, after) = stage(&mut t, "evaluate on street B's held-out frames", p, || {
        let test = Export::open(&export_b, Split::Test)?;
        let gt = truth::ground_truth(&street_b, &export_b, &test, &OutDir::new(dir.join("gt_b")))?;
        let pred = |name: &str| OutDir::new(dir.join(name));
        Ok((
            score::evaluate_run("Before re-training", &run_before, &test, &gt, &pred("pred_before"), device)?,
            score::evaluate_run("After re-training", &run_after, &test, &gt, &pred("pred_after"), device)?,
        ))
    })?;
    let result = SeedResult { seed, before, after, seconds: t };
    write_json(&dir.join("results.json"), &result)?;
    Ok(result)
}
