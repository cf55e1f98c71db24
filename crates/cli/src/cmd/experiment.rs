//! `planeforge experiment retrain`: the dissertation's re-training experiment (chapter 5.1,
//! Table 5.1) on synthetic streets, reproducible by one command.
//!
//! 1. Street A ("before", like SYNTHIA): a synthetic street with clean maps; its propagated
//!    labels are near-exact. The network is pre-trained on its PlaneRecover export.
//! 2. Street B (another seed and camera): COLMAP-like noisy maps, key frames labelled,
//!    propagated by our pipeline, exported with a held-out test split (whole key-frame windows).
//! 3. "after": the pre-trained network fine-tuned on B's training frames (propagated labels).
//! 4. Both networks predict B's held-out frames; they are scored against B's exact ground
//!    truth (labels, planes, depth) resampled to the export geometry → the table.
//!
//! Everything lands under `--out` (default `retrain/`); finished stages are reused when the
//! command is run again (training resumes from its checkpoints).
use crate::cmd::predict::write_prediction;
use anyhow::{bail, Context};
use planeforge_colmap::{DepthMap, Reconstruction};
use planeforge_core::atomic::{read_json, write_atomic, write_json};
use planeforge_core::eval::{evaluate_frames, EvalOptions, FrameInput, LabelMap, Matching, Rays};
use planeforge_core::export::resize::{Fit, Resample, Size};
use planeforge_core::export::sample::DepthSource;
use planeforge_core::export::{export, ExportOptions, Format, NoProgress};
use planeforge_core::records::{FramePlanes, GtPlanes, LabelRecord};
use planeforge_core::synth::{generate, NoisePreset, SynthConfig};
use planeforge_core::Plane;
use planeforge_net::data::{image_input, Augment, Export, Split};
use planeforge_net::device::{device, Backend};
use planeforge_net::loss::LossConfig;
use planeforge_net::model::STREET_PRIOR;
use planeforge_net::predict::predict;
use planeforge_net::run::open_trained;
use planeforge_net::train::{train, TrainOptions};
use planeforge_net::NetConfig;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

#[derive(clap::Subcommand)]
pub enum What {
    /// Pre-train on one synthetic street, fine-tune on another's propagated labels, and compare
    /// both on its held-out frames (the dissertation's Table 5.1).
    Retrain(RetrainArgs),
}

#[derive(clap::Args, Clone)]
pub struct RetrainArgs {
    /// Output folder (streets, exports, runs, predictions, the table).
    #[arg(long, default_value = "retrain")]
    pub out: PathBuf,
    /// The full-size experiment (192×320, the published network, long training): for a GPU.
    #[arg(long)]
    pub gpu_size: bool,
    #[arg(long, default_value = "flex")]
    pub backend: String,
    #[arg(long, default_value_t = 8964)]
    pub seed: u64,
    /// Override the pre-training steps of the chosen size.
    #[arg(long)]
    pub pretrain_steps: Option<u64>,
    /// Override the fine-tuning steps of the chosen size.
    #[arg(long)]
    pub finetune_steps: Option<u64>,
    /// Override the pre-training learning rate of the chosen size.
    #[arg(long)]
    pub lr: Option<f64>,
    /// Override the fine-tuning learning rate of the chosen size.
    #[arg(long)]
    pub finetune_lr: Option<f64>,
    /// Depth of street B's training export: `planes` (each labelled pixel gets the depth of its
    /// propagated plane, the map elsewhere) or `map` (the COLMAP-like map with its holes and noise).
    #[arg(long, default_value = "planes")]
    pub depth: String,
    /// Mask pixels without depth in the loss while fine-tuning (PlaneRecover has no mask).
    #[arg(long)]
    pub mask_invalid: bool,
    /// Pre-train from PlaneRecover's zero-bias plane head instead of axis-aligned starting planes.
    #[arg(long)]
    pub no_plane_prior: bool,
    /// Redo every stage instead of reusing finished ones.
    #[arg(long)]
    pub fresh: bool,
}

