//! `planeforge batch`: many sequences from one manifest, on this machine or on a Slurm cluster.
use crate::progress;
use anyhow::{bail, Context};
use indicatif::ProgressBar;
use planeforge_batch::manifest::Source;
use planeforge_batch::pool::{self, Counts};
use planeforge_batch::slurm::{self, SlurmOptions};
use planeforge_batch::state::{Status, TaskState};
use planeforge_batch::{merge, process, status, task, Check, Manifest};
use std::path::{Path, PathBuf};

const MANIFEST_HELP: &str = "\
The manifest (batch.toml), paths relative to its folder:
  stages = [\"propagate\", \"export\"]      any of sfm, mvs, init, propagate, preview, export
  [settings]                              over every project's planeforge.toml, e.g.
  fit.max_depth_m = 40
  [export]                                the merged export: format, out, and export's options
  format = \"planerecover\"                 (size, fit, depth, test_every, test_fraction, seed,
  out = \"export\"                          split_frames, skip_missing, skip_review, ...)
  [[sequence]]
  name = \"street-a\"
  project = \"a\"                           or images = \"imgs\" with camera_params = \"fx,fy,cx,cy\",
                                          or workspace = \"ws\" (a COLMAP undistorted workspace)
  [sequence.settings]                     this sequence's own settings
  propagate.method = \"classic\"

State lives in batch/ beside the manifest: per task state.json and task.log, sfm's workspace and
init's project for images and workspace entries. A re-run redoes only what failed or changed.";

#[derive(clap::Args)]
#[command(after_help = MANIFEST_HELP)]
pub struct Args {
    #[command(subcommand)]
    pub command: Sub,
}

#[derive(clap::Subcommand)]
pub enum Sub {
    /// Run every sequence on this machine, N at a time, then the merged export.
    Run(RunArgs),
    /// Submit to Slurm: a job array with one task per sequence and a merge job after it.
    Submit(SubmitArgs),
    /// Every task and the merge, from the batch folder (and from Slurm when submitted there).
    Status(StatusArgs),
    /// Check the manifest and show what each sequence runs; starts nothing.
    Check(CheckArgs),
    /// Run one sequence's stages (what each Slurm array task runs).
    Task(TaskArgs),
    /// Export every finished sequence into the merged export (what the Slurm merge job runs).
    Merge(MergeArgs),
}

#[derive(clap::Args)]
pub struct RunArgs {
    /// The manifest (batch.toml).
    pub manifest: PathBuf,
    /// Tasks at once; each task's stages share the cores equally.
    #[arg(long, short, default_value_t = 1, value_name = "N")]
    pub jobs: usize,
    /// Print the outcome as one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args)]
pub struct SubmitArgs {
    /// The manifest (batch.toml).
    pub manifest: PathBuf,
    /// Submit with sbatch (the one scheduler supported).
    #[arg(long, required = true)]
    pub slurm: bool,
    /// Slurm partition.
    #[arg(long, value_name = "P")]
    pub partition: Option<String>,
    /// Time limit of each task and of the merge (Slurm's format, e.g. 02:00:00).
    #[arg(long, value_name = "T")]
    pub time: Option<String>,
    /// CPUs of each task (its stages use that many threads).
    #[arg(long, value_name = "C")]
    pub cpus_per_task: Option<u32>,
    /// Memory of each task (Slurm's format, e.g. 16G).
    #[arg(long, value_name = "M")]
    pub mem: Option<String>,
    /// Generic resources of each array task, e.g. gpu:1 for mvs (the merge asks for none).
    #[arg(long, value_name = "G")]
    pub gres: Option<String>,
    /// At most K array tasks at once [default: all].
    #[arg(long, value_name = "K")]
    pub max_parallel: Option<usize>,
    /// The planeforge program the jobs run [default: this one]; the compute nodes must reach it
    /// at this path.
    #[arg(long, value_name = "PATH")]
    pub planeforge: Option<PathBuf>,
    /// Print the scripts instead of writing and submitting them.
    #[arg(long)]
    pub dry_run: bool,
    /// Print the job ids as one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args)]
pub struct StatusArgs {
    /// The manifest (batch.toml).
    pub manifest: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args)]
pub struct CheckArgs {
    /// The manifest (batch.toml).
    pub manifest: PathBuf,
}

#[derive(clap::Args)]
pub struct TaskArgs {
    /// The manifest (batch.toml).
    pub manifest: PathBuf,
    /// The sequence's position in the manifest, from 0 (Slurm's $SLURM_ARRAY_TASK_ID).
    #[arg(long, value_name = "I")]
    pub index: usize,
}

#[derive(clap::Args)]
pub struct MergeArgs {
    /// The manifest (batch.toml).
    pub manifest: PathBuf,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Sub::Run(a) => run_local(a),
        Sub::Submit(a) => submit(a),
        Sub::Status(a) => show_status(a),
        Sub::Check(a) => check(a),
        Sub::Task(a) => run_task(a),
        Sub::Merge(a) => run_merge(a),
    }
}

fn load(path: &Path, check: Check) -> anyhow::Result<Manifest> {
    Ok(Manifest::load(path, check)?)
}

/// A path as the user knows it: relative to the current folder when inside it.
fn shown(p: &Path) -> String {
    let cwd = std::env::current_dir().ok().and_then(|d| d.canonicalize().ok());
    match cwd.as_deref().and_then(|c| p.strip_prefix(c).ok()) {
        Some(rel) if !rel.as_os_str().is_empty() => rel.display().to_string(),
        _ => p.display().to_string(),
    }
}

/// The overall bar of `batch run`: tasks done / failed / running.
struct Bar {
    bar: ProgressBar,
}

impl pool::Progress for Bar {
    fn update(&self, c: &Counts) {
        self.bar.set_length(c.total as u64);
        self.bar.set_position((c.done + c.failed) as u64);
        self.bar.set_message(format!("{} done, {} failed, {} running", c.done, c.failed, c.running));
    }
    fn merging(&self) {
        self.bar.set_message("merging the export");
    }
    fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

fn print_failure(st: &TaskState) {
    let what = st.error.as_deref().unwrap_or("failed");
    eprintln!("failed: {} ({what}); last lines of {}:", st.name, shown(&st.log));
    for l in process::last_lines(&st.log, 10) {
        eprintln!("  | {l}");
    }
}

fn run_local(a: RunArgs) -> anyhow::Result<()> {
    if a.jobs == 0 {
        bail!("--jobs must be at least 1");
    }
    let manifest = load(&a.manifest, Check::All)?;
    let exe = process::current_exe()?;
    let bar = Bar { bar: progress::bar(manifest.sequences.len() as u64, "batch") };
    let report = pool::run(&manifest, a.jobs, &exe, &bar)?;
    let failed = report.failed();
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "ok": report.ok(),
                "tasks": report.tasks,
                "merge": report.merge,
                "merge_error": report.merge_error,
            }))?
        );
    } else {
        let up_to_date = report.tasks.iter().filter(|t| t.status == Status::Done && !t.ran_anything()).count();
        let labels = report.tasks.iter().filter(|t| t.status == Status::Done && t.needs_labels).count();
        println!(
            "{} sequence(s): {} done ({up_to_date} up to date, {labels} waiting for labels), {} failed",
            report.tasks.len(),
            report.tasks.len() - failed.len(),
            failed.len()
        );
        for t in &report.tasks {
            for r in t
                .stages
                .iter()
                .filter(|r| r.note.is_some() && r.status == planeforge_batch::state::StageStatus::Skipped)
            {
                if manifest.sequences.get(t.index).is_some_and(|s| s.has(r.stage)) {
                    println!("  {}: {} skipped: {}", t.name, r.stage, r.note.as_deref().unwrap_or(""));
                }
            }
        }
        print_merge(report.merge.as_ref(), report.merge_error.as_deref());
    }
    for t in &failed {
        print_failure(t);
    }
    if !failed.is_empty() {
        let names: Vec<&str> = failed.iter().map(|t| t.name.as_str()).collect();
        bail!("{} of {} sequence(s) failed: {}", failed.len(), report.tasks.len(), names.join(", "));
    }
    if report.merge_failed() {
        bail!("the merged export failed");
    }
    Ok(())
}

