//! `planeforge mvs WORKSPACE`: dense depth and normal maps with planeforge's own multi-view
//! stereo (CPU), written into the workspace's `stereo/` as COLMAP writes them.
use crate::progress;
use anyhow::Context;
use indicatif::ProgressBar;
use planeforge_mvs::{Event, Options, Pass, Report, Request};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    /// COLMAP undistorted workspace: images/ and sparse/ with PINHOLE or SIMPLE_PINHOLE cameras
    /// (the dense/ folder that `planeforge sfm` or COLMAP's image_undistorter writes).
    pub workspace: PathBuf,
    /// Largest side of the maps in pixels (larger images are scaled down) [default: the image size].
    #[arg(long, value_name = "N")]
    pub max_image_size: Option<u32>,
    /// Only these frames: comma-separated stems or image names and ranges A..B in sequence order
    /// (e.g. `60..70`). Geometric maps use the sources that have photometric maps.
    #[arg(long, value_name = "LIST")]
    pub frames: Option<String>,
    /// Source views per frame, chosen from the sparse model by shared points and triangulation angle.
    #[arg(long, value_name = "K", default_value_t = Options::default().sources)]
    pub sources: usize,
    /// Recompute frames whose maps exist (otherwise they are skipped, so a stopped run resumes).
    #[arg(long)]
    pub overwrite: bool,
    /// Without the planar prior (plane hypotheses from confident pixels and sparse points).
    #[arg(long)]
    pub no_planar_prior: bool,
    /// Photometric maps only (no geometric-consistency pass, no .geometric.bin).
    #[arg(long)]
    pub photometric_only: bool,
    /// Seed of the per-pixel random numbers (same seed, same maps, whatever the thread count).
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub seed: u64,
    /// Worker threads [default: all cores].
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
}

impl Args {
    fn options(&self) -> Options {
        let mut o = Options {
            max_image_size: self.max_image_size,
            sources: self.sources,
            planar_prior: !self.no_planar_prior,
            seed: self.seed,
            ..Options::default()
        };
        if self.photometric_only {
            o.geometric_iterations = 0;
        }
        o
    }
}

/// Runs the stereo with a progress bar per pass; warnings go to stderr.
pub fn compute(workspace: &Path, opts: &Options, req: &Request, jobs: Option<usize>) -> anyhow::Result<Report> {
    let bar: Mutex<Option<ProgressBar>> = Mutex::new(None);
    let on_event = |e: Event| {
        let mut b = bar.lock().unwrap_or_else(|p| p.into_inner());
        match e {
            Event::PassStart { pass, frames } => {
                if let Some(old) = b.take() {
                    old.finish_and_clear();
                }
                *b = Some(progress::bar(frames as u64, pass.as_str()));
            }
            Event::FrameDone { name, skipped, .. } => {
                if let Some(pb) = b.as_ref() {
                    pb.set_message(if skipped { format!("{name} (existed)") } else { name.to_string() });
                    pb.inc(1);
                }
            }
            Event::Warning(msg) => match b.as_ref() {
                Some(pb) => pb.suspend(|| eprintln!("warning: {msg}")),
                None => eprintln!("warning: {msg}"),
            },
        }
    };
    let work = || planeforge_mvs::run(workspace, opts, req, &on_event);
    let result = match jobs {
        Some(n) => rayon::ThreadPoolBuilder::new()
            .num_threads(n.max(1))
            .build()
            .context("starting worker threads")?
            .install(work),
        None => work(),
    };
    if let Some(pb) = bar.lock().unwrap_or_else(|p| p.into_inner()).take() {
        pb.finish_and_clear();
    }
    result.with_context(|| format!("multi-view stereo on {}", workspace.display()))
}

/// One line per pass: frames computed, time per frame, map size and sources.
pub fn pass_lines(report: &Report) -> Vec<String> {
    let mut out = Vec::new();
    for pass in [Pass::Photometric, Pass::Geometric] {
        let frames: Vec<_> = report.frames.iter().filter(|f| f.pass == pass).collect();
        if frames.is_empty() {
            continue;
        }
        let secs: f64 = frames.iter().map(|f| f.seconds).sum();
        let mpx = frames[0].width as f64 * frames[0].height as f64 / 1e6;
        let kept = frames.iter().map(|f| f.kept).sum::<f64>() / frames.len() as f64;
        let sources = frames.iter().map(|f| f.sources).sum::<usize>() as f64 / frames.len() as f64;
        out.push(format!(
            "{:<12}{} frame(s), {:.1} s per frame ({:.1} s per Mpixel) at {}×{}, {:.1} sources, {:.1} % of pixels kept",
            pass.as_str(),
            frames.len(),
            secs / frames.len() as f64,
            secs / frames.len() as f64 / mpx,
            frames[0].width,
            frames[0].height,
            sources,
            100.0 * kept
        ));
    }
    out
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let opts = args.options();
    let req = Request { frames: args.frames.clone(), overwrite: args.overwrite };
    let started = Instant::now();
    let report = compute(&args.workspace, &opts, &req, args.jobs)?;
    let seconds = started.elapsed().as_secs_f64();
    if args.json {
        let frames: Vec<serde_json::Value> = report
            .frames
            .iter()
            .map(|f| {
                serde_json::json!({
                    "name": f.name,
                    "pass": f.pass.as_str(),
                    "width": f.width,
                    "height": f.height,
                    "sources": f.sources,
                    "seconds": f.seconds,
                    "kept": f.kept,
                    "stages": f.stages.iter().map(|s| serde_json::json!({"stage": s.name, "seconds": s.seconds})).collect::<Vec<_>>(),
                })
            })
            .collect();
        let v = serde_json::json!({
            "workspace": args.workspace,
            "stereo": report.stereo_dir,
            "frames": frames,
            "skipped": report.skipped,
            "warnings": report.warnings,
            "seconds": seconds,
        });
        println!("{v}");
        return Ok(());
    }
    for line in pass_lines(&report) {
        println!("{line}");
    }
    if report.skipped > 0 {
        println!("skipped     {} frame pass(es) whose maps existed (--overwrite recomputes them)", report.skipped);
    }
    println!("maps        {} (depth_maps/, normal_maps/; {:.1} s in all)", report.stereo_dir.display(), seconds);
    println!("next        planeforge init PROJECT --colmap {}", args.workspace.display());
    Ok(())
}
