//! Slurm: a job array with one task per sequence (`--array=0-(N-1)%K`, each running `planeforge
//! batch task MANIFEST --index $SLURM_ARRAY_TASK_ID`) and a merge job that waits for the whole
//! array (`--dependency=afterok:<array job>`); and what Slurm says of them afterwards, from
//! `sacct` where the cluster keeps accounting, otherwise from `squeue` (live jobs) and the job
//! completion log (`jobcomp/filetxt`, finished jobs).
use crate::error::{Error, Result};
use crate::manifest::Manifest;
use crate::process::{shell_quote, Lock};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// `sbatch` options of a submission.
#[derive(Clone, Debug, Default)]
pub struct SlurmOptions {
    pub partition: Option<String>,
    pub time: Option<String>,
    pub cpus_per_task: Option<u32>,
    pub mem: Option<String>,
    /// Generic resources of the array tasks (`gpu:1` for mvs); the merge asks for none.
    pub gres: Option<String>,
    /// At most this many array tasks at once (`%K`).
    pub max_parallel: Option<usize>,
    /// The `planeforge` program the jobs run (this one, by default; it must be reachable from
    /// the compute nodes at the same path).
    pub exe: PathBuf,
}

/// The placeholder of the array's job id in a merge script shown before submission.
pub const ARRAY_JOB_PLACEHOLDER: &str = "ARRAY_JOB_ID";

/// What `batch submit` wrote and what Slurm answered: `batch/slurm/submitted.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Submission {
    pub array_job: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub merge_job: Option<String>,
    pub tasks: usize,
    /// Sequence names in array-index order.
    pub names: Vec<String>,
    pub submitted: u64,
    pub task_script: PathBuf,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub merge_script: Option<PathBuf>,
}

pub struct Scripts {
    pub task: String,
    pub merge: Option<String>,
}

fn sbatch_lines(opts: &SlurmOptions, with_gres: bool) -> Vec<String> {
    let mut lines = Vec::new();
    if let Some(p) = &opts.partition {
        lines.push(format!("#SBATCH --partition={p}"));
    }
    if let Some(t) = &opts.time {
        lines.push(format!("#SBATCH --time={t}"));
    }
    if let Some(c) = opts.cpus_per_task {
        lines.push(format!("#SBATCH --cpus-per-task={c}"));
    }
    if let Some(m) = &opts.mem {
        lines.push(format!("#SBATCH --mem={m}"));
    }
    if with_gres {
        if let Some(g) = &opts.gres {
            lines.push(format!("#SBATCH --gres={g}"));
        }
    }
    lines
}

/// Checks option values before anything is written: `#SBATCH` lines end at a line break, and
/// Slurm reads words up to white space.
pub fn check_options(opts: &SlurmOptions) -> Result<()> {
    for (flag, v) in
        [("--partition", &opts.partition), ("--time", &opts.time), ("--mem", &opts.mem), ("--gres", &opts.gres)]
    {
        if let Some(v) = v {
            if v.is_empty() || v.chars().any(|c| c.is_whitespace() || c.is_control()) {
                return Err(Error::Invalid(format!("{flag} {v:?}: a value without spaces or line breaks")));
            }
        }
    }
    if opts.cpus_per_task == Some(0) || opts.max_parallel == Some(0) {
        return Err(Error::Invalid("--cpus-per-task and --max-parallel must be at least 1".into()));
    }
    Ok(())
}

