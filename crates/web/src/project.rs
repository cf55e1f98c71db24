//! The project as the server sees it: the scene, label files, review states and the out/ folder.
//! Paths are always built from a frame's stem as the scene names it.
use anyhow::Context;
use planeforge_core::labels::LabelFile;
use planeforge_core::out::{OutWriter, PLANES_DIR, SEGMENTATION_DIR};
use planeforge_core::propagate::{self, load_key_labels, FrameMaps, FrameSource, SceneSource};
use planeforge_core::records::FramePlanes;
use planeforge_core::scale::{self, Metric};
use planeforge_core::scene::Scene;
use planeforge_core::settings::Settings;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

pub use crate::assist::FitAnswer;

pub const REVIEW_FILE: &str = "review.json";

pub struct Project {
    pub settings: Settings,
    pub scene: Scene,
    pub metric: Metric,
    /// Serialises check-then-write of label and review files.
    write_lock: Mutex<()>,
    /// The last frames' maps, most recent first: a person clicks several surfaces of one frame,
    /// and reading a frame's depth and normal maps costs more than fitting a plane in them. The
    /// workspace does not change while the server runs.
    maps_cache: Mutex<VecDeque<(usize, Arc<FrameMaps>)>>,
    /// The same for the halved maps proposals are grown in.
    coarse_cache: Mutex<VecDeque<(usize, Arc<FrameMaps>)>>,
    /// Click-to-fit and "propose planes" work on maps halved down to this many pixels (see
    /// [`crate::coarse`]); saved labels are fitted in the full maps.
    pub proposal_max_pixels: usize,
    /// Caches of the assisted-labelling routes.
    pub(crate) assist: crate::assist::Caches,
}

/// Default of [`Project::proposal_max_pixels`]: 1280×720 maps are grown in at 640×360.
pub const PROPOSAL_MAX_PIXELS: usize = 400_000;

/// Frames whose maps are kept in memory.
const MAPS_CACHED: usize = 3;

/// One frame in the strip.
#[derive(Serialize, Debug, Clone)]
pub struct FrameEntry {
    pub index: usize,
    pub stem: String,
    pub name: String,
    pub width: u32,
    pub height: u32,
    /// key | propagated | needs_review | accepted | rejected | unlabelled
    pub state: String,
    pub key: bool,
    pub propagated: bool,
    pub suggested_key: bool,
    pub review: Option<String>,
}

#[derive(Serialize, Deserialize, Default, Debug)]
pub struct ReviewFile {
    /// stem → accepted | rejected | needs_review
    #[serde(default)]
    pub frames: BTreeMap<String, String>,
}

pub const REVIEW_STATES: [&str; 3] = ["accepted", "rejected", "needs_review"];

/// A plane as the key frames of the whole sequence name it (plane ids are sequence-wide).
#[derive(Serialize, Debug, Clone)]
pub struct SequencePlane {
    pub plane_id: u32,
    pub class: String,
    /// Stems of the key frames that label it.
    pub frames: Vec<String>,
}

pub enum PutError {
    Conflict(String),
    Bad(String),
    Io(anyhow::Error),
}

/// Content tag of a label file's bytes: FNV-1a 64 of the bytes, or "absent".
pub fn etag_of(bytes: Option<&[u8]>) -> String {
    match bytes {
        None => "\"absent\"".to_string(),
        Some(b) => {
            let mut h: u64 = 0xcbf29ce484222325;
            for &x in b {
                h ^= x as u64;
                h = h.wrapping_mul(0x100000001b3);
            }
            format!("\"{h:016x}-{}\"", b.len())
        }
    }
}

impl Project {
    pub fn open(dir: &Path) -> anyhow::Result<Project> {
        let settings = Settings::load(dir).with_context(|| format!("loading the project {}", dir.display()))?;
        let scene = settings.open_scene().with_context(|| format!("opening the scene of {}", dir.display()))?;
        let metric = {
            let frames_only = SceneSource::new(&scene, Metric::identity());
            let (keys, _) = load_key_labels(&settings.labels_dir(), frames_only.frames());
            scale::resolve(&scene, &settings.scale, &settings.project_dir, &keys, &settings.fit)
                .map(|m| m.0)
                .unwrap_or_else(|_| Metric::identity())
        };
        Ok(Project {
            settings,
            scene,
            metric,
            write_lock: Mutex::new(()),
            maps_cache: Mutex::new(VecDeque::new()),
            coarse_cache: Mutex::new(VecDeque::new()),
            proposal_max_pixels: PROPOSAL_MAX_PIXELS,
            assist: Default::default(),
        })
    }