/// The experiment's size.
#[derive(Clone, Debug, Serialize)]
pub struct Plan {
    pub export_size: [u32; 2],
    pub width_factor: f64,
    pub synth_size: [usize; 2],
    pub frames_a: usize,
    pub frames_b: usize,
    pub keyframe_every: usize,
    pub test_every: usize,
    pub pretrain_steps: u64,
    pub finetune_steps: u64,
    pub batch: usize,
    /// Adam learning rate of pre-training and of fine-tuning.
    pub lr: f64,
    pub finetune_lr: f64,
    /// Depth source of street B's export.
    pub depth_b: DepthSource,
    pub seed_a: u64,
    pub seed_b: u64,
    pub focal_scale_b: f64,
    pub mask_invalid: bool,
    /// The pre-trained network starts from axis-aligned planes (`STREET_PRIOR`).
    pub plane_prior: bool,
}

impl Plan {
    fn new(a: &RetrainArgs) -> anyhow::Result<Plan> {
        let depth_b: DepthSource = a.depth.parse().map_err(|e: String| anyhow::anyhow!("--depth: {e}"))?;
        let mut p = if a.gpu_size {
            Plan {
                export_size: [192, 320],
                width_factor: 1.0,
                synth_size: [720, 1280],
                frames_a: 400,
                frames_b: 300,
                keyframe_every: 10,
                test_every: 10,
                pretrain_steps: 40_000,
                finetune_steps: 20_000,
                batch: 4,
                lr: 1e-4,
                finetune_lr: 1e-4,
                depth_b,
                seed_a: a.seed,
                seed_b: a.seed + 1,
                focal_scale_b: 0.8,
                mask_invalid: a.mask_invalid,
                plane_prior: !a.no_plane_prior,
            }
        } else {
            Plan {
                export_size: [96, 160],
                width_factor: 0.25,
                synth_size: [270, 480],
                frames_a: 120,
                // 16 key-frame windows: every 4th (4 windows, ~40 frames) is held out.
                frames_b: 160,
                keyframe_every: 10,
                test_every: 4,
                pretrain_steps: 1500,
                finetune_steps: 1000,
                batch: 4,
                // Ten times PlaneRecover's rate: the CPU run has ~2,000 steps where the original had
                // 500,000, and the ×0.01 plane head otherwise cannot reach street-scale planes.
                lr: 1e-3,
                finetune_lr: 1e-3,
                depth_b,
                seed_a: a.seed,
                seed_b: a.seed + 1,
                focal_scale_b: 0.8,
                mask_invalid: a.mask_invalid,
                plane_prior: !a.no_plane_prior,
            }
        };
        if let Some(s) = a.pretrain_steps {
            p.pretrain_steps = s;
        }
        if let Some(s) = a.finetune_steps {
            p.finetune_steps = s;
        }
        if let Some(lr) = a.lr {
            p.lr = lr;
        }
        if let Some(lr) = a.finetune_lr {
            p.finetune_lr = lr;
        }
        Ok(p)
    }
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.what {
        What::Retrain(a) => retrain(&a),
    }
}

/// One row of the table.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub model: String,
    pub abs_rel: Option<f64>,
    pub orientation_error_rad: Option<f64>,
    pub dice_percent: Option<f64>,
    pub ri: Option<f64>,
    pub voi: Option<f64>,
    pub sc: Option<f64>,
    pub frames: usize,
}

fn stage<T>(name: &str, f: impl FnOnce() -> anyhow::Result<T>) -> anyhow::Result<T> {
    let t0 = Instant::now();
    eprintln!("== {name}");
    let r = f().with_context(|| format!("stage `{name}`"))?;
    eprintln!("   {name}: {:.1} s", t0.elapsed().as_secs_f64());
    Ok(r)
}

/// A finished stage leaves a marker holding the settings it ran with (`key`, which includes the
/// keys of the stages it read from); it is reused only while they stay the same.
fn done(marker: &Path, key: &str, fresh: bool) -> bool {
    !fresh && std::fs::read_to_string(marker).is_ok_and(|k| k == key)
}

