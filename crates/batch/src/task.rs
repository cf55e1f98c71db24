//! One task: one sequence's stages, each as its own `planeforge` child process with its output
//! appended to the task's log, skipped when its fingerprints match the last run's.
use crate::error::{Error, Result};
use crate::manifest::{Manifest, Stage};
use crate::process::{self, Lock};
use crate::stages::{self, Plan};
use crate::state::{self, StageRecord, StageStatus, Status, TaskState, STATE_VERSION};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Instant;

/// Runs task `index` of `manifest` with `exe` as the `planeforge` program of its stages; returns
/// its final record (status done or failed). An error means the task could not even start.
pub fn run(manifest: &Manifest, index: usize, exe: &Path) -> Result<TaskState> {
    let seq = manifest
        .sequences
        .get(index)
        .ok_or_else(|| Error::Invalid(format!("{}: no sequence at index {index}", manifest.path.display())))?;
    let dir = manifest.layout.task(&seq.name);
    let Some(_lock) = Lock::try_acquire(&dir.lock())? else {
        return Err(Error::Invalid(format!(
            "sequence {:?} is being run by another process already (see {})",
            seq.name,
            dir.state().display()
        )));
    };
    let log_path = dir.log();
    let mut log = process::open_log(&log_path)?;
    let prev = match TaskState::read(&dir.state()) {
        Ok(p) => p,
        Err(e) => {
            process::log_line(
                &mut log,
                &log_path,
                &format!("note: the last run's record is unreadable ({e}); every stage runs"),
            )?;
            None
        }
    };
    let mut st = TaskState {
        planeforge_batch: STATE_VERSION,
        name: seq.name.clone(),
        index,
        status: Status::Running,
        started: state::now(),
        finished: None,
        host: state::host_name(),
        pid: std::process::id(),
        slurm_job: state::slurm_job(),
        exit_code: None,
        failed_stage: None,
        error: None,
        log: log_path.clone(),
        project: seq.project.clone(),
        needs_labels: false,
        // Stages not listed this time keep their records (a later run may list them again).
        stages: prev.as_ref().map(|p| p.stages.clone()).unwrap_or_default(),
    };
    st.write(&dir.state())?;
    let job = st.slurm_job.as_deref().map(|j| format!(", Slurm job {j}")).unwrap_or_default();
    process::log_line(
        &mut log,
        &log_path,
        &format!(
            "\n==== {} task {} (index {index}) on {}, pid {}{job}; stages: {}",
            state::utc(st.started),
            seq.name,
            st.host,
            st.pid,
            seq.stages.iter().map(|s| s.name()).collect::<Vec<_>>().join(", ")
        ),
    )?;

    let total = seq.stages.len();
    for (k, &stage) in seq.stages.iter().enumerate() {
        let step = format!("[{}/{total}] {stage}", k + 1);
        let prev_record = prev.as_ref().and_then(|p| p.stage(stage));
        let record = match stages::plan(manifest, seq, stage, prev_record) {
            Plan::Skip { note, needs_labels } => {
                st.needs_labels |= needs_labels;
                process::log_line(&mut log, &log_path, &format!("---- {step}: skipped: {note}"))?;
                StageRecord::skipped(stage, note)
            }
            Plan::Fail(msg) => {
                process::log_line(&mut log, &log_path, &format!("---- {step}: failed: {msg}"))?;
                StageRecord {
                    status: StageStatus::Failed,
                    ran: true,
                    note: Some(msg),
                    ..StageRecord::skipped(stage, "")
                }
            }
            Plan::Record { input, note } => {
                let same = prev_record.is_some_and(|p| p.status == StageStatus::Done && p.input == input);
                process::log_line(&mut log, &log_path, &format!("---- {step}: {note}"))?;
                StageRecord { status: StageStatus::Done, ran: !same, input, ..StageRecord::skipped(stage, note) }
            }
            Plan::Run { args, input, note } => {
                if let Some(n) = &note {
                    process::log_line(&mut log, &log_path, &format!("note: {n}"))?;
                }
                match up_to_date(manifest, seq, stage, prev_record, input.as_deref()) {
                    Some(kept) => {
                        process::log_line(
                            &mut log,
                            &log_path,
                            &format!("---- {step}: up to date (inputs and outputs unchanged)"),
                        )?;
                        kept
                    }
                    None => run_stage(manifest, seq, stage, &step, exe, args, input, &mut log, &log_path)?,
                }
            }
        };
        let failed = record.status == StageStatus::Failed;
        if failed {
            st.failed_stage = Some(stage);
            st.error = Some(match (&record.exit, &record.note) {
                (Some(exit), _) => format!("{stage} failed ({exit})"),
                (None, Some(note)) => format!("{stage} failed: {note}"),
                (None, None) => format!("{stage} failed"),
            });
        }
        st.set_stage(record);
        st.write(&dir.state())?;
        if failed {
            break;
        }
    }
    st.finished = Some(state::now());
    st.status = if st.failed_stage.is_some() { Status::Failed } else { Status::Done };
    st.exit_code = Some(if st.status == Status::Done { 0 } else { 1 });
    st.write(&dir.state())?;
    let verdict = match (&st.error, st.needs_labels) {
        (Some(e), _) => format!("failed: {e}"),
        (None, true) => "done; waiting for key-frame labels".into(),
        (None, false) if !st.ran_anything() => "done; everything was up to date".into(),
        (None, false) => "done".into(),
    };
    let secs = st.finished.unwrap_or(st.started).saturating_sub(st.started);
    process::log_line(
        &mut log,
        &log_path,
        &format!("==== {} task {} {verdict} ({secs} s)", state::utc(state::now()), seq.name),
    )?;
    Ok(st)
}

