//! `planeforge propagate PROJECT`: fit the key frames' planes and write every frame's plane map
//! and plane parameters into `PROJECT/out/`.
use crate::progress;
use anyhow::{bail, Context};
use indicatif::ProgressBar;
use planeforge_core::project::{Overrides, Project};
use planeforge_core::propagate::run::Progress;
use planeforge_core::propagate::Method;
use std::path::PathBuf;
use std::sync::Mutex;

#[derive(clap::Args)]
pub struct Args {
    /// Project folder (planeforge.toml, labels/<stem>.json).
    pub project: PathBuf,
    /// claim: pixels claimed by the world plane they lie on (default); classic: the
    /// dissertation's refit-and-clean per key frame.
    #[arg(long, value_parser = parse_method)]
    pub method: Option<Method>,
    /// Frames after each key frame that take its planes [default: 5, or [propagate] ahead].
    #[arg(long, value_name = "N")]
    pub ahead: Option<usize>,
    /// Frames before each key frame that take its planes [default: 4, or [propagate] behind].
    #[arg(long, value_name = "N")]
    pub behind: Option<usize>,
    /// Only these frames: comma-separated stems or image names, and ranges A..B (the frames from
    /// A to B in sequence order), e.g. `000010..000020,000042`. Default: every frame in reach.
    #[arg(long, value_name = "LIST")]
    pub frames: Option<String>,
    /// Output folder [default: PROJECT/out].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Worker threads [default: all cores; more than the machine has are reduced to its cores].
    #[arg(long, value_name = "N")]
    pub jobs: Option<usize>,
    /// Print the summary as one JSON object.
    #[arg(long)]
    pub json: bool,
    /// Override a project setting for this run, e.g. `--set fit.max_depth_m=40` (repeatable; the
    /// keys of planeforge.toml, values in TOML syntax).
    #[arg(long = "set", value_name = "TABLE.KEY=VALUE")]
    pub set: Vec<String>,
}

fn parse_method(s: &str) -> Result<Method, String> {
    s.parse()
}

/// The worker count for `--jobs`: at least 1, at most the machine's cores (more threads than
/// cores only add memory, one frame's maps each).
pub fn clamp_jobs(jobs: usize) -> anyhow::Result<usize> {
    if jobs == 0 {
        bail!("--jobs 0: give at least one worker thread");
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    if jobs > cores {
        eprintln!("note: --jobs {jobs} is more than the {cores} core(s) of this machine; using {cores}");
        return Ok(cores);
    }
    Ok(jobs)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut overrides = Overrides::none();
    if let Some(m) = args.method {
        overrides.set("propagate.method", m.as_str());
    }
    if let Some(a) = args.ahead {
        overrides.set("propagate.ahead", a as i64);
    }
    if let Some(b) = args.behind {
        overrides.set("propagate.behind", b as i64);
    }
    overrides.assign_all(&args.set).context("--set")?;
    if let Some(out) = &args.out {
        overrides.out_dir(out);
    }
    if let Some(j) = args.jobs {
        let jobs = clamp_jobs(j)?;
        rayon::ThreadPoolBuilder::new().num_threads(jobs).build_global().ok();
    }
    let project = Project::open(&args.project, &overrides)
        .with_context(|| format!("opening the project {}", args.project.display()))?;
    let settings = &project.settings;
    let mut notes = project.label_notes.clone();
    if project.keys.is_empty() {
        for n in &notes {
            eprintln!("warning: {n}");
        }
    }
    let targets = match &args.frames {
        Some(list) => Some(project.parse_frames(list).context("--frames")?),
        None => None,
    };
    let metric = project.metric()?.clone();
    let out_dir = project.out().path().to_path_buf();
    let bar: Mutex<Option<ProgressBar>> = Mutex::new(None);
    let on_progress = |p: Progress| {
        let Ok(mut b) = bar.lock() else { return };
        match p {
            Progress::Stage { name, total } => {
                if let Some(old) = b.take() {
                    old.finish_and_clear();
                }
                *b = Some(progress::bar(total as u64, name));
            }
            Progress::Step => {
                if let Some(b) = b.as_ref() {
                    b.inc(1);
                }
            }
        }
    };
    let result = project.propagate(targets.as_deref(), &on_progress);
    if let Ok(mut b) = bar.lock() {
        if let Some(b) = b.take() {
            b.finish_and_clear();
        }
    }
    let report = result.with_context(|| format!("propagating into {}", out_dir.display()))?;
    notes.extend(report.messages.iter().cloned());
    let summary = serde_json::json!({
        "method": settings.propagate.method.as_str(),
        "key_frames": report.key_frames,
        "planes": report.planes,
        "frames_scheduled": report.frames_scheduled,
        "frames_written": report.frames_written,
        "frames_out_of_reach": report.frames_out_of_reach,
        "frames_for_review": report.frames_for_review,
        "metres_per_unit": metric.metres_per_unit,
        "scale_source": metric.source,
        "out": out_dir,
        "messages": notes.iter().map(|m| m.to_string()).collect::<Vec<_>>(),
    });
    if args.json {
        println!("{summary}");
    } else {
        for n in &project.scale_notes {
            println!("{n}");
        }
        for n in &notes {
            eprintln!("warning: {n}");
        }
        println!(
            "{} key frame(s), {} plane(s); {} of {} frame(s) written to {} ({} for review{})",
            report.key_frames,
            report.planes,
            report.frames_written,
            report.frames_scheduled,
            out_dir.display(),
            report.frames_for_review,
            if report.frames_out_of_reach > 0 {
                format!(", {} out of reach of every key frame", report.frames_out_of_reach)
            } else {
                String::new()
            }
        );
    }
    Ok(())
}