fn synth_street(
    dir: &Path,
    plan: &Plan,
    seed: u64,
    frames: usize,
    noise: NoisePreset,
    focal_scale: f64,
    key: &str,
    fresh: bool,
) -> anyhow::Result<()> {
    let marker = dir.join(".synth-done");
    if done(&marker, key, fresh) {
        eprintln!("   reusing {}", dir.display());
        return Ok(());
    }
    let [h, w] = plan.synth_size;
    let config = SynthConfig {
        seed,
        frames,
        width: w,
        height: h,
        focal: Some(1000.0 * w as f64 / 1280.0 * focal_scale),
        noise,
        keyframe_every: plan.keyframe_every,
        shadows: false,
        ..SynthConfig::default()
    };
    let bar = crate::progress::bar(frames as u64, "synth");
    generate(&config, dir, &mut |p| {
        if let planeforge_core::synth::Progress::Frame { done, .. } = p {
            bar.set_position(done as u64);
        }
    })?;
    bar.finish();
    write_atomic(&marker, key.as_bytes())?;
    Ok(())
}

fn propagate_street(dir: &Path, key: &str, fresh: bool) -> anyhow::Result<()> {
    let marker = dir.join(".propagate-done");
    if done(&marker, key, fresh) {
        eprintln!("   reusing {}/out", dir.display());
        return Ok(());
    }
    crate::cmd::propagate::run(crate::cmd::propagate::Args {
        project: dir.to_path_buf(),
        method: None,
        ahead: None,
        behind: None,
        frames: None,
        out: None,
        jobs: None,
        json: false,
        set: Vec::new(),
    })?;
    write_atomic(&marker, key.as_bytes())?;
    Ok(())
}

fn export_street(
    project: &Path,
    out: &Path,
    plan: &Plan,
    test_every: Option<usize>,
    depth: DepthSource,
    key: &str,
    fresh: bool,
) -> anyhow::Result<()> {
    let marker = out.join(".export-done");
    if done(&marker, key, fresh) {
        eprintln!("   reusing {}", out.display());
        return Ok(());
    }
    let opts = ExportOptions {
        format: Format::PlaneRecover,
        size: Some(Size::new(plan.export_size[0], plan.export_size[1])),
        fit: Fit::Crop,
        depth,
        split: match test_every {
            Some(k) => planeforge_core::export::split::SplitRule::Every(k),
            None => planeforge_core::export::split::SplitRule::None,
        },
        overwrite: true,
        // Frames beyond the last key frame's reach have no labels.
        skip_missing: true,
        ..ExportOptions::default()
    };
    let report = export(&[project.to_path_buf()], out, &opts, &NoProgress)?;
    eprintln!("   {} frames: {} train, {} test", report.frames, report.train, report.test);
    write_atomic(&marker, key.as_bytes())?;
    Ok(())
}

/// One training stage: its steps, rate, starting weights, loss mask and stage key.
struct Training {
    steps: u64,
    lr: f64,
    init: Option<PathBuf>,
    plane_prior: bool,
    mask: bool,
    key: String,
    fresh: bool,
}

fn train_run(
    export_dir: &Path,
    run: &Path,
    plan: &Plan,
    t: &Training,
    dev: &planeforge_net::burn::tensor::Device,
) -> anyhow::Result<()> {
    let Training { steps, lr, ref init, plane_prior, mask, ref key, fresh } = *t;
    // A run folder resumes from its checkpoint only when it was started with the same settings.
    let key_file = run.join(".stage-key");
    let same = std::fs::read_to_string(&key_file).is_ok_and(|k| &k == key);
    if run.exists() && (fresh || !same) {
        std::fs::remove_dir_all(run).with_context(|| format!("removing {}", run.display()))?;
    }
    if !run.exists() {
        write_atomic(&key_file, key.as_bytes())?;
    } else {
        eprintln!("   continuing {}", run.display());
    }
    let data = Export::open(export_dir, Split::Train)?;
    let opts = TrainOptions {
        steps,
        batch: plan.batch,
        lr,
        net: NetConfig::new(plan.width_factor),
        loss: LossConfig { mask_invalid: mask, ..LossConfig::default() },
        augment: Some(Augment::default()),
        seed: plan.seed_a,
        checkpoint_every: 250,
        init: init.clone(),
        plane_prior: plane_prior.then_some(STREET_PRIOR),
        ..TrainOptions::default()
    };
    let bar = crate::progress::bar(steps, "train");
    let s = train(&data, &opts, run, dev, &mut |r| {
        bar.set_position(r.step);
        bar.set_message(format!("loss {:.4}", r.row.loss));
    })?;
    bar.finish();
    if s.last_step == s.first_step {
        eprintln!("   already trained to step {}", s.last_step);
    } else {
        eprintln!(
            "   steps {}..{}, final loss {:.4}, {:.1} samples/s",
            s.first_step, s.last_step, s.final_loss, s.samples_per_s
        );
    }
    Ok(())
}

