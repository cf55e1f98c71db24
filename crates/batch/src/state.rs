//! What a task and the merge leave in the batch folder: their status, each stage's fingerprints
//! and outcome, exit codes and log paths. Written atomically after every change, so `batch
//! status` and a re-run read a whole record even when a task dies mid-way.
use crate::error::{Error, Result};
use crate::manifest::Stage;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

pub const STATE_VERSION: u32 = 1;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Running,
    Done,
    Failed,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StageStatus {
    /// Ran and succeeded, or found up to date (`ran` says which).
    Done,
    Failed,
    /// Not run, with a reason (no key-frame labels; does not apply to this kind of entry).
    Skipped,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageRecord {
    pub stage: Stage,
    pub status: StageStatus,
    /// Whether the last run ran it (false: its fingerprints matched and it was left alone).
    #[serde(default)]
    pub ran: bool,
    /// Why it was skipped, or a remark on its run.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// Fingerprint of what it reads and of its options.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input: Option<String>,
    /// Fingerprint of what it wrote, taken when it finished.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output: Option<String>,
    /// The command line it ran.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub command: Vec<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seconds: Option<f64>,
    /// How the command ended, when it failed ("exit code 1", "killed by signal 9").
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exit: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exit_code: Option<i32>,
    /// Unix time the stage finished (or was found up to date).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finished: Option<u64>,
}

impl StageRecord {
    pub fn skipped(stage: Stage, note: impl Into<String>) -> StageRecord {
        StageRecord {
            stage,
            status: StageStatus::Skipped,
            ran: false,
            note: Some(note.into()),
            input: None,
            output: None,
            command: Vec::new(),
            seconds: None,
            exit: None,
            exit_code: None,
            finished: Some(now()),
        }
    }
}

/// One task's record: `batch/tasks/<name>/state.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TaskState {
    pub planeforge_batch: u32,
    pub name: String,
    pub index: usize,
    pub status: Status,
    /// Unix times.
    pub started: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finished: Option<u64>,
    pub host: String,
    pub pid: u32,
    /// `<array job>_<index>` when run by Slurm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slurm_job: Option<String>,
    /// The task's own exit code once it ended (0 for done).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exit_code: Option<i32>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub failed_stage: Option<Stage>,
    /// The failure in one line.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    pub log: PathBuf,
    pub project: PathBuf,
    /// Stages that had no labels to work on: the sequence is left out of the merged export.
    #[serde(default)]
    pub needs_labels: bool,
    pub stages: Vec<StageRecord>,
}

impl TaskState {
    pub fn read(path: &Path) -> Result<Option<TaskState>> {
        read_json(path)
    }

    pub fn write(&self, path: &Path) -> Result<()> {
        write_json(path, self)
    }

    pub fn stage(&self, stage: Stage) -> Option<&StageRecord> {
        self.stages.iter().find(|r| r.stage == stage)
    }

    /// Sets a stage's record, replacing an earlier one.
    pub fn set_stage(&mut self, record: StageRecord) {
        match self.stages.iter_mut().find(|r| r.stage == record.stage) {
            Some(r) => *r = record,
            None => {
                self.stages.push(record);
                self.stages.sort_by_key(|r| r.stage);
            }
        }
    }

    /// Whether the last run ran any stage (false: everything was up to date).
    pub fn ran_anything(&self) -> bool {
        self.stages.iter().any(|r| r.ran)
    }
}

/// The merge step's record: `batch/merge/state.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MergeState {
    pub planeforge_batch: u32,
    pub status: Status,
    pub started: u64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub finished: Option<u64>,
    pub host: String,
    pub pid: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slurm_job: Option<String>,
    pub out: PathBuf,
    pub log: PathBuf,
    #[serde(default)]
    pub ran: bool,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub input: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output: Option<String>,
    /// Export folder → sequence, in folder order.
    pub sequences: Vec<MergedSequence>,
    /// Sequences left out, with the reason.
    pub left_out: Vec<LeftOut>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub exit: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MergedSequence {
    pub folder: String,
    pub name: String,
    pub project: PathBuf,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LeftOut {
    pub name: String,
    pub reason: String,
}

impl MergeState {
    pub fn read(path: &Path) -> Result<Option<MergeState>> {
        read_json(path)
    }
    pub fn write(&self, path: &Path) -> Result<()> {
        write_json(path, self)
    }
}

/// `batch/merge/sequences.json`: which export folder holds which sequence.
pub fn write_sequences(path: &Path, sequences: &[MergedSequence]) -> Result<()> {
    write_json(path, &sequences)
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<Option<T>> {
    match std::fs::read(path) {
        Ok(bytes) => serde_json::from_slice(&bytes).map(Some).map_err(|e| Error::Format {
            path: path.to_path_buf(),
            msg: format!("line {} column {}: {e}", e.line(), e.column()),
        }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(Error::io(path, e)),
    }
}

fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    Ok(planeforge_core::atomic::write_json(path, value)?)
}

/// Seconds since the Unix epoch.
pub fn now() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs())
}

/// `YYYY-MM-DDTHH:MM:SSZ` of a Unix time (the proleptic Gregorian calendar, UTC).
pub fn utc(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    // Civil date from days since 1970-01-01 (H. Hinnant's days_from_civil, inverted).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}

/// This machine's host name.
pub fn host_name() -> String {
    let mut buf = [0u8; 256];
    // SAFETY: the buffer is valid for its length; gethostname writes at most that many bytes.
    let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len()) };
    if rc != 0 {
        return "unknown".into();
    }
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).into_owned()
}

/// The Slurm job of this process, `<array job>_<index>` for an array task.
pub fn slurm_job() -> Option<String> {
    let var = |k: &str| std::env::var(k).ok().filter(|v| !v.is_empty());
    match (var("SLURM_ARRAY_JOB_ID"), var("SLURM_ARRAY_TASK_ID")) {
        (Some(a), Some(i)) => Some(format!("{a}_{i}")),
        _ => var("SLURM_JOB_ID"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_dates() {
        assert_eq!(utc(0), "1970-01-01T00:00:00Z");
        assert_eq!(utc(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(utc(1_700_000_000), "2023-11-14T22:13:20Z");
        assert_eq!(utc(4_102_444_799), "2099-12-31T23:59:59Z");
    }

    #[test]
    fn states_round_trip_and_a_missing_file_is_none() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t/state.json");
        assert_eq!(TaskState::read(&path).unwrap(), None);
        let mut s = TaskState {
            planeforge_batch: STATE_VERSION,
            name: "a".into(),
            index: 0,
            status: Status::Running,
            started: 1,
            finished: None,
            host: host_name(),
            pid: 7,
            slurm_job: None,
            exit_code: None,
            failed_stage: None,
            error: None,
            log: "l".into(),
            project: "p".into(),
            needs_labels: false,
            stages: Vec::new(),
        };
        s.set_stage(StageRecord::skipped(Stage::Preview, "x"));
        s.set_stage(StageRecord::skipped(Stage::Propagate, "y"));
        s.set_stage(StageRecord::skipped(Stage::Preview, "z"));
        assert_eq!(s.stages.iter().map(|r| r.stage).collect::<Vec<_>>(), vec![Stage::Propagate, Stage::Preview]);
        assert_eq!(s.stage(Stage::Preview).unwrap().note.as_deref(), Some("z"));
        s.write(&path).unwrap();
        assert_eq!(TaskState::read(&path).unwrap(), Some(s));
        std::fs::write(&path, "{ not json").unwrap();
        let e = TaskState::read(&path).unwrap_err().to_string();
        assert!(e.contains("state.json") && e.contains("line 1"), "{e}");
    }
}
