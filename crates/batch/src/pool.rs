//! `batch run`: the tasks on this machine, N at a time, each a child process of the same program
//! (`planeforge batch task MANIFEST --index I`) so that a crash or an out-of-memory kill in one
//! cannot take the others; then the merge.
use crate::error::{Error, Result};
use crate::manifest::Manifest;
use crate::process::{self, Lock};
use crate::state::{self, MergeState, Status, TaskState, STATE_VERSION};
use std::path::Path;
use std::process::{Command, ExitStatus, Stdio};
use std::sync::mpsc;

/// Tasks by state, for a progress bar.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    pub total: usize,
    pub done: usize,
    pub failed: usize,
    pub running: usize,
}

/// Progress of a run (the CLI draws a bar).
pub trait Progress {
    fn update(&self, _counts: &Counts) {}
    /// The tasks are over; the merge starts.
    fn merging(&self) {}
    fn finish(&self) {}
}

pub struct NoProgress;
impl Progress for NoProgress {}

pub struct RunReport {
    /// Every task's final record, in manifest order.
    pub tasks: Vec<TaskState>,
    pub merge: Option<MergeState>,
    /// Why the merge could not start, when it could not.
    pub merge_error: Option<String>,
}

impl RunReport {
    pub fn failed(&self) -> Vec<&TaskState> {
        self.tasks.iter().filter(|t| t.status != Status::Done).collect()
    }
    pub fn merge_failed(&self) -> bool {
        self.merge_error.is_some() || self.merge.as_ref().is_some_and(|m| m.status != Status::Done)
    }
    /// Every task done and the merge (if any) done.
    pub fn ok(&self) -> bool {
        self.failed().is_empty() && !self.merge_failed()
    }
}

/// Runs every task of `manifest`, `jobs` at a time, with `exe` as the `planeforge` program,
/// then the merge when the manifest has one.
pub fn run(manifest: &Manifest, jobs: usize, exe: &Path, progress: &dyn Progress) -> Result<RunReport> {
    let jobs = jobs.max(1);
    let Some(_lock) = Lock::try_acquire(&manifest.layout.run_lock())? else {
        return Err(Error::Invalid(format!(
            "another `planeforge batch run` is working on {} (it holds {})",
            manifest.path.display(),
            manifest.layout.run_lock().display()
        )));
    };
    let threads = process::threads_per_task(jobs);
    let n = manifest.sequences.len();
    let mut counts = Counts { total: n, ..Counts::default() };
    let mut finals: Vec<Option<TaskState>> = vec![None; n];
    let (tx, rx) = mpsc::channel::<(usize, u32, std::io::Result<ExitStatus>)>();
    let mut next = 0;
    progress.update(&counts);
    while next < n || counts.running > 0 {
        while counts.running < jobs && next < n {
            let i = next;
            next += 1;
            match spawn(manifest, i, exe, threads) {
                Ok(mut child) => {
                    let pid = child.id();
                    let tx = tx.clone();
                    std::thread::spawn(move || {
                        let status = child.wait();
                        let _ = tx.send((i, pid, status));
                    });
                    counts.running += 1;
                }
                Err(e) => {
                    finals[i] = Some(record_crash(manifest, i, None, &format!("could not start: {e}"))?);
                    counts.failed += 1;
                }
            }
            progress.update(&counts);
        }
        if counts.running == 0 {
            continue;
        }
        let (i, pid, status) = rx.recv().map_err(|_| Error::Invalid("lost track of the running tasks".into()))?;
        counts.running -= 1;
        let st = settle(manifest, i, pid, status)?;
        if st.status == Status::Done {
            counts.done += 1;
        } else {
            counts.failed += 1;
        }
        finals[i] = Some(st);
        progress.update(&counts);
    }
    let tasks: Vec<TaskState> = finals.into_iter().flatten().collect();

    let (mut merge, mut merge_error) = (None, None);
    if manifest.merges() {
        progress.merging();
        match crate::merge::run(manifest, exe) {
            Ok(m) => merge = Some(m),
            Err(e) => merge_error = Some(e.to_string()),
        }
    }
    progress.finish();
    Ok(RunReport { tasks, merge, merge_error })
}

fn spawn(manifest: &Manifest, i: usize, exe: &Path, threads: usize) -> Result<std::process::Child> {
    let log_path = manifest.layout.task(&manifest.sequences[i].name).log();
    // The task writes its log itself; what it prints on dying (a panic, an allocation failure)
    // is appended there too. Its summary line on standard output is for a terminal or Slurm.
    let log = process::open_log(&log_path)?;
    Command::new(exe)
        .args(["batch", "task"])
        .arg(&manifest.path)
        .args(["--index", &i.to_string()])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(log)
        // Each task's stages share the cores with the other tasks running beside it.
        .env("RAYON_NUM_THREADS", threads.to_string())
        .spawn()
        .map_err(|e| Error::Program { program: exe.display().to_string(), msg: format!("cannot start: {e}") })
}

/// The task's record once its process ended; a process that died before writing one (killed,
/// out of memory, refused to start) gets a failed record saying how it ended.
fn settle(manifest: &Manifest, i: usize, pid: u32, status: std::io::Result<ExitStatus>) -> Result<TaskState> {
    let path = manifest.layout.task(&manifest.sequences[i].name).state();
    let st = TaskState::read(&path).unwrap_or(None);
    let how = match &status {
        Ok(s) => process::describe(*s),
        Err(e) => format!("could not be waited for: {e}"),
    };
    match st {
        Some(st) if st.pid == pid && st.status != Status::Running => Ok(st),
        Some(st) if st.pid == pid => {
            record_crash(manifest, i, Some(st), &format!("the task process ended ({how}) before finishing"))
        }
        _ => record_crash(manifest, i, None, &format!("the task process ended ({how}) before it started its stages")),
    }
}

fn record_crash(manifest: &Manifest, i: usize, st: Option<TaskState>, msg: &str) -> Result<TaskState> {
    let seq = &manifest.sequences[i];
    let dir = manifest.layout.task(&seq.name);
    let mut st = st.unwrap_or_else(|| {
        // Keep the stage records of the last run: they still say what is up to date.
        let stages = TaskState::read(&dir.state()).ok().flatten().map(|s| s.stages).unwrap_or_default();
        TaskState {
            planeforge_batch: STATE_VERSION,
            name: seq.name.clone(),
            index: i,
            status: Status::Failed,
            started: state::now(),
            finished: None,
            host: state::host_name(),
            pid: 0,
            slurm_job: None,
            exit_code: None,
            failed_stage: None,
            error: None,
            log: dir.log(),
            project: seq.project.clone(),
            needs_labels: false,
            stages,
        }
    });
    st.status = Status::Failed;
    st.finished = Some(state::now());
    st.exit_code = Some(1);
    st.error = Some(msg.to_string());
    if let Ok(mut log) = process::open_log(&dir.log()) {
        let _ = process::log_line(&mut log, &dir.log(), &format!("==== {} {msg}", state::utc(state::now())));
    }
    st.write(&dir.state())?;
    Ok(st)
}
