//! `planeforge bench propagate`: the cost of answering one target frame, per megapixel and per
//! core, for the default method, with the dissertation's method as the baseline measured in the
//! same run. Maps are loaded before the clock starts (their read time is reported separately) and
//! PNG encoding is not included. Prints one JSON line.
use anyhow::{bail, Context};
use planeforge_core::labels::raster::rasterise;
use planeforge_core::project::{Overrides, Project};
use planeforge_core::propagate::claim::{self, Candidate};
use planeforge_core::propagate::quality::{frame_result, Provenance};
use planeforge_core::propagate::rays::RayCache;
use planeforge_core::propagate::{classic, plane_map, run, FrameSource};
use planeforge_core::synth::{self, NoisePreset, SynthConfig};
use std::path::PathBuf;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    /// A project to measure on; default: a synthetic street generated into a temporary folder.
    #[arg(long)]
    project: Option<PathBuf>,
    /// Size of the generated street's frames.
    #[arg(long, default_value_t = 1280)]
    width: usize,
    #[arg(long, default_value_t = 720)]
    height: usize,
    /// Frames of the generated street (key frame every 10th).
    #[arg(long, default_value_t = 30)]
    frames: usize,
    /// Target frames timed (at most).
    #[arg(long, default_value_t = 20)]
    targets: usize,
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// CPU time of the process, ms: the timed work runs on one thread while the others idle, so this
/// is the cost per core, whatever the neighbours on a shared machine do to the wall clock.
fn cpu_ms() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 * 1e-6
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let tmp;
    let dir = match &args.project {
        Some(p) => p.clone(),
        None => {
            tmp = tempfile::tempdir().context("creating a temporary folder")?;
            let config = SynthConfig {
                seed: args.seed,
                frames: args.frames,
                width: args.width,
                height: args.height,
                noise: NoisePreset::Colmap,
                keyframe_every: 10,
                shadows: false,
                ..SynthConfig::default()
            };
            synth::generate(&config, tmp.path(), &mut |_| {}).context("generating the synthetic street")?;
            tmp.path().to_path_buf()
        }
    };
    let project = Project::open(&dir, &Overrides::none())?;
    let (settings, keys) = (&project.settings, &project.keys);
    if keys.is_empty() {
        bail!("{}: no key frames", dir.display());
    }
    let source = project.source()?;
    let ps = settings.propagate.clone();
    let rays = RayCache::default();
    let (map, _) = plane_map::build(&source, keys, &settings.fit, &ps, &rays);
    let (plans, _) = run::schedule(&map, source.frames().len(), &ps, None);
    let plans: Vec<_> = plans.into_iter().filter(|p| !p.is_key).take(args.targets).collect();
    if plans.is_empty() {
        bail!("no target frames in reach of a key frame");
    }
    let poses: Vec<_> = source.frames().iter().map(|f| f.cam_from_world).collect();
    let (mut load_ms, mut claim_ms, mut classic_ms) = (Vec::new(), Vec::new(), Vec::new());
    let (mut claim_cpu, mut classic_cpu) = (Vec::new(), Vec::new());
    let (mut pixels, mut planes) = (0usize, 0usize);
    for plan in &plans {
        let info = &source.frames()[plan.frame];
        let t0 = Instant::now();
        let Some(maps) = source.load(plan.frame, true)? else { continue };
        load_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        let r = rays.get(&maps.camera)?;
        pixels = maps.width() * maps.height();
        let cands: Vec<Candidate<'_>> = claim::candidates(&map, &plan.planes, &poses);
        planes += cands.len();
        let (t0, c0) = (Instant::now(), cpu_ms());
        let claims = claim::claim_frame(&maps, &r, &info.cam_from_world, &cands, &ps, settings.fit.max_depth_m)?;
        let answers = claims.answers(&cands);
        let result = frame_result(plan.frame, info, &maps, &r, &claims.labels, &answers, Provenance::default(), &ps);
        claim_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        claim_cpu.push(cpu_ms() - c0);
        std::hint::black_box(&result);
        // Baseline: the classic method from the nearest key frame (key regions prepared untimed, as
        // a run keeps them for the whole window).
        let k = plan.keys[0];
        let Some(kmaps) = source.load(k, false)? else { continue };
        let kr = rays.get(&kmaps.camera)?;
        let Some(key) = map.key(k) else { continue };
        let regions: Vec<_> = key
            .planes
            .iter()
            .filter_map(|(lp, idx)| {
                let idx = (*idx)?;
                let mask = rasterise(lp, key.image_width, key.image_height, kmaps.width(), kmaps.height());
                Some(classic::key_region(idx, &mask, &kmaps, &kr, settings.fit.max_depth_m))
            })
            .collect();
        let kpose = source.frames()[k].cam_from_world;
        let (t0, c0) = (Instant::now(), cpu_ms());
        let props: Vec<_> = regions
            .iter()
            .filter_map(|reg| {
                classic::propagate_region(reg, &kpose, &maps, &r, &info.cam_from_world, &settings.fit, &ps)
            })
            .collect();
        let labels = classic::combine(&props, &maps, &r);
        classic_ms.push(t0.elapsed().as_secs_f64() * 1e3);
        classic_cpu.push(cpu_ms() - c0);
        std::hint::black_box(&labels);
    }
    let mpix = pixels as f64 / 1e6;
    let claim_med = median(claim_ms.clone());
    let classic_med = median(classic_ms.clone());
    let (claim_cpu_med, classic_cpu_med) = (median(claim_cpu), median(classic_cpu));
    let line = serde_json::json!({
        "bench": "propagate",
        "frames_timed": claim_ms.len(),
        "width": source.frames()[plans[0].frame].image_width,
        "height": source.frames()[plans[0].frame].image_height,
        "planes_per_frame": planes as f64 / plans.len() as f64,
        "claim_ms_per_frame": claim_med,
        "claim_ms_per_mpix_per_core": claim_med / mpix,
        "claim_cpu_ms_per_frame": claim_cpu_med,
        "claim_cpu_ms_per_mpix": claim_cpu_med / mpix,
        "classic_ms_per_frame": classic_med,
        "classic_cpu_ms_per_frame": classic_cpu_med,
        "classic_ms_per_mpix_per_core": classic_med / mpix,
        "speedup_vs_classic": classic_med / claim_med,
        "speedup_vs_classic_cpu": classic_cpu_med / claim_cpu_med,
        "load_ms_per_frame": median(load_ms),
        "goal_ms_per_mpix_per_core": 10.0,
    });
    println!("{line}");
    Ok(())
}