/// The two scripts; `array_job` is the array's id once known (the placeholder before).
pub fn scripts(manifest: &Manifest, opts: &SlurmOptions, array_job: Option<&str>) -> Scripts {
    let n = manifest.sequences.len();
    let slurm = manifest.layout.slurm_dir();
    let stem = manifest.path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "batch".into());
    let name: String =
        stem.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect();
    let exe = shell_quote(&opts.exe.display().to_string());
    let man = shell_quote(&manifest.path.display().to_string());
    let k = opts.max_parallel.unwrap_or(n).clamp(1, n.max(1));

    let mut task = vec![
        "#!/bin/bash".to_string(),
        format!("#SBATCH --job-name=planeforge-{name}"),
        format!("#SBATCH --array=0-{}%{k}", n.saturating_sub(1)),
        format!("#SBATCH --output={}", slurm.join("task-%A_%a.out").display()),
    ];
    task.extend(sbatch_lines(opts, true));
    task.extend([
        format!("# One task per sequence of {} (written by `planeforge batch submit`).", manifest.path.display()),
        "# A task whose inputs and outputs are unchanged since its last run finishes at once.".into(),
        "export RAYON_NUM_THREADS=\"${SLURM_CPUS_PER_TASK:-1}\"".into(),
        format!("exec {exe} batch task {man} --index \"$SLURM_ARRAY_TASK_ID\""),
    ]);

    let merge = manifest.merges().then(|| {
        let mut m = vec![
            "#!/bin/bash".to_string(),
            format!("#SBATCH --job-name=planeforge-{name}-merge"),
            format!("#SBATCH --dependency=afterok:{}", array_job.unwrap_or(ARRAY_JOB_PLACEHOLDER)),
            // A failed task makes the dependency impossible: the merge is cancelled instead
            // of waiting forever; `batch submit` again after fixing resubmits both.
            "#SBATCH --kill-on-invalid-dep=yes".into(),
            format!("#SBATCH --output={}", slurm.join("merge-%j.out").display()),
        ];
        m.extend(sbatch_lines(opts, false));
        m.extend([
            format!("# The merged export of {} (written by `planeforge batch submit`).", manifest.path.display()),
            "export RAYON_NUM_THREADS=\"${SLURM_CPUS_PER_TASK:-1}\"".into(),
            format!("exec {exe} batch merge {man}"),
        ]);
        m.join("\n") + "\n"
    });
    Scripts { task: task.join("\n") + "\n", merge }
}

fn submission_path(manifest: &Manifest) -> PathBuf {
    manifest.layout.slurm_dir().join("submitted.json")
}

fn write_submission(path: &Path, sub: &Submission) -> Result<()> {
    Ok(planeforge_core::atomic::write_json(path, sub)?)
}