/// The test frames of street B: the export's samples with the source image names.
fn test_frames(export_dir: &Path) -> anyhow::Result<(Export, BTreeMap<String, String>)> {
    let test = Export::open(export_dir, Split::Test)?;
    let sources = export_dir.join("sources.csv");
    let text = std::fs::read_to_string(&sources).with_context(|| format!("reading {}", sources.display()))?;
    let mut names = BTreeMap::new();
    for (i, line) in text.lines().enumerate().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        if f.len() < 5 {
            bail!("{}: line {}: expected folder,frame,split,project,image", sources.display(), i + 1);
        }
        names.insert(format!("{}_{}", f[0], f[1]), f[f.len() - 1].trim_matches('"').to_string());
    }
    Ok((test, names))
}

/// Smallest ground-truth plane kept for scoring, as a fraction of the frame.
pub const MIN_GT_AREA: f64 = 0.01;

/// Ground truth of street B resampled to the export geometry, one entry per test frame.
struct GtFrame {
    labels: LabelMap,
    planes: BTreeMap<u16, Plane>,
    depth: Vec<f32>,
    rays: Arc<Rays>,
}

fn ground_truth(
    street: &Path,
    test: &Export,
    names: &BTreeMap<String, String>,
    gt_out: &Path,
) -> anyhow::Result<BTreeMap<String, GtFrame>> {
    let gt = street.join("gt");
    let planes: GtPlanes = read_json(&gt.join("planes.json"))?;
    let world: BTreeMap<u16, Plane> = planes
        .planes
        .iter()
        .filter_map(|p| {
            let plane = Plane::new(nalgebra::Vector3::new(p.n[0], p.n[1], p.n[2]), p.d)?;
            Some((u16::try_from(p.id + 1).ok()?, plane))
        })
        .collect();
    let model = Reconstruction::read(&gt.join("sparse/0"))?;
    let by_name: BTreeMap<&str, &planeforge_colmap::Image> =
        model.images.values().map(|im| (im.name.as_str(), im)).collect();
    let (h, w) = (test.height, test.width);
    let mut out = BTreeMap::new();
    for (i, s) in test.samples.iter().enumerate() {
        let stem = s.stem();
        let name = names.get(&stem).with_context(|| format!("{stem} is not in sources.csv"))?;
        let image = by_name
            .get(name.as_str())
            .with_context(|| format!("{name} is not in {}", gt.join("sparse/0").display()))?;
        let camera = model.cameras.get(&image.camera_id).context("image without camera")?;
        let resample = Resample::new(camera, Size::new(h as u32, w as u32), Fit::Crop)?;
        let k = test.load(i)?.k;
        let (fx, fy, cx, cy) = resample.k.integer_grid();
        if ((fx - k[0] as f64).abs() > 1e-3 * fx)
            || (cx - k[2] as f64).abs() > 1e-2
            || (cy - k[3] as f64).abs() > 1e-2
            || (fy - k[1] as f64).abs() > 1e-3 * fy
        {
            bail!(
                "{stem}: the export's intrinsics {k:?} differ from the ground-truth camera's ({fx}, {fy}, {cx}, {cy})"
            );
        }
        let name_stem = Path::new(name).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let seg_path = gt.join("segmentation").join(format!("{name_stem}.png"));
        let seg = planeforge_core::eval::load::read_label_png(&seg_path)?;
        let labels = LabelMap::new(w, h, resample.nearest(&seg.data, seg.width as u32, seg.height as u32, 0u16));
        let depth_path =
            [gt.join("depth").join(format!("{name}.bin")), gt.join("depth").join(format!("{name_stem}.bin"))]
                .into_iter()
                .find(|p| p.is_file())
                .with_context(|| format!("no ground-truth depth for {name} in {}", gt.join("depth").display()))?;
        let dm = DepthMap::read(&depth_path)?;
        let (dw, dh) = (dm.width() as u32, dm.height() as u32);
        let mut depth = resample.nearest(&dm.0.data[..(dw * dh) as usize], dw, dh, 0f32);
        // Rays on PlaneRecover's integer pixel grid, the convention the network was trained in.
        let mut data = Vec::with_capacity(w * h);
        for r in 0..h {
            for c in 0..w {
                data.push(nalgebra::Vector3::new(
                    (c as f64 - k[2] as f64) / k[0] as f64,
                    (r as f64 - k[3] as f64) / k[1] as f64,
                    1.0,
                ));
            }
        }
        let rays = Arc::new(Rays { width: w, height: h, data });
        let cam_planes: BTreeMap<u16, Plane> =
            world.iter().map(|(&l, p)| (l, p.to_cam(&image.cam_from_world))).collect();
        // On planar pixels the exact depth is the plane's own at this grid point.
        for (q, &l) in labels.data.iter().enumerate() {
            if let Some(z) = cam_planes.get(&l).and_then(|p| p.ray_depth(&rays.data[q])) {
                depth[q] = z as f32;
            }
        }
        // The street's ground truth holds every window, door and kerb face (200+ planes per frame);
        // the network predicts 5. Planes under MIN_GT_AREA of the frame count as non-planar, which
        // keeps the ~7 planes a person would label (≈ 78 % of the pixels).
        let mut area: BTreeMap<u16, usize> = BTreeMap::new();
        for &l in &labels.data {
            *area.entry(l).or_default() += 1;
        }
        let min_area = (MIN_GT_AREA * (w * h) as f64).ceil() as usize;
        let keep = |l: u16| l != 0 && area.get(&l).copied().unwrap_or(0) >= min_area;
        let labels = LabelMap::new(w, h, labels.data.iter().map(|&l| if keep(l) { l } else { 0 }).collect());
        let present: BTreeMap<u16, Plane> = cam_planes.into_iter().filter(|(l, _)| keep(*l)).collect();
        write_gt_frame(gt_out, &stem, name, &labels, &present)?;
        out.insert(stem, GtFrame { labels, planes: present, depth, rays });
    }
    Ok(out)
}