    pub fn source(&self) -> SceneSource<'_> {
        SceneSource::new(&self.scene, self.metric.clone())
    }

    pub fn find(&self, stem: &str) -> Option<usize> {
        self.scene.frames.iter().position(|f| f.stem == stem)
    }

    pub fn label_path(&self, index: usize) -> PathBuf {
        self.settings.labels_dir().join(format!("{}.json", self.scene.frames[index].stem))
    }

    fn planes_path(&self, index: usize) -> PathBuf {
        self.settings.out_dir().join(PLANES_DIR).join(format!("{}.json", self.scene.frames[index].stem))
    }

    pub fn image_path(&self, index: usize) -> PathBuf {
        self.scene.image_path(index)
    }

    /// Key frames are suggested every `ahead + behind + 1` frames, the span one key frame covers.
    pub fn key_spacing(&self) -> usize {
        (self.settings.propagate.ahead + self.settings.propagate.behind + 1).max(1)
    }

    pub fn read_review(&self) -> ReviewFile {
        let p = self.settings.project_dir.join(REVIEW_FILE);
        std::fs::read(&p).ok().and_then(|b| serde_json::from_slice(&b).ok()).unwrap_or_default()
    }

    pub fn frames(&self) -> Vec<FrameEntry> {
        let review = self.read_review();
        let spacing = self.key_spacing();
        self.scene
            .frames
            .iter()
            .enumerate()
            .map(|(i, f)| {
                let key = self.label_path(i).is_file();
                let planes: Option<FramePlanes> =
                    std::fs::read(self.planes_path(i)).ok().and_then(|b| serde_json::from_slice(&b).ok());
                let propagated = planes.is_some() && !key;
                let flagged = planes.as_ref().is_some_and(|p| p.quality.review);
                let r = review.frames.get(&f.stem).cloned();
                let state = match (&r, key, propagated) {
                    (Some(s), _, _) if s != "needs_review" => s.clone(),
                    (_, true, _) => "key".to_string(),
                    (Some(_), _, true) => "needs_review".to_string(),
                    (None, _, true) if flagged => "needs_review".to_string(),
                    (None, _, true) => "propagated".to_string(),
                    _ => "unlabelled".to_string(),
                };
                FrameEntry {
                    index: i,
                    stem: f.stem.clone(),
                    name: f.name.clone(),
                    width: f.camera.width as u32,
                    height: f.camera.height as u32,
                    state,
                    key,
                    propagated,
                    suggested_key: i % spacing == 0,
                    review: r,
                }
            })
            .collect()
    }

    /// The label file's bytes (None when the frame has none) and their tag.
    pub fn read_labels(&self, index: usize) -> anyhow::Result<(Option<Vec<u8>>, String)> {
        let p = self.label_path(index);
        match std::fs::read(&p) {
            Ok(b) => {
                let tag = etag_of(Some(&b));
                Ok((Some(b), tag))
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok((None, etag_of(None))),
            Err(e) => Err(anyhow::anyhow!("{}: {e}", p.display())),
        }
    }

    /// An empty label file for a frame that has none yet.
    pub fn empty_labels(&self, index: usize) -> LabelFile {
        let f = &self.scene.frames[index];
        let image = self.image_path(index);
        let rel = planeforge_core::settings::relative_to(&image, &self.settings.labels_dir())
            .unwrap_or_else(|| PathBuf::from(&f.name));
        LabelFile::new(&rel.to_string_lossy(), f.camera.width as u32, f.camera.height as u32)
    }

    /// Writes a frame's label file if it is still the version `if_match` names. An empty shape
    /// list removes the file (the frame is no longer a key frame).
    pub fn put_labels(&self, index: usize, if_match: Option<&str>, body: &[u8]) -> Result<String, PutError> {
        let file: LabelFile = serde_json::from_slice(body)
            .map_err(|e| PutError::Bad(format!("label file: {e} (line {}, column {})", e.line(), e.column())))?;
        let _guard = self.write_lock.lock().map_err(|_| PutError::Io(anyhow::anyhow!("write lock poisoned")))?;
        let (_, current) = self.read_labels(index).map_err(PutError::Io)?;
        if let Some(tag) = if_match {
            if tag.trim() != current && tag.trim() != "*" {
                return Err(PutError::Conflict(current));
            }
        }
        let path = self.label_path(index);
        if file.shapes.is_empty() {
            match std::fs::remove_file(&path) {
                Ok(()) => {}
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(PutError::Io(anyhow::anyhow!("{}: {e}", path.display()))),
            }
            return Ok(etag_of(None));
        }
        let bytes = serde_json::to_vec_pretty(&file).map_err(|e| PutError::Io(e.into()))?;
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| PutError::Io(anyhow::anyhow!("{}: {e}", dir.display())))?;
        }
        planeforge_core::atomic::write_atomic(&path, &bytes).map_err(|e| PutError::Io(e.into()))?;
        Ok(etag_of(Some(&bytes)))
    }

    /// Every plane labelled in any key frame, by id; label files that do not parse are skipped
    /// (GET …/labels of that frame says what is wrong with them).
    pub fn planes(&self) -> Vec<SequencePlane> {
        let mut by_id: BTreeMap<u32, SequencePlane> = BTreeMap::new();
        for i in 0..self.scene.frames.len() {
            let Ok((Some(bytes), _)) = self.read_labels(i) else { continue };
            let Ok(file) = serde_json::from_slice::<LabelFile>(&bytes) else { continue };
            for lp in planeforge_core::labels::raster::labelled_planes(&file) {
                let e = by_id.entry(lp.plane_id).or_insert_with(|| SequencePlane {
                    plane_id: lp.plane_id,
                    class: lp.class.clone(),
                    frames: Vec::new(),
                });
                e.frames.push(self.scene.frames[i].stem.clone());
            }
        }
        by_id.into_values().collect()
    }

    pub fn set_review(&self, index: usize, state: Option<&str>) -> anyhow::Result<()> {
        let _guard = self.write_lock.lock().map_err(|_| anyhow::anyhow!("write lock poisoned"))?;
        let mut review = self.read_review();
        let stem = self.scene.frames[index].stem.clone();
        match state {
            Some(s) => {
                review.frames.insert(stem, s.to_string());
            }
            None => {
                review.frames.remove(&stem);
            }
        }
        planeforge_core::atomic::write_json(&self.settings.project_dir.join(REVIEW_FILE), &review)?;
        Ok(())
    }

    /// A frame's maps in metres (None: the frame has no depth map), from the cache when there.
    pub fn maps(&self, index: usize) -> anyhow::Result<Option<Arc<FrameMaps>>> {
        cached(&self.maps_cache, index, || {
            let src = self.source();
            Ok(propagate::source::load_frame(&src, index, false, self.settings.propagate.normals_from_depth)?
                .map(Arc::new))
        })
    }

    /// The maps proposals are grown in: the frame's maps, halved while larger than
    /// `proposal_max_pixels`.
    pub fn proposal_maps(&self, index: usize) -> anyhow::Result<Option<Arc<FrameMaps>>> {
        cached(&self.coarse_cache, index, || {
            let Some(full) = self.maps(index)? else { return Ok(None) };
            Ok(Some(crate::coarse::for_proposals(&full, self.proposal_max_pixels).map(Arc::new).unwrap_or(full)))
        })
    }

    /// Propagates every key frame's planes to the frames `index` reaches (and `index` itself).
    pub fn propagate_from(&self, index: usize) -> anyhow::Result<serde_json::Value> {
        let src = self.source();
        let (keys, mut notes) = load_key_labels(&self.settings.labels_dir(), src.frames());
        if !keys.iter().any(|k| k.frame == index) {
            anyhow::bail!("frame {} has no labels; save it first", self.scene.frames[index].stem);
        }
        let n = self.scene.frames.len();
        let p = &self.settings.propagate;
        let lo = index.saturating_sub(p.behind);
        let hi = (index + p.ahead).min(n.saturating_sub(1));
        let targets: Vec<usize> = (lo..=hi).collect();
        let sink = OutWriter::new(&self.settings.out_dir())?;
        let report = propagate::propagate(&src, &keys, &self.settings.fit, p, Some(&targets), &sink, &|_p| {})?;
        notes.extend(report.messages.iter().cloned());
        // A re-propagated frame is no longer accepted or rejected: it must be looked at again.
        {
            let _guard = self.write_lock.lock().map_err(|_| anyhow::anyhow!("write lock poisoned"))?;
            let mut review = self.read_review();
            for &t in &targets {
                if t != index {
                    review.frames.remove(&self.scene.frames[t].stem);
                }
            }
            planeforge_core::atomic::write_json(&self.settings.project_dir.join(REVIEW_FILE), &review)?;
        }
        Ok(serde_json::json!({
            "key_frames": report.key_frames,
            "planes": report.planes,
            "frames_written": report.frames_written,
            "frames_for_review": report.frames_for_review,
            "targets": targets.iter().map(|&t| self.scene.frames[t].stem.clone()).collect::<Vec<_>>(),
            "messages": notes.iter().map(|m| m.to_string()).collect::<Vec<_>>(),
        }))
    }

    pub fn quality(&self, index: usize) -> Option<FramePlanes> {
        std::fs::read(self.planes_path(index)).ok().and_then(|b| serde_json::from_slice(&b).ok())
    }

    pub fn segmentation_path(&self, index: usize) -> PathBuf {
        self.settings.out_dir().join(SEGMENTATION_DIR).join(format!("{}.png", self.scene.frames[index].stem))
    }
}

/// The entry for `index` in a most-recent-first cache, made by `make` when missing.
fn cached(
    cache: &Mutex<VecDeque<(usize, Arc<FrameMaps>)>>,
    index: usize,
    make: impl FnOnce() -> anyhow::Result<Option<Arc<FrameMaps>>>,
) -> anyhow::Result<Option<Arc<FrameMaps>>> {
    if let Ok(c) = cache.lock() {
        if let Some((_, m)) = c.iter().find(|(i, _)| *i == index) {
            return Ok(Some(m.clone()));
        }
    }
    let Some(maps) = make()? else { return Ok(None) };
    if let Ok(mut c) = cache.lock() {
        c.retain(|(i, _)| *i != index);
        c.push_front((index, maps.clone()));
        c.truncate(MAPS_CACHED);
    }
    Ok(Some(maps))
}
