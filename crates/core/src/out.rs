//! The plane-map folder layout and a project's `out/` folder.
//!
//! Layout (also used by exported evaluation folders and predictions): per frame
//! `segmentation/<stem>.png` (8-bit grey, 0 = non-planar, k = the frame's label k) and
//! `planes/<stem>.json` ([`FramePlanes`](crate::records::FramePlanes)), each written atomically
//! (temp file, fsync, rename) by [`OutWriter`].
//!
//! A project's `out/` is read and written only through [`OutDir`]. Beside the frames it holds
//! `run.json` ([`RunRecord`]): for every frame, the run that wrote it and whether it was written,
//! out of every key frame's reach, or skipped (with the reason); for every run still owning a
//! frame, the settings and scale it used and its counts. A run writes its frames into a folder
//! `out/.run-<pid>-<n>/` and moves them into place only once every scheduled frame was written:
//! the new record is first written into that folder (which makes the move resumable after a
//! crash: the next reader or writer finishes it), then the frames are moved, files that the new
//! record does not list as written are removed, and the record replaces `out/run.json`. A run that
//! could not write every frame leaves `out/` as it was.
use crate::atomic::{read_json, write_atomic, write_json};
use crate::error::{Error, Result};
use crate::records::FramePlanes;
use crate::scale::Metric;
use crate::sink::{FrameOutcome, FrameResult, RunOutcome, Sink};
use image::{GrayImage, ImageEncoder};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Mutex, OnceLock};

pub const SEGMENTATION_DIR: &str = "segmentation";
pub const PLANES_DIR: &str = "planes";

/// Writes frame results under one `out/` folder.
pub struct OutWriter {
    dir: PathBuf,
}

impl OutWriter {
    /// Creates `dir/segmentation` and `dir/planes`.
    pub fn new(dir: &Path) -> Result<OutWriter> {
        for sub in [SEGMENTATION_DIR, PLANES_DIR] {
            let p = dir.join(sub);
            std::fs::create_dir_all(&p).map_err(|e| Error::io(&p, e))?;
        }
        Ok(OutWriter { dir: dir.to_path_buf() })
    }

    pub fn segmentation_path(&self, stem: &str) -> PathBuf {
        self.dir.join(SEGMENTATION_DIR).join(format!("{stem}.png"))
    }

    pub fn planes_path(&self, stem: &str) -> PathBuf {
        self.dir.join(PLANES_DIR).join(format!("{stem}.json"))
    }
}

/// PNG bytes of an 8-bit label map.
pub fn encode_png(labels: &GrayImage) -> std::result::Result<Vec<u8>, image::ImageError> {
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes).write_image(
        labels.as_raw(),
        labels.width(),
        labels.height(),
        image::ExtendedColorType::L8,
    )?;
    Ok(bytes)
}

impl Sink for OutWriter {
    fn accept(&self, result: &FrameResult) -> Result<()> {
        let png = self.segmentation_path(&result.stem);
        let bytes = encode_png(&result.labels).map_err(|e| Error::Image { path: png.clone(), source: e })?;
        // The JSON goes last: a reader that finds it can rely on the PNG being complete.
        write_atomic(&png, &bytes)?;
        write_json(&self.planes_path(&result.stem), &result.planes)
    }
}

/// Reads one frame of an `out/` folder back (the label map and its records).
pub fn read_frame(dir: &Path, stem: &str) -> Result<(GrayImage, FramePlanes)> {
    let png = dir.join(SEGMENTATION_DIR).join(format!("{stem}.png"));
    let img = image::open(&png).map_err(|e| Error::Image { path: png.clone(), source: e })?;
    let labels = match img {
        image::DynamicImage::ImageLuma8(g) => g,
        other => {
            return Err(Error::format(&png, format!("expected an 8-bit grey PNG, found {:?}", other.color())));
        }
    };
    let planes: FramePlanes = crate::atomic::read_json(&dir.join(PLANES_DIR).join(format!("{stem}.json")))?;
    Ok((labels, planes))
}

/// `out/run.json`.
pub const RUN_RECORD: &str = "run.json";
/// Prefix of the folders runs write into before their frames replace the results.
const STAGING_PREFIX: &str = ".run-";
const LOCK_FILE: &str = ".lock";