/// The resampled ground truth as an `out/`-style folder (`planeforge eval --gt` reads it).
fn write_gt_frame(
    dir: &Path,
    stem: &str,
    image: &str,
    labels: &LabelMap,
    planes: &BTreeMap<u16, Plane>,
) -> anyhow::Result<()> {
    let mut remap = BTreeMap::new();
    for (i, &l) in planes.keys().enumerate() {
        remap.insert(l, (i + 1).min(255) as u8);
    }
    let raw: Vec<u8> = labels.data.iter().map(|l| remap.get(l).copied().unwrap_or(0)).collect();
    let img = image::GrayImage::from_raw(labels.width as u32, labels.height as u32, raw).context("label map size")?;
    let mut buf = std::io::Cursor::new(Vec::new());
    img.write_to(&mut buf, image::ImageFormat::Png)?;
    write_atomic(&dir.join("segmentation").join(format!("{stem}.png")), buf.get_ref())?;
    let records = planes
        .iter()
        .map(|(l, p)| LabelRecord {
            label: remap[l] as u32,
            plane_id: *l as u32 - 1,
            class: None,
            n_world: [p.n.x, p.n.y, p.n.z],
            d_world: p.d,
            n_cam: [p.n.x, p.n.y, p.n.z],
            d_cam: p.d,
            pixels: labels.data.iter().filter(|&&v| v == *l).count() as u64,
            inlier_ratio: 1.0,
            rms_m: 0.0,
        })
        .collect();
    let fp = FramePlanes {
        image: image.to_string(),
        width: labels.width as u32,
        height: labels.height as u32,
        labels: records,
        ..Default::default()
    };
    write_json(&dir.join("planes").join(format!("{stem}.json")), &fp)?;
    Ok(())
}

