//! `batch status`: every task and the merge, from the batch folder's records, and from Slurm
//! when the batch was submitted there (a task Slurm killed for its time or memory limit never
//! wrote its own end).
use crate::error::Result;
use crate::manifest::Manifest;
use crate::merge;
use crate::process::{last_lines, Lock};
use crate::slurm::{self, JobState, Submission};
use crate::state::{self, MergeState, Status, TaskState};
use serde::Serialize;
use std::path::PathBuf;

#[derive(Clone, Debug, Serialize)]
pub struct TaskView {
    pub index: usize,
    pub name: String,
    /// not run, pending, running, done, up to date, needs labels, failed, ended early.
    pub state: String,
    /// The stages of its last run with their outcome, e.g. "propagate done, export done".
    pub stages: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    pub log: PathBuf,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub started: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seconds: Option<u64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slurm: Option<JobState>,
    /// The record is from a run before the Slurm submission (its stages are the old run's).
    pub stale: bool,
    /// The end of the log of a failed task.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub last_lines: Vec<String>,
}

#[derive(Clone, Debug, Serialize)]
pub struct MergeView {
    pub state: String,
    pub out: PathBuf,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub record: Option<MergeState>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slurm: Option<JobState>,
    /// The record is from a run before the Slurm submission.
    pub stale: bool,
}

#[derive(Clone, Debug, Serialize)]
pub struct SlurmInfo {
    pub array_job: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub merge_job: Option<String>,
    pub submitted: String,
    /// Which commands answered: sacct, or squeue (+ the job completion log).
    pub source: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
}

#[derive(Clone, Debug, Default, Serialize)]
pub struct Tally {
    pub total: usize,
    pub done: usize,
    pub failed: usize,
    pub running: usize,
    pub waiting: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct StatusReport {
    pub manifest: PathBuf,
    pub tasks: Vec<TaskView>,
    pub tally: Tally,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub merge: Option<MergeView>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub slurm: Option<SlurmInfo>,
}

/// Slurm states after which a job no longer runs.
fn ended(state: &str) -> bool {
    !matches!(state, "PENDING" | "RUNNING" | "COMPLETING" | "CONFIGURING" | "REQUEUED" | "RESIZING" | "SUSPENDED")
}

fn from_files(st: Option<&TaskState>, lock_held: bool) -> &'static str {
    match st {
        None => "not run",
        Some(s) => match s.status {
            Status::Running if lock_held => "running",
            Status::Running => "ended early",
            Status::Failed => "failed",
            Status::Done if s.needs_labels => "needs labels",
            Status::Done if !s.ran_anything() => "up to date",
            Status::Done => "done",
        },
    }
}

/// Whether a record was written before the submission (None: there is no record). Where the
/// record names the Slurm job that wrote it and the submission's job is known, the job decides:
/// the clocks count whole seconds, and a record finished in the second of the next submission
/// is not that submission's.
fn predates(started: Option<u64>, written_by: Option<&str>, job: Option<&str>, sub: Option<&Submission>) -> bool {
    match (started, sub) {
        (None, _) => true,
        (Some(_), Some(_)) if written_by.is_some() && job.is_some() => written_by != job,
        (Some(t), Some(sub)) => t < sub.submitted,
        _ => false,
    }
}

/// [`predates`] for a task's record and its job in the submission.
fn task_predates(st: Option<&TaskState>, job: Option<&JobState>, sub: Option<&Submission>) -> bool {
    predates(st.map(|s| s.started), st.and_then(|s| s.slurm_job.as_deref()), job.map(|j| j.id.as_str()), sub)
}

/// The task's state, Slurm's word taking over where the files cannot know.
fn combine(file: &str, st: Option<&TaskState>, job: Option<&JobState>, sub: Option<&Submission>) -> String {
    let Some(job) = job else { return file.to_string() };
    let older = task_predates(st, Some(job), sub);
    match job.state.as_str() {
        "PENDING" | "REQUEUED" | "CONFIGURING" => "pending".into(),
        "RUNNING" | "COMPLETING" => "running".into(),
        "COMPLETED" if older => "done (Slurm), no record".into(),
        "COMPLETED" => file.to_string(),
        other if ended(other) && (older || file == "running" || file == "ended early") => {
            format!("failed (Slurm: {other})")
        }
        other if ended(other) => file.to_string(),
        other => other.to_lowercase(),
    }
}