/// `out/run.json`: which run wrote each frame, and what each run used.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunRecord {
    /// The runs that still own a frame, oldest first.
    pub runs: Vec<RunInfo>,
    /// Per frame stem: its run and state. Frames absent here were never asked for.
    pub frames: BTreeMap<String, FrameRecord>,
}

/// One propagation run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    /// 1, 2, … in the order runs were committed to this folder.
    pub id: u64,
    /// `planeforge.toml` with the command's overrides, as the run used it.
    pub settings: serde_json::Value,
    pub scale: ScaleUsed,
    /// The run was asked for some frames only (the others keep an earlier run's output).
    pub partial: bool,
    pub frames_asked: usize,
    pub frames_written: usize,
    pub frames_out_of_reach: usize,
    pub frames_skipped: usize,
}

/// The scale a run wrote its metric outputs in.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScaleUsed {
    pub metres_per_unit: f64,
    /// How it was found (`scale.factor`, camera height over N key frames, …).
    pub source: String,
    /// Alignment to the metric poses' frame, `[qw, qx, qy, qz, tx, ty, tz]`, when `[scale] poses`.
    #[serde(default)]
    pub alignment: Option<[f64; 7]>,
    /// False when nothing said how model units become metres (outputs are in model units).
    pub given: bool,
}

impl ScaleUsed {
    pub fn of(metric: &Metric, given: bool) -> ScaleUsed {
        ScaleUsed {
            metres_per_unit: metric.metres_per_unit,
            source: metric.source.clone(),
            alignment: metric.alignment.map(|(r, t)| {
                let q = r.quaternion();
                [q.w, q.i, q.j, q.k, t.x, t.y, t.z]
            }),
            given,
        }
    }
}

/// One frame of the record.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameRecord {
    /// The run ([`RunInfo::id`]) that last handled the frame.
    pub run: u64,
    pub state: FrameState,
    /// Why a skipped frame was skipped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FrameState {
    /// `segmentation/<stem>.png` and `planes/<stem>.json` hold the run's answer.
    Written,
    /// No key frame reaches the frame: it has no output by design.
    OutOfReach,
    /// The frame's input could not be used (see `reason`): no output.
    Skipped,
}

impl RunRecord {
    pub fn run(&self, id: u64) -> Option<&RunInfo> {
        self.runs.iter().find(|r| r.id == id)
    }
    /// Stems the record lists as written.
    pub fn written(&self) -> BTreeSet<&str> {
        self.frames.iter().filter(|(_, f)| f.state == FrameState::Written).map(|(s, _)| s.as_str()).collect()
    }
}

/// A project's `out/` folder: the only reader and writer of its results.
#[derive(Clone, Debug)]
pub struct OutDir {
    dir: PathBuf,
}

impl OutDir {
    pub fn new(dir: impl Into<PathBuf>) -> OutDir {
        OutDir { dir: dir.into() }
    }
    pub fn path(&self) -> &Path {
        &self.dir
    }
    pub fn segmentation_path(&self, stem: &str) -> PathBuf {
        self.dir.join(SEGMENTATION_DIR).join(format!("{stem}.png"))
    }
    pub fn planes_path(&self, stem: &str) -> PathBuf {
        self.dir.join(PLANES_DIR).join(format!("{stem}.json"))
    }
    pub fn record_path(&self) -> PathBuf {
        self.dir.join(RUN_RECORD)
    }

    /// The run record; None when no run has been committed here. A move that a crash
    /// interrupted is finished first (an error when the folder cannot be written).
    pub fn record(&self) -> Result<Option<RunRecord>> {
        if self.pending_commits()?.next().is_some() {
            let _lock = DirLock::take(&self.dir)?;
            self.finish_pending()?;
        }
        let path = self.record_path();
        if !path.is_file() {
            return Ok(None);
        }
        read_json(&path).map(Some)
    }

    /// A frame's plane records when the run record lists it as written; None otherwise.
    pub fn planes(&self, stem: &str) -> Result<Option<FramePlanes>> {
        match self.record()? {
            Some(r) if r.frames.get(stem).is_some_and(|f| f.state == FrameState::Written) => {
                read_json(&self.planes_path(stem)).map(Some)
            }
            _ => Ok(None),
        }
    }

    /// A written frame's label map and plane records.
    pub fn read_frame(&self, stem: &str) -> Result<(GrayImage, FramePlanes)> {
        read_frame(&self.dir, stem)
    }