fn evaluate_run(
    name: &str,
    run: &Path,
    test: &Export,
    gt: &BTreeMap<String, GtFrame>,
    pred_out: &Path,
    dev: &planeforge_net::burn::tensor::Device,
) -> anyhow::Result<Row> {
    let (_, model) = open_trained(run, dev)?;
    let mut frames = Vec::new();
    for (i, s) in test.samples.iter().enumerate() {
        let stem = s.stem();
        let Some(g) = gt.get(&stem) else { continue };
        let d = test.load(i)?;
        let pred = predict(&model, image_input(&d.rgb, test.height, test.width, dev));
        write_prediction(pred_out, &stem, &format!("{}/{}.jpg", s.folder, s.frame), &pred, Some(d.k))?;
        let fp = pred.frame_planes(&stem);
        let pred_planes: BTreeMap<u16, Plane> = fp
            .labels
            .iter()
            .filter_map(|l| Some((l.label as u16, Plane::new(nalgebra::Vector3::from(l.n_cam), l.d_cam)?)))
            .collect();
        frames.push(FrameInput {
            stem,
            gt: g.labels.clone(),
            pred: LabelMap::new(pred.width, pred.height, pred.labels.iter().map(|&v| v as u16).collect()),
            gt_planes: g.planes.clone(),
            pred_planes,
            gt_depth: Some(g.depth.clone()),
            rays: Some(g.rays.clone()),
            key_distance: None,
        });
    }
    let report = evaluate_frames(&frames, &EvalOptions { matching: Matching::Hungarian, ..Default::default() });
    let metrics = report.metrics();
    let get = |n: &str| metrics.iter().find(|m| m.name == n).and_then(|m| m.value);
    write_json(&pred_out.join("eval.json"), &report.to_json())?;
    Ok(Row {
        model: name.to_string(),
        abs_rel: get("dissertation.abs_rel"),
        orientation_error_rad: get("dissertation.orientation_error_rad"),
        dice_percent: get("dissertation.dice"),
        ri: get("planerecover.ri"),
        voi: get("planerecover.voi"),
        sc: get("planerecover.sc"),
        frames: report.frames.len(),
    })
}

fn fmt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "–".to_string(), |v| format!("{v:.digits$}"))
}

pub fn table(rows: &[Row]) -> String {
    let mut s = String::from(
        "| | ABS_REL | OrienError (rad) | DICE | RI | VOI | SC | frames |\n|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {} | {}% | {} | {} | {} | {} |\n",
            r.model,
            fmt(r.abs_rel, 4),
            fmt(r.orientation_error_rad, 4),
            fmt(r.dice_percent, 1),
            fmt(r.ri, 3),
            fmt(r.voi, 3),
            fmt(r.sc, 3),
            r.frames
        ));
    }
    s
}