pub fn read_submission(manifest: &Manifest) -> Result<Option<Submission>> {
    let path = submission_path(manifest);
    match std::fs::read(&path) {
        Ok(b) => serde_json::from_slice(&b)
            .map(Some)
            .map_err(|e| Error::Format { path, msg: format!("line {} column {}: {e}", e.line(), e.column()) }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(Error::io(path, e)),
    }
}

/// Runs a Slurm command; its standard output, or an error with its message.
fn slurm_command(program: &str, args: &[String]) -> Result<String> {
    let out = Command::new(program).args(args).stdin(Stdio::null()).output().map_err(|e| Error::Program {
        program: program.into(),
        msg: if e.kind() == std::io::ErrorKind::NotFound {
            "not found: is this a Slurm login node? (Debian: apt-get install slurm-client)".into()
        } else {
            e.to_string()
        },
    })?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr).trim().to_string();
        return Err(Error::Program {
            program: program.into(),
            msg: format!(
                "{} ({})",
                if err.is_empty() { "failed".into() } else { err },
                crate::process::describe(out.status)
            ),
        });
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// `sbatch --parsable` prints `<id>` or `<id>;<cluster>`.
fn parse_job_id(out: &str) -> Option<String> {
    let id = out.trim().split(';').next()?.trim();
    (!id.is_empty() && id.chars().all(|c| c.is_ascii_digit())).then(|| id.to_string())
}

/// Writes the scripts, submits the array and then the merge; returns what was submitted.
pub fn submit(manifest: &Manifest, opts: &SlurmOptions) -> Result<Submission> {
    check_options(opts)?;
    if Lock::is_held(&manifest.layout.run_lock()) {
        return Err(Error::Invalid(format!(
            "a local `planeforge batch run` is working on {}; wait for it before submitting",
            manifest.path.display()
        )));
    }
    if let Some(prev) = read_submission(manifest)? {
        let live = live_jobs(&prev)?;
        if !live.is_empty() {
            return Err(Error::Invalid(format!(
                "jobs of the last submission are still queued or running ({}); wait for them or cancel them with `scancel {}`",
                live.join(", "),
                [Some(prev.array_job.clone()), prev.merge_job.clone()].into_iter().flatten().collect::<Vec<_>>().join(" ")
            )));
        }
    }
    let dir = manifest.layout.slurm_dir();
    std::fs::create_dir_all(&dir).map_err(|e| Error::io(&dir, e))?;
    let written = scripts(manifest, opts, None);
    // Before sbatch: every record a task of this submission writes is at least this late.
    let submitted = crate::state::now();
    let task_script = dir.join("task.sbatch");
    planeforge_core::atomic::write_atomic(&task_script, written.task.as_bytes())?;
    let array_job = parse_job_id(&slurm_command("sbatch", &["--parsable".into(), task_script.display().to_string()])?)
        .ok_or_else(|| Error::Program { program: "sbatch".into(), msg: "answered without a job id".into() })?;
    let mut sub = Submission {
        array_job: array_job.clone(),
        merge_job: None,
        tasks: manifest.sequences.len(),
        names: manifest.sequences.iter().map(|s| s.name.clone()).collect(),
        submitted,
        task_script,
        merge_script: None,
    };
    // Recorded before the merge is submitted, so that a failure there still leaves the array
    // visible to `batch status`.
    write_submission(&submission_path(manifest), &sub)?;
    if let Some(merge) = scripts(manifest, opts, Some(&array_job)).merge {
        let merge_script = dir.join("merge.sbatch");
        planeforge_core::atomic::write_atomic(&merge_script, merge.as_bytes())?;
        let merge_job =
            parse_job_id(&slurm_command("sbatch", &["--parsable".into(), merge_script.display().to_string()])?)
                .ok_or_else(|| Error::Program { program: "sbatch".into(), msg: "answered without a job id".into() })?;
        sub.merge_job = Some(merge_job);
        sub.merge_script = Some(merge_script);
        write_submission(&submission_path(manifest), &sub)?;
    }
    Ok(sub)
}

/// What Slurm says of one job or array task.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct JobState {
    /// `<array job>_<index>`, or the job id.
    pub id: String,
    /// Slurm's state: PENDING, RUNNING, COMPLETED, FAILED, TIMEOUT, OUT_OF_MEMORY, CANCELLED, …
    pub state: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub exit_code: Option<String>,
}