pub fn status(manifest: &Manifest) -> Result<StatusReport> {
    let sub = slurm::read_submission(manifest)?;
    let (view, info) = match &sub {
        Some(sub) => {
            let v = slurm::query(sub);
            let (source, note, view) = match v {
                Ok(v) => (v.source.clone(), v.note.clone(), Some(v)),
                Err(e) => ("none".to_string(), Some(format!("Slurm did not answer: {e}")), None),
            };
            (
                view,
                Some(SlurmInfo {
                    array_job: sub.array_job.clone(),
                    merge_job: sub.merge_job.clone(),
                    submitted: state::utc(sub.submitted),
                    source,
                    note,
                }),
            )
        }
        None => (None, None),
    };
    let mut tally = Tally { total: manifest.sequences.len(), ..Tally::default() };
    let mut tasks = Vec::new();
    for seq in &manifest.sequences {
        let dir = manifest.layout.task(&seq.name);
        let st = TaskState::read(&dir.state()).unwrap_or(None);
        let file = from_files(st.as_ref(), Lock::is_held(&dir.lock()));
        // Slurm's array indices are positions in the manifest of the submission.
        let job = match (&sub, &view) {
            (Some(sub), Some(v)) if sub.names.get(seq.index) == Some(&seq.name) => {
                v.job(&format!("{}_{}", sub.array_job, seq.index)).cloned()
            }
            _ => None,
        };
        let state_word = combine(file, st.as_ref(), job.as_ref(), sub.as_ref());
        match state_word.as_str() {
            "done" | "up to date" | "needs labels" => tally.done += 1,
            "running" => tally.running += 1,
            "not run" | "pending" => tally.waiting += 1,
            _ => tally.failed += 1,
        }
        let failed = state_word.starts_with("failed") || state_word == "ended early";
        let stages = st
            .as_ref()
            .map(|s| {
                s.stages
                    .iter()
                    .filter(|r| seq.stages.contains(&r.stage))
                    .map(|r| {
                        // Stages after the one that failed kept their records but did not run.
                        let unreached = s.status == Status::Failed && s.failed_stage.is_some_and(|f| r.stage > f);
                        let how = match r.status {
                            _ if unreached => "not reached",
                            state::StageStatus::Done if r.ran => "done",
                            state::StageStatus::Done => "up to date",
                            state::StageStatus::Failed => "failed",
                            state::StageStatus::Skipped => "skipped",
                        };
                        format!("{} {how}", r.stage)
                    })
                    .collect::<Vec<_>>()
                    .join(", ")
            })
            .unwrap_or_default();
        tasks.push(TaskView {
            index: seq.index,
            name: seq.name.clone(),
            state: state_word,
            stages,
            error: st.as_ref().and_then(|s| s.error.clone()),
            log: dir.log(),
            started: st.as_ref().map(|s| state::utc(s.started)),
            seconds: st.as_ref().and_then(|s| s.finished.map(|f| f.saturating_sub(s.started))),
            stale: sub.is_some() && st.is_some() && task_predates(st.as_ref(), job.as_ref(), sub.as_ref()),
            slurm: job,
            last_lines: if failed { last_lines(&dir.log(), 8) } else { Vec::new() },
        });
    }
    let merge = manifest.export.as_ref().filter(|_| manifest.merges()).map(|spec| {
        let record = MergeState::read(&merge::state_path(manifest)).unwrap_or(None);
        let job = match (&sub, &view) {
            (Some(sub), Some(v)) => sub.merge_job.as_deref().and_then(|m| v.job(m)).cloned(),
            _ => None,
        };
        let file = match &record {
            None => "not run",
            Some(m) => match m.status {
                Status::Running => "running",
                Status::Failed => "failed",
                Status::Done if !m.ran => "up to date",
                Status::Done => "done",
            },
        };
        let older = predates(
            record.as_ref().map(|m| m.started),
            record.as_ref().and_then(|m| m.slurm_job.as_deref()),
            sub.as_ref().and_then(|s| s.merge_job.as_deref()),
            sub.as_ref(),
        );
        let state_word = match job.as_ref().map(|j| j.state.as_str()) {
            Some("PENDING") => {
                format!(
                    "pending{}",
                    job.as_ref().and_then(|j| j.reason.as_deref()).map(|r| format!(" ({r})")).unwrap_or_default()
                )
            }
            Some("RUNNING" | "COMPLETING") => "running".into(),
            // afterok can no longer hold once a task failed: Slurm cancels the merge.
            Some("CANCELLED") if older => "cancelled by Slurm (a task of the array failed)".into(),
            Some(s) if s != "COMPLETED" && ended(s) && (older || file == "running") => format!("failed (Slurm: {s})"),
            _ => file.to_string(),
        };
        let stale = sub.is_some() && record.is_some() && older;
        MergeView { state: state_word, out: spec.out.clone(), record, slurm: job, stale }
    });
    Ok(StatusReport { manifest: manifest.path.clone(), tasks, tally, merge, slurm: info })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(state: &str) -> JobState {
        JobState { id: "1_0".into(), state: state.into(), reason: None, exit_code: None }
    }

    #[test]
    fn slurm_speaks_where_the_files_cannot() {
        let sub = Submission {
            array_job: "1".into(),
            merge_job: None,
            tasks: 1,
            names: vec!["a".into()],
            submitted: 100,
            task_script: "t".into(),
            merge_script: None,
        };
        assert_eq!(combine("not run", None, Some(&job("PENDING")), Some(&sub)), "pending");
        assert_eq!(combine("ended early", None, Some(&job("TIMEOUT")), Some(&sub)), "failed (Slurm: TIMEOUT)");
        assert_eq!(combine("not run", None, None, Some(&sub)), "not run");
        assert_eq!(combine("not run", None, Some(&job("COMPLETED")), Some(&sub)), "done (Slurm), no record");
    }

    /// A merge that finished in the same second as the next submission: its record is the
    /// earlier job's, which the clock alone cannot tell.
    #[test]
    fn a_record_of_the_submissions_second_is_judged_by_its_job() {
        let sub = Submission {
            array_job: "5".into(),
            merge_job: Some("6".into()),
            tasks: 1,
            names: vec!["a".into()],
            submitted: 100,
            task_script: "t".into(),
            merge_script: None,
        };
        assert!(predates(Some(100), Some("2"), Some("6"), Some(&sub)));
        assert!(!predates(Some(100), Some("6"), Some("6"), Some(&sub)));
        // Without a job on either side, the clock decides.
        assert!(!predates(Some(100), None, Some("6"), Some(&sub)));
        assert!(predates(Some(99), Some("2"), None, Some(&sub)));
        assert!(predates(None, None, None, Some(&sub)));
    }
}