fn retrain(a: &RetrainArgs) -> anyhow::Result<()> {
    let started = Instant::now();
    let plan = Plan::new(a)?;
    let dev = device(a.backend.parse::<Backend>()?)?;
    let out = &a.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    write_json(&out.join("plan.json"), &plan)?;
    let (street_a, street_b) = (out.join("street_a"), out.join("street_b"));
    let (export_a, export_b) = (out.join("export_a"), out.join("export_b"));
    let (run_before, run_after) = (out.join("run_before"), out.join("run_after"));

    // What each stage depends on; a stage is redone when its key changes.
    let street_key = |seed: u64, frames: usize, noise: &str, focal: f64| {
        serde_json::json!({"seed": seed, "frames": frames, "size": plan.synth_size, "noise": noise,
            "focal_scale": focal, "keyframe_every": plan.keyframe_every})
    };
    let synth_a = street_key(plan.seed_a, plan.frames_a, "clean", 1.0);
    let synth_b = street_key(plan.seed_b, plan.frames_b, "colmap", plan.focal_scale_b);
    let export_a_key = serde_json::json!({"street": synth_a, "size": plan.export_size, "depth": "map"});
    let export_b_key = serde_json::json!({"street": synth_b, "size": plan.export_size, "depth": plan.depth_b,
        "test_every": plan.test_every});
    let mut before_key = serde_json::json!({"data": export_a_key, "steps": plan.pretrain_steps, "lr": plan.lr,
        "width": plan.width_factor, "batch": plan.batch, "seed": plan.seed_a});
    if plan.plane_prior {
        before_key["plane_prior"] = serde_json::json!(STREET_PRIOR);
    }
    let after_key = serde_json::json!({"init": before_key, "data": export_b_key, "steps": plan.finetune_steps,
        "lr": plan.finetune_lr, "mask_invalid": plan.mask_invalid});

    stage("synth street A (clean maps)", || {
        let key = synth_a.to_string();
        synth_street(&street_a, &plan, plan.seed_a, plan.frames_a, NoisePreset::Clean, 1.0, &key, a.fresh)
    })?;
    stage("propagate street A", || propagate_street(&street_a, &synth_a.to_string(), a.fresh))?;
    stage("export street A", || {
        export_street(&street_a, &export_a, &plan, None, DepthSource::Map, &export_a_key.to_string(), a.fresh)
    })?;
    stage("synth street B (COLMAP-like maps, other camera)", || {
        let key = synth_b.to_string();
        let noise = NoisePreset::Colmap;
        synth_street(&street_b, &plan, plan.seed_b, plan.frames_b, noise, plan.focal_scale_b, &key, a.fresh)
    })?;
    stage("propagate street B", || propagate_street(&street_b, &synth_b.to_string(), a.fresh))?;
    stage("export street B", || {
        let key = export_b_key.to_string();
        export_street(&street_b, &export_b, &plan, Some(plan.test_every), plan.depth_b, &key, a.fresh)
    })?;

    stage("pre-train on street A (before)", || {
        let t = Training {
            steps: plan.pretrain_steps,
            lr: plan.lr,
            init: None,
            plane_prior: plan.plane_prior,
            mask: false,
            key: before_key.to_string(),
            fresh: a.fresh,
        };
        train_run(&export_a, &run_before, &plan, &t, &dev)
    })?;
    stage("fine-tune on street B's propagated labels (after)", || {
        let t = Training {
            steps: plan.finetune_steps,
            lr: plan.finetune_lr,
            init: Some(run_before.clone()),
            plane_prior: false,
            mask: plan.mask_invalid,
            key: after_key.to_string(),
            fresh: a.fresh,
        };
        train_run(&export_b, &run_after, &plan, &t, &dev)
    })?;

    let rows = stage("evaluate on street B's held-out frames", || {
        let (test, names) = test_frames(&export_b)?;
        let gt = ground_truth(&street_b, &test, &names, &out.join("gt_b"))?;
        Ok(vec![
            evaluate_run("Before re-training", &run_before, &test, &gt, &out.join("pred_before"), &dev)?,
            evaluate_run("After re-training", &run_after, &test, &gt, &out.join("pred_after"), &dev)?,
        ])
    })?;
    let t = table(&rows);
    println!("{t}");
    write_atomic(&out.join("table.md"), t.as_bytes())?;
    write_json(
        &out.join("results.json"),
        &serde_json::json!({"plan": plan, "rows": rows, "seconds": started.elapsed().as_secs_f64()}),
    )?;
    let better = |b: Option<f64>, a: Option<f64>, lower: bool| match (b, a) {
        (Some(b), Some(a)) => {
            if lower {
                a < b
            } else {
                a > b
            }
        }
        _ => false,
    };
    let (b, af) = (&rows[0], &rows[1]);
    let wins = [
        better(b.abs_rel, af.abs_rel, true),
        better(b.orientation_error_rad, af.orientation_error_rad, true),
        better(b.dice_percent, af.dice_percent, false),
    ];
    println!(
        "after beats before on ABS_REL: {}, OrienError: {}, DICE: {} ({:.0} s in all; {})",
        wins[0],
        wins[1],
        wins[2],
        started.elapsed().as_secs_f64(),
        out.join("table.md").display()
    );
    Ok(())
}