/// Slurm's view of a submission: per job, and which commands answered.
#[derive(Clone, Debug, Serialize)]
pub struct SlurmView {
    pub jobs: Vec<JobState>,
    /// "sacct", or "squeue + job completion log" / "squeue" when accounting is off.
    pub source: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

impl SlurmView {
    pub fn job(&self, id: &str) -> Option<&JobState> {
        self.jobs.iter().find(|j| j.id == id)
    }
}

fn ids(sub: &Submission) -> String {
    [Some(sub.array_job.clone()), sub.merge_job.clone()].into_iter().flatten().collect::<Vec<_>>().join(",")
}

/// Jobs of a submission that are still queued or running.
fn live_jobs(sub: &Submission) -> Result<Vec<String>> {
    Ok(squeue(sub)?
        .into_iter()
        .filter(|j| {
            !matches!(
                j.state.as_str(),
                "COMPLETED"
                    | "FAILED"
                    | "CANCELLED"
                    | "TIMEOUT"
                    | "OUT_OF_MEMORY"
                    | "NODE_FAIL"
                    | "PREEMPTED"
                    | "BOOT_FAIL"
                    | "DEADLINE"
            )
        })
        .map(|j| j.id)
        .collect())
}

fn squeue(sub: &Submission) -> Result<Vec<JobState>> {
    let args = ["-h".to_string(), "-r".into(), "-j".into(), ids(sub), "-o".into(), "%i|%T|%r".into()];
    match slurm_command("squeue", &args) {
        Ok(out) => Ok(out
            .lines()
            .filter_map(|l| {
                let mut f = l.trim().split('|');
                let id = f.next()?.trim().to_string();
                let state = f.next()?.trim().to_string();
                let reason = f.next().map(|r| r.trim().to_string()).filter(|r| !r.is_empty() && r != "None");
                (!id.is_empty()).then_some(JobState { id, state, reason, exit_code: None })
            })
            .collect()),
        // Jobs that left the controller's memory are "invalid" to squeue: none is live.
        Err(Error::Program { msg, .. }) if msg.contains("Invalid job id") => Ok(Vec::new()),
        Err(e) => Err(e),
    }
}

fn sacct(sub: &Submission) -> Result<Vec<JobState>> {
    let args =
        ["-n".to_string(), "-P".into(), "-X".into(), "-j".into(), ids(sub), "-o".into(), "JobID,State,ExitCode".into()];
    let out = slurm_command("sacct", &args)?;
    Ok(out
        .lines()
        .filter_map(|l| {
            let mut f = l.trim().split('|');
            let id = f.next()?.trim().to_string();
            // "CANCELLED by 0" → "CANCELLED".
            let state = f.next()?.split_whitespace().next()?.to_string();
            let exit_code = f.next().map(|e| e.trim().to_string());
            (!id.is_empty()).then_some(JobState { id, state, reason: None, exit_code })
        })
        .collect())
}

/// The job completion log, when the cluster writes one as text (`JobCompType=jobcomp/filetxt`).
fn jobcomp_file() -> Option<PathBuf> {
    let out = slurm_command("scontrol", &["show".into(), "config".into()]).ok()?;
    let value = |key: &str| {
        out.lines().find_map(|l| {
            let (k, v) = l.split_once('=')?;
            (k.trim() == key).then(|| v.trim().to_string())
        })
    };
    (value("JobCompType")? == "jobcomp/filetxt").then(|| value("JobCompLoc").map(PathBuf::from)).flatten()
}

/// Finished jobs of `sub` in a `jobcomp/filetxt` log (`Key=Value` words, one job a line).
pub fn parse_jobcomp(text: &str, sub: &Submission) -> Vec<JobState> {
    let mut out: Vec<JobState> = Vec::new();
    for line in text.lines() {
        let field = |key: &str| {
            line.split_whitespace()
                .find_map(|w| w.strip_prefix(key).and_then(|v| v.strip_prefix('=')))
                .map(str::to_string)
        };
        let (Some(job), Some(state)) = (field("JobId"), field("JobState")) else { continue };
        let id = match (field("ArrayJobId"), field("ArrayTaskId")) {
            (Some(a), Some(t)) if a == sub.array_job => format!("{a}_{t}"),
            _ if sub.merge_job.as_deref() == Some(job.as_str()) => job.clone(),
            _ => continue,
        };
        let exit_code = field("ExitCode");
        // A job requeued or run again appears twice; the last line is the latest.
        out.retain(|j| j.id != id);
        out.push(JobState { id, state, reason: None, exit_code });
    }
    out
}

/// What Slurm says of a submission.
pub fn query(sub: &Submission) -> Result<SlurmView> {
    match sacct(sub) {
        Ok(jobs) => Ok(SlurmView { jobs, source: "sacct".into(), note: None }),
        Err(e) => {
            let why = match &e {
                Error::Program { msg, .. } => msg.lines().next().unwrap_or("").to_string(),
                other => other.to_string(),
            };
            let mut jobs = squeue(sub)?;
            let mut source = "squeue".to_string();
            if let Some(path) = jobcomp_file() {
                if let Ok(text) = std::fs::read_to_string(&path) {
                    source = format!("squeue + job completion log {}", path.display());
                    for j in parse_jobcomp(&text, sub) {
                        if !jobs.iter().any(|l| l.id == j.id) {
                            jobs.push(j);
                        }
                    }
                }
            }
            Ok(SlurmView { jobs, source, note: Some(format!("sacct: {why}")) })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::manifest::Check;

    fn manifest(text: &str) -> Manifest {
        Manifest::parse(Path::new("/data/my batch.toml"), text, Check::FileOnly).unwrap()
    }

    const TEXT: &str = "stages = [\"propagate\", \"export\"]\n[export]\nformat = \"planerecover\"\nout = \"e\"\n\
        [[sequence]]\nname = \"a\"\nproject = \"a\"\n[[sequence]]\nname = \"b\"\nproject = \"b\"\n[[sequence]]\nname = \"c\"\nproject = \"c\"\n";

    #[test]
    fn the_array_covers_every_sequence_and_the_merge_waits_for_it() {
        let m = manifest(TEXT);
        let opts = SlurmOptions {
            partition: Some("cpu".into()),
            time: Some("02:00:00".into()),
            cpus_per_task: Some(4),
            mem: Some("8G".into()),
            gres: Some("gpu:1".into()),
            max_parallel: Some(2),
            exe: "/opt/planeforge/bin/planeforge".into(),
        };
        let s = scripts(&m, &opts, None);
        assert!(s.task.starts_with("#!/bin/bash\n"), "{}", s.task);
        for line in [
            "#SBATCH --array=0-2%2",
            "#SBATCH --partition=cpu",
            "#SBATCH --time=02:00:00",
            "#SBATCH --cpus-per-task=4",
            "#SBATCH --mem=8G",
            "#SBATCH --gres=gpu:1",
            "#SBATCH --output=/data/batch/slurm/task-%A_%a.out",
            "exec /opt/planeforge/bin/planeforge batch task '/data/my batch.toml' --index \"$SLURM_ARRAY_TASK_ID\"",
        ] {
            assert!(s.task.lines().any(|l| l == line), "missing {line:?} in\n{}", s.task);
        }
        let merge = s.merge.unwrap();
        assert!(merge.contains("#SBATCH --dependency=afterok:ARRAY_JOB_ID\n"), "{merge}");
        assert!(!merge.contains("--gres"), "the merge needs no GPU:\n{merge}");
        assert!(merge.contains("batch merge '/data/my batch.toml'\n"), "{merge}");
        let merge = scripts(&m, &opts, Some("4711")).merge.unwrap();
        assert!(merge.contains("#SBATCH --dependency=afterok:4711\n"), "{merge}");

        // Without --max-parallel every task may run at once; without export there is no merge.
        let s = scripts(
            &manifest(&TEXT.replace("\"propagate\", \"export\"", "\"propagate\"")),
            &SlurmOptions::default(),
            None,
        );
        assert!(s.task.contains("#SBATCH --array=0-2%3\n"), "{}", s.task);
        assert!(s.merge.is_none());
    }

    #[test]
    fn options_that_would_break_a_script_are_refused() {
        let bad = SlurmOptions { partition: Some("a\n#SBATCH --x".into()), ..SlurmOptions::default() };
        assert!(check_options(&bad).is_err());
        assert!(check_options(&SlurmOptions { max_parallel: Some(0), ..SlurmOptions::default() }).is_err());
        assert!(check_options(&SlurmOptions::default()).is_ok());
    }

    #[test]
    fn job_ids_and_completion_logs_parse() {
        assert_eq!(parse_job_id("1234\n").as_deref(), Some("1234"));
        assert_eq!(parse_job_id("1234;cluster\n").as_deref(), Some("1234"));
        assert_eq!(parse_job_id("Submitted batch job 1\n"), None);
        let sub = Submission {
            array_job: "7".into(),
            merge_job: Some("8".into()),
            tasks: 2,
            names: vec!["a".into(), "b".into()],
            submitted: 0,
            task_script: "t".into(),
            merge_script: None,
        };
        let log = "JobId=9 UserId=root(0) JobState=COMPLETED ArrayJobId=7 ArrayTaskId=1 ExitCode=0:0\n\
                   JobId=7 UserId=root(0) JobState=FAILED ArrayJobId=7 ArrayTaskId=0 ExitCode=1:0\n\
                   JobId=3 UserId=root(0) JobState=COMPLETED ArrayJobId=2 ArrayTaskId=0 ExitCode=0:0\n\
                   JobId=8 UserId=root(0) Name=x JobState=CANCELLED ExitCode=0:0\n";
        let jobs = parse_jobcomp(log, &sub);
        let got: Vec<(&str, &str)> = jobs.iter().map(|j| (j.id.as_str(), j.state.as_str())).collect();
        assert_eq!(got, vec![("7_1", "COMPLETED"), ("7_0", "FAILED"), ("8", "CANCELLED")]);
        assert_eq!(jobs[1].exit_code.as_deref(), Some("1:0"));
    }
}