    /// A sink for one run with these settings and scale (see the module notes).
    pub fn run(&self, settings: serde_json::Value, scale: ScaleUsed) -> RunWriter {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        let n = NEXT.fetch_add(1, Ordering::Relaxed);
        let staging = self.dir.join(format!("{STAGING_PREFIX}{}-{n}", std::process::id()));
        RunWriter { out: self.clone(), settings, scale, staging, writer: OnceLock::new(), committed: Mutex::new(None) }
    }

    /// Staging folders whose run finished writing (they hold the record to commit).
    fn pending_commits(&self) -> Result<impl Iterator<Item = PathBuf>> {
        Ok(self.staging_dirs()?.into_iter().filter(|d| d.join(RUN_RECORD).is_file()))
    }

    fn staging_dirs(&self) -> Result<Vec<PathBuf>> {
        let entries = match std::fs::read_dir(&self.dir) {
            Ok(e) => e,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
            Err(e) => return Err(Error::io(&self.dir, e)),
        };
        let mut dirs: Vec<PathBuf> = entries
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().starts_with(STAGING_PREFIX))
            .map(|e| e.path())
            .filter(|p| p.is_dir())
            .collect();
        dirs.sort();
        Ok(dirs)
    }

    /// Finishes interrupted commits and removes what dead runs left. Call with the lock held.
    fn finish_pending(&self) -> Result<()> {
        for dir in self.staging_dirs()? {
            if dir.join(RUN_RECORD).is_file() {
                let record: RunRecord = read_json(&dir.join(RUN_RECORD))?;
                self.apply(&dir, &record).map_err(|e| {
                    Error::Invalid(format!(
                        "{}: a run's results were being moved into place when it stopped, and finishing the \
                         move failed: {e}",
                        self.dir.display()
                    ))
                })?;
            } else if staging_owner_gone(&dir) {
                let _ = std::fs::remove_dir_all(&dir);
            }
        }
        Ok(())
    }

    /// Moves a staged run into place (idempotent: a move that stopped half-way is finished).
    fn apply(&self, staging: &Path, record: &RunRecord) -> Result<()> {
        for sub in [SEGMENTATION_DIR, PLANES_DIR] {
            let p = self.dir.join(sub);
            std::fs::create_dir_all(&p).map_err(|e| Error::io(&p, e))?;
        }
        let written = record.written();
        for stem in &written {
            // The JSON goes last: a reader that finds it can rely on the PNG being complete.
            for (sub, ext) in [(SEGMENTATION_DIR, "png"), (PLANES_DIR, "json")] {
                let from = staging.join(sub).join(format!("{stem}.{ext}"));
                if from.is_file() {
                    let to = self.dir.join(sub).join(format!("{stem}.{ext}"));
                    std::fs::rename(&from, &to).map_err(|e| Error::io(&to, e))?;
                }
            }
        }
        // Whatever the new record does not list as written goes: no file of an older run stays
        // beside the new one unrecorded.
        for (sub, ext) in [(PLANES_DIR, "json"), (SEGMENTATION_DIR, "png")] {
            let folder = self.dir.join(sub);
            let entries = std::fs::read_dir(&folder).map_err(|e| Error::io(&folder, e))?;
            for e in entries.filter_map(|e| e.ok()) {
                let path = e.path();
                let name = e.file_name().to_string_lossy().into_owned();
                let Some(stem) = name.strip_suffix(&format!(".{ext}")) else { continue };
                if !written.contains(stem) && path.is_file() {
                    std::fs::remove_file(&path).map_err(|e| Error::io(&path, e))?;
                }
            }
        }
        let journal = staging.join(RUN_RECORD);
        let target = self.record_path();
        std::fs::rename(&journal, &target).map_err(|e| Error::io(&target, e))?;
        sync_dir(&self.dir);
        let _ = std::fs::remove_dir_all(staging);
        Ok(())
    }
}

/// A propagation run's sink into `out/` (made by [`OutDir::run`]).
pub struct RunWriter {
    out: OutDir,
    settings: serde_json::Value,
    scale: ScaleUsed,
    staging: PathBuf,
    /// Made when the first frame arrives; the error text when the folder cannot be made.
    writer: OnceLock<std::result::Result<OutWriter, String>>,
    committed: Mutex<Option<RunRecord>>,
}

impl RunWriter {
    /// The record committed by `finish`, once it ran.
    pub fn committed(&self) -> Option<RunRecord> {
        self.committed.lock().ok().and_then(|r| r.clone())
    }

