//! The batch folder beside the manifest:
//!
//! ```text
//! batch/
//!   run.lock                    held by `batch run` while it runs
//!   tasks/<name>/state.json     the task's last run: status, stages, fingerprints, exit code
//!   tasks/<name>/task.log       every stage's output, appended run after run
//!   tasks/<name>/colmap/        sfm's workspace (images entries)
//!   tasks/<name>/project/       init's project (images and workspace entries without `project`)
//!   tasks/<name>/preview/       the preview stage's pictures and report
//!   merge/state.json, merge.log, sequences.json (export folder → sequence)
//!   slurm/task.sbatch, merge.sbatch, submitted.json, task-<job>_<index>.out, merge-<job>.out
//! ```
use std::path::{Path, PathBuf};

pub const BATCH_DIR: &str = "batch";

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Layout {
    root: PathBuf,
}

impl Layout {
    pub fn new(root: impl Into<PathBuf>) -> Layout {
        Layout { root: root.into() }
    }
    pub fn root(&self) -> &Path {
        &self.root
    }
    pub fn run_lock(&self) -> PathBuf {
        self.root.join("run.lock")
    }
    pub fn task(&self, name: &str) -> TaskDir {
        TaskDir { dir: self.root.join("tasks").join(name) }
    }
    pub fn merge_dir(&self) -> PathBuf {
        self.root.join("merge")
    }
    pub fn slurm_dir(&self) -> PathBuf {
        self.root.join("slurm")
    }
}

/// One sequence's folder.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TaskDir {
    pub dir: PathBuf,
}

impl TaskDir {
    pub fn state(&self) -> PathBuf {
        self.dir.join("state.json")
    }
    pub fn log(&self) -> PathBuf {
        self.dir.join("task.log")
    }
    pub fn lock(&self) -> PathBuf {
        self.dir.join("task.lock")
    }
    pub fn colmap(&self) -> PathBuf {
        self.dir.join("colmap")
    }
    pub fn project(&self) -> PathBuf {
        self.dir.join("project")
    }
    pub fn preview(&self) -> PathBuf {
        self.dir.join("preview")
    }
}
