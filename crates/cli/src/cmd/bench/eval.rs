//! `planeforge bench eval`: evaluation throughput on a synthetic street (default 1,000 frames
//! at 320×192). Times the metrics on frames in memory, then, separately, reading the same frames
//! from an `out/` + `gt/` pair of folders, and the whole `evaluate` call. One JSON line.
use anyhow::Context;
use planeforge_core::eval::fixture::Street;
use planeforge_core::eval::load::load_frames;
use planeforge_core::eval::{evaluate, evaluate_frames, EvalOptions};
use rayon::prelude::*;
use std::path::PathBuf;
use std::time::Instant;

/// The target of issue 6: 1,000 frames at 192×320 within this many seconds.
const BUDGET_S: f64 = 5.0;

/// CPU seconds (user + system) used by this process so far: on a shared machine wall time
/// alone says more about the neighbours than about the code.
fn cpu_s() -> f64 {
    // SAFETY: getrusage only writes the struct it is given.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return f64::NAN;
    }
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(u.ru_utime) + tv(u.ru_stime)
}

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value_t = 1000)]
    pub frames: usize,
    #[arg(long, default_value_t = 320)]
    pub width: usize,
    #[arg(long, default_value_t = 192)]
    pub height: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Only time the metrics on in-memory frames (no files written).
    #[arg(long)]
    pub no_load: bool,
    /// Folder for the written frames (default: a temporary folder, removed afterwards).
    #[arg(long)]
    pub dir: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let street = Street::new(args.frames, args.width, args.height, args.seed);
    let rays = street.rays();
    let opts = EvalOptions::default();
    // Frames are generated in chunks (not timed) so memory stays bounded.
    let chunk = 100;
    let (mut eval_s, mut eval_cpu_s, mut dice_sum, mut evaluated) = (0.0, 0.0, 0.0, 0usize);
    for start in (0..args.frames).step_by(chunk) {
        let inputs: Vec<_> =
            (start..(start + chunk).min(args.frames)).into_par_iter().map(|k| street.input(k, &rays)).collect();
        let (t, c) = (Instant::now(), cpu_s());
        let report = evaluate_frames(&inputs, &opts);
        eval_s += t.elapsed().as_secs_f64();
        eval_cpu_s += cpu_s() - c;
        anyhow::ensure!(report.skipped.is_empty(), "benchmark frames were skipped: {:?}", report.skipped.first());
        evaluated += report.frames.len();
        dice_sum += report.frames.iter().filter_map(|f| f.dice).sum::<f64>();
    }
    let mut line = serde_json::json!({
        "bench": "eval",
        "frames": args.frames,
        "width": args.width,
        "height": args.height,
        "threads": rayon::current_num_threads(),
        "eval_s": eval_s,
        "eval_cpu_s": eval_cpu_s,
        "eval_frames_per_s": evaluated as f64 / eval_s,
        "budget_s": BUDGET_S,
        "eval_within_budget": args.frames <= 1000 && eval_s <= BUDGET_S,
        "mean_dice_percent": 100.0 * dice_sum / evaluated.max(1) as f64,
    });
    if !args.no_load {
        let temp = args.dir.is_none();
        let dir = args
            .dir
            .clone()
            .unwrap_or_else(|| std::env::temp_dir().join(format!("planeforge-bench-eval-{}", std::process::id())));
        let (pred, gt) = (dir.join("out"), dir.join("gt"));
        street.write(&pred, &gt).with_context(|| format!("writing benchmark frames under {}", dir.display()))?;
        let (t, c) = (Instant::now(), cpu_s());
        let loaded = load_frames(&pred, &gt, &opts)?;
        let load_s = t.elapsed().as_secs_f64();
        let load_cpu_s = cpu_s() - c;
        anyhow::ensure!(loaded.iter().all(|f| f.is_ok()), "benchmark frames failed to load");
        drop(loaded);
        let t = Instant::now();
        let report = evaluate(&pred, &gt, &opts)?;
        let total_s = t.elapsed().as_secs_f64();
        anyhow::ensure!(report.frames.len() == args.frames, "only {} frames evaluated from disk", report.frames.len());
        line["load_s"] = load_s.into();
        line["load_cpu_s"] = load_cpu_s.into();
        line["load_and_eval_s"] = total_s.into();
        if temp {
            std::fs::remove_dir_all(&dir).with_context(|| format!("removing {}", dir.display()))?;
        }
    }
    line["load_average_1m"] = std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|l| l.split_whitespace().next().and_then(|v| v.parse::<f64>().ok()))
        .into();
    println!("{line}");
    Ok(())
}