fn print_merge(m: Option<&planeforge_batch::state::MergeState>, error: Option<&str>) {
    if let Some(e) = error {
        eprintln!("merge: could not start: {e}");
        return;
    }
    let Some(m) = m else { return };
    let seqs: Vec<String> = m.sequences.iter().map(|s| format!("{} {}", s.folder, s.name)).collect();
    match m.status {
        Status::Done => println!(
            "merged export {}: {} sequence(s) ({}){}",
            shown(&m.out),
            m.sequences.len(),
            seqs.join(", "),
            if m.ran { "" } else { ", up to date" }
        ),
        _ => eprintln!("merge failed: {}; see {}", m.error.as_deref().unwrap_or("unknown cause"), shown(&m.log)),
    }
    for l in &m.left_out {
        println!("  left out of the export: {}: {}", l.name, l.reason);
    }
}

fn submit(a: SubmitArgs) -> anyhow::Result<()> {
    let manifest = load(&a.manifest, Check::All)?;
    let exe = match &a.planeforge {
        Some(p) => std::fs::canonicalize(p).with_context(|| format!("--planeforge {}", p.display()))?,
        None => process::current_exe()?,
    };
    let opts = SlurmOptions {
        partition: a.partition,
        time: a.time,
        cpus_per_task: a.cpus_per_task,
        mem: a.mem,
        gres: a.gres,
        max_parallel: a.max_parallel,
        exe,
    };
    slurm::check_options(&opts)?;
    if a.dry_run {
        let s = slurm::scripts(&manifest, &opts, None);
        let dir = manifest.layout.slurm_dir();
        println!("# {} (sbatch --parsable {0})", shown(&dir.join("task.sbatch")));
        print!("{}", s.task);
        if let Some(m) = s.merge {
            println!(
                "\n# {} (submitted next, with {} replaced by the array's job id)",
                shown(&dir.join("merge.sbatch")),
                slurm::ARRAY_JOB_PLACEHOLDER
            );
            print!("{m}");
        }
        return Ok(());
    }
    let sub = slurm::submit(&manifest, &opts)?;
    if a.json {
        println!("{}", serde_json::to_string(&sub)?);
        return Ok(());
    }
    println!("array job  {} ({} task(s), one per sequence)", sub.array_job, sub.tasks);
    if let Some(m) = &sub.merge_job {
        println!("merge job  {m} (runs once every array task has succeeded)");
    }
    println!("follow     planeforge batch status {}", shown(&manifest.path));
    Ok(())
}