/// The last run's record, kept, when the stage finished then with the same inputs and its
/// outputs are still as it left them.
fn up_to_date(
    manifest: &Manifest,
    seq: &crate::manifest::Sequence,
    stage: Stage,
    prev: Option<&StageRecord>,
    input: Option<&str>,
) -> Option<StageRecord> {
    let prev = prev?;
    let input = input?;
    if prev.status != StageStatus::Done || prev.input.as_deref() != Some(input) {
        return None;
    }
    let recorded = prev.output.as_deref()?;
    let now = stages::output_fingerprint(manifest, seq, stage)?;
    (now == recorded).then(|| StageRecord { ran: false, note: None, ..prev.clone() })
}

#[allow(clippy::too_many_arguments)]
fn run_stage(
    manifest: &Manifest,
    seq: &crate::manifest::Sequence,
    stage: Stage,
    step: &str,
    exe: &Path,
    args: Vec<String>,
    input: Option<String>,
    log: &mut std::fs::File,
    log_path: &Path,
) -> Result<StageRecord> {
    let command = process::shown(exe, &args);
    let line = command.iter().map(|w| process::shell_quote(w)).collect::<Vec<_>>().join(" ");
    process::log_line(log, log_path, &format!("---- {step}: {} $ {line}", state::utc(state::now())))?;
    let out = log.try_clone().map_err(|e| Error::io(log_path, e))?;
    let err = log.try_clone().map_err(|e| Error::io(log_path, e))?;
    let started = Instant::now();
    let status = Command::new(exe)
        .args(&args)
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .status()
        .map_err(|e| Error::Program { program: exe.display().to_string(), msg: format!("cannot start: {e}") })?;
    let seconds = started.elapsed().as_secs_f64();
    let mut record = StageRecord {
        status: StageStatus::Done,
        ran: true,
        input,
        command,
        seconds: Some(seconds),
        ..StageRecord::skipped(stage, "")
    };
    record.note = None;
    if status.success() {
        record.output = stages::output_fingerprint(manifest, seq, stage);
        process::log_line(log, log_path, &format!("---- {step}: done in {seconds:.1} s"))?;
    } else {
        let exit = process::describe(status);
        process::log_line(log, log_path, &format!("---- {step}: failed ({exit}) after {seconds:.1} s"))?;
        record.status = StageStatus::Failed;
        record.exit_code = status.code();
        record.exit = Some(exit);
    }
    Ok(record)
}