    fn discard(&self) {
        if self.staging.exists() {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
    }
}

impl Sink for RunWriter {
    fn accept(&self, result: &FrameResult) -> Result<()> {
        let writer = self.writer.get_or_init(|| {
            std::fs::create_dir_all(self.out.path())
                .map_err(|e| Error::io(self.out.path(), e))
                .and_then(|()| OutWriter::new(&self.staging))
                .map_err(|e| e.to_string())
        });
        match writer {
            Ok(w) => w.accept(result),
            Err(e) => Err(Error::Invalid(e.clone())),
        }
    }

    fn finish(&self, outcome: &RunOutcome) -> Result<()> {
        if !outcome.not_written().is_empty() {
            self.discard();
            return Ok(());
        }
        let result = (|| {
            std::fs::create_dir_all(self.out.path()).map_err(|e| Error::io(self.out.path(), e))?;
            let _lock = DirLock::take(self.out.path())?;
            self.out.finish_pending()?;
            let path = self.out.record_path();
            // A partial run keeps the other frames' entries, so it needs the record; a full run
            // replaces it (and only carries on the numbering).
            let previous = if path.is_file() { Some(read_json::<RunRecord>(&path)) } else { None };
            let id = match &previous {
                Some(Ok(r)) => r.runs.iter().map(|r| r.id).max().unwrap_or(0) + 1,
                _ => 1,
            };
            let mut record = match previous {
                Some(Ok(r)) if outcome.partial => r,
                Some(Err(e)) if outcome.partial => return Err(e),
                _ => RunRecord::default(),
            };
            for (_, stem, o) in &outcome.frames {
                let (state, reason) = match o {
                    FrameOutcome::Written => (FrameState::Written, None),
                    FrameOutcome::OutOfReach => (FrameState::OutOfReach, None),
                    FrameOutcome::Skipped(why) => (FrameState::Skipped, Some(why.clone())),
                    FrameOutcome::NotWritten(_) => unreachable!("checked above"),
                };
                record.frames.insert(stem.clone(), FrameRecord { run: id, state, reason });
            }
            record.runs.push(RunInfo {
                id,
                settings: self.settings.clone(),
                scale: self.scale.clone(),
                partial: outcome.partial,
                frames_asked: outcome.frames.len(),
                frames_written: outcome.count(|o| *o == FrameOutcome::Written),
                frames_out_of_reach: outcome.count(|o| *o == FrameOutcome::OutOfReach),
                frames_skipped: outcome.count(|o| matches!(o, FrameOutcome::Skipped(_))),
            });
            let owners: BTreeSet<u64> = record.frames.values().map(|f| f.run).collect();
            record.runs.retain(|r| owners.contains(&r.id));
            // The staged record marks the run complete; from here on the move can be finished
            // by whoever opens the folder next.
            std::fs::create_dir_all(&self.staging).map_err(|e| Error::io(&self.staging, e))?;
            write_json(&self.staging.join(RUN_RECORD), &record)?;
            self.out.apply(&self.staging, &record)?;
            Ok(record)
        })();
        match result {
            Ok(record) => {
                if let Ok(mut c) = self.committed.lock() {
                    *c = Some(record);
                }
                Ok(())
            }
            Err(e) => {
                // Nothing was moved unless the staged record was written; then the next opener
                // finishes the move, so the staged folder must stay.
                if !self.staging.join(RUN_RECORD).is_file() {
                    self.discard();
                }
                Err(e)
            }
        }
    }
}

impl Drop for RunWriter {
    fn drop(&mut self) {
        // A run dropped without finishing (an error before `finish`) leaves nothing behind.
        if !self.staging.join(RUN_RECORD).is_file() {
            self.discard();
        }
    }
}

/// Whether the process that made a staging folder `.run-<pid>-<n>` is gone.
fn staging_owner_gone(dir: &Path) -> bool {
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let Some(pid) = name.strip_prefix(STAGING_PREFIX).and_then(|r| r.split('-').next()).and_then(|p| p.parse().ok())
    else {
        return true;
    };
    if pid == std::process::id() {
        return false;
    }
    !process_alive(pid)
}

#[cfg(unix)]
fn process_alive(pid: u32) -> bool {
    // Signal 0 checks existence only; EPERM means it exists under another user.
    let r = unsafe { libc::kill(pid as libc::pid_t, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

#[cfg(not(unix))]
fn process_alive(_pid: u32) -> bool {
    true
}

fn sync_dir(dir: &Path) {
    if let Ok(f) = std::fs::File::open(dir) {
        let _ = f.sync_all();
    }
}

/// An exclusive lock on `out/` while a run commits (between processes: an advisory `flock` on
/// `out/.lock`, released when the process ends; within one: a mutex).
struct DirLock {
    _file: Option<std::fs::File>,
    _guard: std::sync::MutexGuard<'static, ()>,
}

impl DirLock {
    fn take(dir: &Path) -> Result<DirLock> {
        static IN_PROCESS: Mutex<()> = Mutex::new(());
        let guard = IN_PROCESS.lock().unwrap_or_else(|p| p.into_inner());
        let path = dir.join(LOCK_FILE);
        let file = match std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(&path) {
            Ok(f) => f,
            Err(e) => return Err(Error::io(&path, e)),
        };
        lock_file(&file).map_err(|e| Error::io(&path, e))?;
        Ok(DirLock { _file: Some(file), _guard: guard })
    }
}

#[cfg(unix)]
fn lock_file(f: &std::fs::File) -> std::io::Result<()> {
    use std::os::unix::io::AsRawFd;
    loop {
        if unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX) } == 0 {
            return Ok(());
        }
        let e = std::io::Error::last_os_error();
        if e.kind() != std::io::ErrorKind::Interrupted {
            return Err(e);
        }
    }
}

#[cfg(not(unix))]
fn lock_file(_f: &std::fs::File) -> std::io::Result<()> {
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::records::{LabelRecord, Quality};

    #[test]
    fn writes_and_reads_back_a_frame() {
        let dir = tempfile::tempdir().expect("tempdir");
        let w = OutWriter::new(&dir.path().join("out")).expect("writer");
        let mut labels = GrayImage::new(7, 5);
        labels.put_pixel(3, 2, image::Luma([1]));
        labels.put_pixel(6, 4, image::Luma([2]));
        let rec = |label: u32, id: u32| LabelRecord {
            label,
            plane_id: id,
            class: Some("road".into()),
            n_world: [0.0, 0.0, 1.0],
            d_world: 1.5,
            n_cam: [0.0, -1.0, 0.0],
            d_cam: 1.5,
            pixels: 1,
            inlier_ratio: 1.0,
            rms_m: 0.01,
        };
        let planes = FramePlanes {
            image: "000004.png".into(),
            width: 7,
            height: 5,
            cam_from_world: Some([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            labels: vec![rec(1, 3), rec(2, 9)],
            quality: Quality { planar_fraction: 2.0 / 35.0, ..Quality::default() },
        };
        let result =
            FrameResult { frame_index: 4, stem: "000004".into(), labels: labels.clone(), planes: planes.clone() };
        w.accept(&result).expect("write");
        let (l2, p2) = read_frame(&dir.path().join("out"), "000004").expect("read");
        assert_eq!(l2, labels);
        assert_eq!(p2, planes);
        // No temporary files are left behind.
        let names: Vec<_> =
            std::fs::read_dir(dir.path().join("out/segmentation")).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 1);
    }

    fn result(stem: &str, index: usize, value: u8) -> FrameResult {
        let mut labels = GrayImage::new(4, 3);
        labels.put_pixel(1, 1, image::Luma([value]));
        let planes = FramePlanes { image: format!("{stem}.png"), width: 4, height: 3, ..FramePlanes::default() };
        FrameResult { frame_index: index, stem: stem.into(), labels, planes }
    }

    fn scale() -> ScaleUsed {
        ScaleUsed { metres_per_unit: 2.0, source: "test".into(), alignment: None, given: true }
    }

    /// One run of frames `stems` (all written unless listed in `fail`), partial or full.
    fn run(out: &OutDir, stems: &[&str], value: u8, partial: bool, fail: &[&str]) -> Result<()> {
        let w = out.run(serde_json::json!({"v": value}), scale());
        let mut frames = Vec::new();
        for (i, stem) in stems.iter().enumerate() {
            if fail.contains(stem) {
                frames.push((i, stem.to_string(), FrameOutcome::NotWritten("disk full".into())));
            } else {
                w.accept(&result(stem, i, value))?;
                frames.push((i, stem.to_string(), FrameOutcome::Written));
            }
        }
        w.finish(&RunOutcome { frames, partial })
    }

    fn value_of(out: &OutDir, stem: &str) -> u8 {
        out.read_frame(stem).unwrap().0.get_pixel(1, 1).0[0]
    }

    #[test]
    fn runs_replace_or_merge_and_failed_runs_change_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let out = OutDir::new(dir.path().join("out"));
        assert_eq!(out.record().unwrap(), None);
        run(&out, &["a", "b", "c"], 1, false, &[]).unwrap();
        let r = out.record().unwrap().unwrap();
        assert_eq!(r.runs.len(), 1);
        assert_eq!(r.written(), ["a", "b", "c"].into_iter().collect());
        // A partial run replaces its frames and keeps the others, recording both runs.
        run(&out, &["b"], 2, true, &[]).unwrap();
        let r = out.record().unwrap().unwrap();
        assert_eq!((value_of(&out, "a"), value_of(&out, "b")), (1, 2));
        assert_eq!(r.runs.iter().map(|r| r.id).collect::<Vec<_>>(), vec![1, 2]);
        assert_eq!((r.frames["a"].run, r.frames["b"].run), (1, 2));
        // A run that could not write every frame leaves every byte as it was.
        let before = snapshot(out.path());
        assert!(run(&out, &["a", "b", "c"], 3, false, &["c"]).is_ok());
        assert_eq!(snapshot(out.path()), before);
        // A full run replaces everything: files of frames it did not write go.
        let w = out.run(serde_json::json!({}), scale());
        w.accept(&result("a", 0, 4)).unwrap();
        let frames = vec![
            (0, "a".to_string(), FrameOutcome::Written),
            (1, "b".to_string(), FrameOutcome::OutOfReach),
            (2, "c".to_string(), FrameOutcome::Skipped("no depth map".into())),
        ];
        w.finish(&RunOutcome { frames, partial: false }).unwrap();
        let r = out.record().unwrap().unwrap();
        assert_eq!(r.runs.iter().map(|r| r.id).collect::<Vec<_>>(), vec![3]);
        assert_eq!(r.frames["b"].state, FrameState::OutOfReach);
        assert_eq!(r.frames["c"].reason.as_deref(), Some("no depth map"));
        assert!(!out.planes_path("b").exists() && !out.segmentation_path("c").exists());
        assert_eq!(value_of(&out, "a"), 4);
        // Nothing but the results, the record and the lock is left in the folder.
        let names: BTreeSet<String> = std::fs::read_dir(out.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["planes", "segmentation", "run.json", ".lock"].iter().map(|s| s.to_string()).collect());
    }

    #[test]
    fn an_interrupted_move_is_finished_by_the_next_reader() {
        let dir = tempfile::tempdir().unwrap();
        let out = OutDir::new(dir.path().join("out"));
        run(&out, &["a", "b"], 1, false, &[]).unwrap();
        // A second run staged and its record written, then the process stopped before moving.
        let staging = out.path().join(".run-999999999-0");
        let w = OutWriter::new(&staging).unwrap();
        w.accept(&result("a", 0, 7)).unwrap();
        let mut record = out.record().unwrap().unwrap();
        record.runs.push(RunInfo {
            id: 2,
            settings: serde_json::json!({}),
            scale: scale(),
            partial: true,
            frames_asked: 1,
            frames_written: 1,
            frames_out_of_reach: 0,
            frames_skipped: 0,
        });
        record.frames.insert("a".into(), FrameRecord { run: 2, state: FrameState::Written, reason: None });
        write_json(&staging.join(RUN_RECORD), &record).unwrap();
        // A stale folder of a run that died before finishing is removed, not used.
        let dead = out.path().join(".run-999999998-0");
        OutWriter::new(&dead).unwrap().accept(&result("b", 1, 9)).unwrap();
        let r = out.record().unwrap().unwrap();
        assert_eq!(r.frames["a"].run, 2);
        assert_eq!((value_of(&out, "a"), value_of(&out, "b")), (7, 1));
        assert!(!staging.exists() && !dead.exists());
    }

    fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
        let files = walkdir::WalkDir::new(dir).sort_by_file_name().into_iter().map(Result::unwrap);
        files
            .filter(|e| e.file_type().is_file())
            .map(|e| (e.path().to_path_buf(), std::fs::read(e.path()).unwrap()))
            .collect()
    }
}
