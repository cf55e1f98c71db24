//! The output folder of an export: refuses to mix with a non-empty folder unless asked, writes
//! every file atomically, and records what it wrote in a manifest so that a re-run with
//! `overwrite` removes files of the previous export that the new one no longer writes.
//! The manifest holds no time stamps: the same inputs give the same bytes.
use crate::error::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Component, Path, PathBuf};
use std::sync::Mutex;

pub const MANIFEST: &str = "planeforge-export.json";

#[derive(Debug, Serialize, Deserialize)]
pub struct Manifest {
    pub planeforge_export: u32,
    pub format: String,
    /// Options and counts of the run.
    pub summary: serde_json::Value,
    /// Every file written, relative to the folder, sorted.
    pub files: Vec<String>,
}

pub struct OutDir {
    root: PathBuf,
    written: Mutex<Vec<String>>,
    previous: Vec<String>,
}

impl OutDir {
    /// Checks the folder: missing or empty is fine; non-empty needs `overwrite`. Creates nothing.
    pub fn prepare(root: &Path, overwrite: bool) -> Result<OutDir> {
        if root.exists() && !root.is_dir() {
            return Err(Error::Invalid(format!("{} exists and is not a folder", root.display())));
        }
        let non_empty = root.is_dir() && std::fs::read_dir(root).map_err(|e| Error::io(root, e))?.next().is_some();
        if non_empty && !overwrite {
            return Err(Error::Invalid(format!(
                "{} is not empty; pass --overwrite to replace the export in it",
                root.display()
            )));
        }
        let manifest = root.join(MANIFEST);
        let previous = if manifest.is_file() {
            let m: Manifest = crate::atomic::read_json(&manifest)?;
            m.files
        } else {
            Vec::new()
        };
        Ok(OutDir { root: root.to_path_buf(), written: Mutex::new(Vec::new()), previous })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Writes `bytes` to `rel` (a relative path with `/` separators) atomically.
    pub fn write(&self, rel: &str, bytes: &[u8]) -> Result<()> {
        let path = self.path_of(rel)?;
        crate::atomic::write_atomic(&path, bytes)?;
        self.written.lock().map_err(|_| Error::Invalid("output bookkeeping poisoned".into()))?.push(rel.to_string());
        Ok(())
    }

    pub fn write_json<T: Serialize>(&self, rel: &str, value: &T) -> Result<()> {
        let mut bytes =
            serde_json::to_vec_pretty(value).map_err(|e| Error::format(self.root.join(rel), e.to_string()))?;
        bytes.push(b'\n');
        self.write(rel, &bytes)
    }

    /// Copies a file into the folder.
    pub fn copy(&self, rel: &str, from: &Path) -> Result<()> {
        let bytes = std::fs::read(from).map_err(|e| Error::io(from, e))?;
        self.write(rel, &bytes)
    }

    fn path_of(&self, rel: &str) -> Result<PathBuf> {
        let p = Path::new(rel);
        if p.components().any(|c| !matches!(c, Component::Normal(_))) {
            return Err(Error::Invalid(format!("output path {rel:?} must stay inside {}", self.root.display())));
        }
        Ok(self.root.join(p))
    }

    /// Writes the manifest and removes files of the previous export that were not written again.
    /// Returns the number of files written.
    pub fn finish(self, format: &str, summary: serde_json::Value) -> Result<usize> {
        let mut files = self.written.into_inner().map_err(|_| Error::Invalid("output bookkeeping poisoned".into()))?;
        files.sort();
        files.dedup();
        let keep: std::collections::HashSet<&str> = files.iter().map(String::as_str).collect();
        for old in &self.previous {
            if old != MANIFEST && !keep.contains(old.as_str()) {
                if let Ok(p) = Path::new(old).components().try_fold(self.root.clone(), |acc, c| match c {
                    Component::Normal(n) => Ok(acc.join(n)),
                    _ => Err(()),
                }) {
                    if p.is_file() {
                        std::fs::remove_file(&p).map_err(|e| Error::io(&p, e))?;
                    }
                }
            }
        }
        let n = files.len();
        let manifest = Manifest { planeforge_export: 1, format: format.to_string(), summary, files };
        crate::atomic::write_json(&self.root.join(MANIFEST), &manifest)?;
        Ok(n)
    }
}
