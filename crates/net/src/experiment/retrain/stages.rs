//! The stages of one street seed, each reused when it already ran with the same settings.
//!
//! A finished stage leaves a marker file holding its key (the settings it ran with, including
//! the keys of the stages it read from); it is redone when the key changes or `fresh` is set.
use super::plan::Plan;
use crate::data::{Augment, Export, Split};
use crate::error::{Error, Result};
use crate::experiment::Progress;
use crate::loss::LossConfig;
use crate::model::STREET_PRIOR;
use crate::train::{train, TrainOptions};
use crate::NetConfig;
use burn::tensor::Device;
use planeforge_core::atomic::write_atomic;
use planeforge_core::export::resize::{Fit, Size};
use planeforge_core::export::sample::DepthSource;
use planeforge_core::export::split::SplitRule;
use planeforge_core::export::{export, ExportOptions, Format, NoProgress};
use planeforge_core::project::{Overrides, Project};
use planeforge_core::propagate::run::Progress as PropagateProgress;
use planeforge_core::synth::{generate, NoisePreset, Progress as SynthProgress, SynthConfig};
use std::path::{Path, PathBuf};

fn done(marker: &Path, key: &str, fresh: bool) -> bool {
    !fresh && std::fs::read_to_string(marker).is_ok_and(|k| k == key)
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Error + '_ {
    move |e| Error::io(path, e)
}

/// One synthetic street: its seed, length, maps and camera.
pub struct Street<'a> {
    pub dir: &'a Path,
    pub seed: u64,
    pub frames: usize,
    pub noise: NoisePreset,
    pub focal_scale: f64,
}

pub fn synth_street(s: &Street<'_>, plan: &Plan, key: &str, fresh: bool, progress: &dyn Progress) -> Result<()> {
    let marker = s.dir.join(".synth-done");
    if done(&marker, key, fresh) {
        progress.note(&format!("reusing {}", s.dir.display()));
        return Ok(());
    }
    let [h, w] = plan.synth_size;
    let config = SynthConfig {
        seed: s.seed,
        frames: s.frames,
        width: w,
        height: h,
        focal: Some(1000.0 * w as f64 / 1280.0 * s.focal_scale),
        noise: s.noise,
        keyframe_every: plan.keyframe_every,
        shadows: false,
        ..SynthConfig::default()
    };
    progress.start("synth", s.frames as u64);
    generate(&config, s.dir, &mut |p| {
        if let SynthProgress::Frame { done, .. } = p {
            progress.advance(done as u64, "");
        }
    })?;
    progress.finish();
    write_atomic(&marker, key.as_bytes())?;
    Ok(())
}

/// Propagates a street's key-frame labels into its `out/`, opened as any project is.
pub fn propagate_street(dir: &Path, key: &str, fresh: bool, progress: &dyn Progress) -> Result<()> {
    let marker = dir.join(".propagate-done");
    if done(&marker, key, fresh) {
        progress.note(&format!("reusing {}/out", dir.display()));
        return Ok(());
    }
    let project = Project::open(dir, &Overrides::none())?;
    if project.keys.is_empty() {
        return Err(Error::Invalid(format!("{}: the street has no key-frame labels", dir.display())));
    }
    let step = std::sync::atomic::AtomicU64::new(0);
    let on_progress = |p: PropagateProgress| match p {
        PropagateProgress::Stage { name, total } => {
            step.store(0, std::sync::atomic::Ordering::Relaxed);
            progress.start(name, total as u64);
        }
        PropagateProgress::Step => {
            let n = step.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            progress.advance(n, "");
        }
    };
    // The core library's propagation: the project's labels and scale, out/ written with its run
    // record and replaced only when every frame was written.
    let report = project.propagate(None, &on_progress)?;
    progress.finish();
    progress.note(&format!(
        "{} key frames, {} planes, {} of {} frames written",
        report.key_frames, report.planes, report.frames_written, report.frames_scheduled
    ));
    write_atomic(&marker, key.as_bytes())?;
    Ok(())
}

/// Exports a propagated street in PlaneRecover's layout, holding out every `test_every`-th
/// key-frame window when asked.
pub fn export_street(
    project: &Path,
    out: &Path,
    plan: &Plan,
    test_every: Option<usize>,
    depth: DepthSource,
    key: &str,
    fresh: bool,
    progress: &dyn Progress,
) -> Result<()> {
    let marker = out.join(".export-done");
    if done(&marker, key, fresh) {
        progress.note(&format!("reusing {}", out.display()));
        return Ok(());
    }
    let opts = ExportOptions {
        format: Format::PlaneRecover,
        size: Some(Size::new(plan.export_size[0], plan.export_size[1])),
        fit: Fit::Crop,
        depth,
        split: test_every.map_or(SplitRule::None, SplitRule::Every),
        overwrite: true,
        // Frames beyond the last key frame's reach have no labels.
        skip_missing: true,
        ..ExportOptions::default()
    };
    let report = export(&[project.to_path_buf()], out, &opts, &NoProgress)?;
    progress.note(&format!("{} frames: {} train, {} test", report.frames, report.train, report.test));
    write_atomic(&marker, key.as_bytes())?;
    Ok(())
}

/// One training stage.
pub struct Training {
    pub steps: u64,
    pub lr: f64,
    pub seed: u64,
    /// Starting weights (a run folder); None = a fresh network.
    pub init: Option<PathBuf>,
    pub plane_prior: bool,
    pub mask_invalid: bool,
    pub key: String,
    pub fresh: bool,
}

/// Trains into `run`, resuming a run that was started with the same key.
pub fn train_run(
    export_dir: &Path,
    run: &Path,
    plan: &Plan,
    t: &Training,
    device: &Device,
    progress: &dyn Progress,
) -> Result<()> {
    let key_file = run.join(".stage-key");
    let same = std::fs::read_to_string(&key_file).is_ok_and(|k| k == t.key);
    if run.exists() && (t.fresh || !same) {
        std::fs::remove_dir_all(run).map_err(io(run))?;
    }
    if run.exists() {
        progress.note(&format!("continuing {}", run.display()));
    } else {
        write_atomic(&key_file, t.key.as_bytes())?;
    }
    let data = Export::open(export_dir, Split::Train)?;
    let opts = TrainOptions {
        steps: t.steps,
        batch: plan.batch,
        lr: t.lr,
        schedule: plan.schedule,
        net: NetConfig::new(plan.width_factor).with_plane_scale(plan.plane_scale),
        loss: LossConfig { mask_invalid: t.mask_invalid, assign: plan.assign, ..LossConfig::default() },
        augment: Some(Augment { flip: plan.flip, ..Augment::default() }),
        seed: t.seed,
        checkpoint_every: 250,
        init: t.init.clone(),
        plane_prior: t.plane_prior.then_some(STREET_PRIOR),
        ..TrainOptions::default()
    };
    progress.start("train", t.steps);
    let s = train(&data, &opts, run, device, &mut |r| progress.advance(r.step, &format!("loss {:.4}", r.row.loss)))?;
    progress.finish();
    if s.last_step == s.first_step {
        progress.note(&format!("already trained to step {}", s.last_step));
    } else {
        progress.note(&format!(
            "steps {}..{}, final loss {:.4}, {:.1} samples/s",
            s.first_step, s.last_step, s.final_loss, s.samples_per_s
        ));
    }
    Ok(())
}