fn show_status(a: StatusArgs) -> anyhow::Result<()> {
    let manifest = load(&a.manifest, Check::FileOnly)?;
    let r = status::status(&manifest)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    let t = &r.tally;
    println!(
        "{}: {} sequence(s): {} done, {} failed, {} running, {} waiting",
        shown(&r.manifest),
        t.total,
        t.done,
        t.failed,
        t.running,
        t.waiting
    );
    if let Some(s) = &r.slurm {
        println!(
            "slurm: array job {}{}, submitted {}; from {}{}",
            s.array_job,
            s.merge_job.as_deref().map(|m| format!(", merge job {m}")).unwrap_or_default(),
            s.submitted,
            s.source,
            s.note.as_deref().map(|n| format!(" ({n})")).unwrap_or_default()
        );
    }
    let width = r.tasks.iter().map(|t| t.name.len()).max().unwrap_or(4);
    for task in &r.tasks {
        let secs = task.seconds.filter(|_| !task.stale).map(|s| format!(" {s} s")).unwrap_or_default();
        let job = task.slurm.as_ref().map(|j| format!(" [{} {}]", j.id, j.state)).unwrap_or_default();
        let stages = if task.stale { "" } else { task.stages.as_str() };
        println!("{:>3} {:<width$}  {:<14} {stages}{secs}{job}", task.index, task.name, task.state);
        if let Some(e) = &task.error {
            println!("      {e}; log {}", shown(&task.log));
        }
        for l in &task.last_lines {
            println!("      | {l}");
        }
    }
    if let Some(m) = &r.merge {
        let job = m.slurm.as_ref().map(|j| format!(" [{} {}]", j.id, j.state)).unwrap_or_default();
        let detail = match m.record.as_ref().filter(|_| !m.stale) {
            Some(rec) if rec.status == Status::Done => format!(
                ": {} ({})",
                shown(&m.out),
                rec.sequences.iter().map(|s| format!("{} {}", s.folder, s.name)).collect::<Vec<_>>().join(", ")
            ),
            Some(rec) => rec.error.as_deref().map(|e| format!(": {e}")).unwrap_or_default(),
            None => String::new(),
        };
        println!("merge  {}{detail}{job}", m.state);
    }
    Ok(())
}

fn check(a: CheckArgs) -> anyhow::Result<()> {
    let manifest = load(&a.manifest, Check::All)?;
    println!(
        "{}: {} sequence(s), batch folder {}",
        shown(&manifest.path),
        manifest.sequences.len(),
        shown(manifest.layout.root())
    );
    for s in &manifest.sequences {
        let from = match &s.source {
            Source::Images { dir, .. } => format!("images {}", shown(dir)),
            Source::Workspace(w) => format!("workspace {}", shown(w)),
            Source::Project => "project".into(),
        };
        let stages: Vec<&str> = s.stages.iter().map(|st| st.name()).collect();
        println!("{:>3} {}: {from} → project {}; {}", s.index, s.name, shown(&s.project), stages.join(", "));
        if !s.settings.is_empty() {
            println!("      settings: {}", s.set_args().chunks(2).map(|c| c[1].clone()).collect::<Vec<_>>().join(", "));
        }
    }
    if let Some(e) = &manifest.export {
        let flags = if e.flags.is_empty() { String::new() } else { format!(" ({})", e.flags.join(" ")) };
        println!("export: {} into {}{flags}", e.format.name(), shown(&e.out));
    }
    Ok(())
}

fn run_task(a: TaskArgs) -> anyhow::Result<()> {
    let manifest = load(&a.manifest, Check::Entry(a.index))?;
    let exe = process::current_exe()?;
    let st = task::run(&manifest, a.index, &exe)?;
    if st.status == Status::Done {
        let how = if st.needs_labels {
            "done; waiting for key-frame labels"
        } else if st.ran_anything() {
            "done"
        } else {
            "done; everything was up to date"
        };
        println!("{}: {how} (log {})", st.name, shown(&st.log));
        return Ok(());
    }
    bail!("{}: {}; see {}", st.name, st.error.as_deref().unwrap_or("failed"), shown(&st.log));
}

fn run_merge(a: MergeArgs) -> anyhow::Result<()> {
    let manifest = load(&a.manifest, Check::FileOnly)?;
    let exe = process::current_exe()?;
    let m = merge::run(&manifest, &exe)?;
    print_merge(Some(&m), None);
    if m.status != Status::Done {
        for l in process::last_lines(&m.log, 10) {
            eprintln!("  | {l}");
        }
        bail!("the merged export failed");
    }
    Ok(())
}
