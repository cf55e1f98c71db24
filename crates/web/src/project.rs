//! The project as the server sees it: the project opened through `core::project` (settings,
//! scene, `out/`), the key labels and scale as they are now (read again after every save, so a
//! `camera_height` scale resolves as soon as a road is labelled), review states and caches.
//! Paths are always built from a frame's stem as the scene names it.
use anyhow::Context;
use planeforge_core::detect::{self, DetectSettings};
use planeforge_core::fit::{fit_region, RegionFit};
use planeforge_core::labels::raster::{labelled_planes, rasterise, LabelledPlane, Mask};
use planeforge_core::labels::LabelFile;
use planeforge_core::plane::Plane;
use planeforge_core::project::{FrameState, KeyState, Overrides, Project as Core, ScaleState};
use planeforge_core::propagate::{self, FrameMaps, SceneSource};
use planeforge_core::records::FramePlanes;
use planeforge_core::scale::Metric;
use planeforge_core::scene::Scene;
use planeforge_core::settings::Settings;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

pub const REVIEW_FILE: &str = "review.json";

/// Most shapes (regions and holes) in one label file or fit request.
pub const MAX_SHAPES_PER_FRAME: usize = 5_000;
/// Most vertices in one polygon.
pub const MAX_VERTICES_PER_POLYGON: usize = 100_000;
/// Most planes in one label file: a frame's label map holds 255.
pub const MAX_PLANES_PER_FRAME: usize = 255;

pub struct Project {
    pub core: Core,
    /// The token state-changing requests must carry (see `guard`).
    token: String,
    /// Key labels and scale as of the last save (or start).
    keys: Mutex<Arc<KeyState>>,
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

/// A plane fitted for a region or a seed.
#[derive(Serialize, Debug, Clone)]
pub struct FitAnswer {
    /// Camera-frame plane [nx, ny, nz, d] (metres).
    pub plane_cam: [f64; 4],
    /// World plane [nx, ny, nz, d] (metric world of the project).
    pub plane_world: [f64; 4],
    pub inlier_ratio: f64,
    pub rms_m: f64,
    /// Area of the region, image pixels.
    pub pixels: usize,
    /// False while the project's metric scale cannot be resolved (e.g. `camera_height` before a
    /// road is labelled): then planes and errors are in model units.
    pub metric: bool,
    /// Outline polygons in image pixel coordinates (seed and proposal fits).
    pub polygons: Vec<Vec<[f64; 2]>>,
}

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
    /// Beyond the server's caps (shapes, vertices, planes per frame).
    TooLarge(String),
    Io(anyhow::Error),
}

/// The caps of a label file: shapes, vertices per polygon, planes.
pub fn check_label_limits(file: &LabelFile) -> Result<(), String> {
    if file.shapes.len() > MAX_SHAPES_PER_FRAME {
        return Err(format!("{} shapes in one frame; at most {MAX_SHAPES_PER_FRAME}", file.shapes.len()));
    }
    if let Some((k, s)) = file.shapes.iter().enumerate().find(|(_, s)| s.points.len() > MAX_VERTICES_PER_POLYGON) {
        return Err(format!(
            "shape {k} has {} vertices; at most {MAX_VERTICES_PER_POLYGON} per polygon",
            s.points.len()
        ));
    }
    let planes = labelled_planes(file).len();
    if planes > MAX_PLANES_PER_FRAME {
        return Err(format!("{planes} planes in one frame; at most {MAX_PLANES_PER_FRAME}"));
    }
    Ok(())
}

/// The caps of a fit request's polygons.
pub fn check_polygon_limits(regions: &[Vec<[f64; 2]>], holes: &[Vec<[f64; 2]>]) -> Result<(), String> {
    let n = regions.len() + holes.len();
    if n > MAX_SHAPES_PER_FRAME {
        return Err(format!("{n} polygons in one request; at most {MAX_SHAPES_PER_FRAME}"));
    }
    if let Some(p) = regions.iter().chain(holes).find(|p| p.len() > MAX_VERTICES_PER_POLYGON) {
        return Err(format!("a polygon has {} vertices; at most {MAX_VERTICES_PER_POLYGON}", p.len()));
    }
    Ok(())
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
    /// Opens `dir` with `overrides` (the command's `--set`) through `core::project`.
    pub fn open(dir: &Path, overrides: &Overrides) -> anyhow::Result<Project> {
        let core = Core::open(dir, overrides).with_context(|| format!("opening the project {}", dir.display()))?;
        let keys = Mutex::new(Arc::new(KeyState {
            keys: core.keys.clone(),
            notes: core.label_notes.clone(),
            scale: core.scale().clone(),
            scale_notes: core.scale_notes.clone(),
        }));
        Ok(Project {
            core,
            token: crate::guard::new_token(),
            keys,
            write_lock: Mutex::new(()),
            maps_cache: Mutex::new(VecDeque::new()),
            coarse_cache: Mutex::new(VecDeque::new()),
            proposal_max_pixels: PROPOSAL_MAX_PIXELS,
        })
    }

    pub fn settings(&self) -> &Settings {
        &self.core.settings
    }

    pub fn scene(&self) -> &Scene {
        &self.core.scene
    }

    /// The token the UI sends with every state-changing request.
    pub fn token(&self) -> &str {
        &self.token
    }

    /// Key labels and scale as of the last save.
    pub fn keys(&self) -> Arc<KeyState> {
        self.keys.lock().map(|k| k.clone()).unwrap_or_else(|p| p.into_inner().clone())
    }

    /// Reads the key labels again and resolves the scale against them; the maps in memory are
    /// dropped when the scale changed (they are in metres of the old one).
    pub fn refresh_keys(&self) -> Arc<KeyState> {
        let fresh = Arc::new(self.core.read_keys());
        let old = std::mem::replace(&mut *self.keys.lock().unwrap_or_else(|p| p.into_inner()), fresh.clone());
        if metres_per_unit(&old.scale) != metres_per_unit(&fresh.scale) {
            for cache in [&self.maps_cache, &self.coarse_cache] {
                if let Ok(mut c) = cache.lock() {
                    c.clear();
                }
            }
        }
        fresh
    }

    /// The metric scale, when it is resolved.
    pub fn metric(&self) -> Option<Metric> {
        match &self.keys().scale {
            ScaleState::Resolved(m) => Some(m.clone()),
            ScaleState::Unresolved(_) => None,
        }
    }

    /// The scale maps are read in for labelling: the metric one, or model units while it cannot
    /// be resolved yet (labelling the road is what resolves a `camera_height` scale). Nothing is
    /// written to `out/` in model units: propagation refuses an unresolved scale.
    fn labelling_metric(&self) -> Metric {
        self.metric().unwrap_or_else(|| Metric::factor(1.0, "model units (scale not resolved yet)"))
    }

    pub fn source(&self) -> SceneSource<'_> {
        SceneSource::new(self.scene(), self.labelling_metric())
    }

    pub fn find(&self, stem: &str) -> Option<usize> {
        self.scene().frames.iter().position(|f| f.stem == stem)
    }

    pub fn label_path(&self, index: usize) -> PathBuf {
        self.settings().labels_dir().join(format!("{}.json", self.scene().frames[index].stem))
    }

    pub fn image_path(&self, index: usize) -> anyhow::Result<PathBuf> {
        Ok(self.scene().image_path(index)?)
    }

    /// Key frames are suggested every `ahead + behind + 1` frames, the span one key frame covers.
    pub fn key_spacing(&self) -> usize {
        (self.settings().propagate.ahead + self.settings().propagate.behind + 1).max(1)
    }

    pub fn review_path(&self) -> PathBuf {
        self.settings().project_dir.join(REVIEW_FILE)
    }

    /// The review states; an error naming line and column when `review.json` does not parse (the
    /// server then refuses to write it, so no decision is lost).
    pub fn read_review(&self) -> anyhow::Result<ReviewFile> {
        let p = self.review_path();
        match std::fs::read(&p) {
            Ok(b) => serde_json::from_slice(&b).map_err(|e| {
                anyhow::anyhow!(
                    "{}: line {} column {}: {e}; fix or remove the file (it is not overwritten while broken)",
                    p.display(),
                    e.line(),
                    e.column()
                )
            }),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(ReviewFile::default()),
            Err(e) => Err(anyhow::anyhow!("{}: {e}", p.display())),
        }
    }

    /// Stems `out/`'s run record lists as written (none when there is no record or it is unreadable).
    fn written(&self) -> BTreeSet<String> {
        match self.core.out().record() {
            Ok(Some(r)) => r.written().into_iter().map(str::to_string).collect(),
            _ => BTreeSet::new(),
        }
    }

    fn is_written(&self, index: usize) -> bool {
        match self.core.out().record() {
            Ok(Some(r)) => {
                r.frames.get(&self.scene().frames[index].stem).is_some_and(|f| f.state == FrameState::Written)
            }
            _ => false,
        }
    }

    pub fn frames(&self) -> Vec<FrameEntry> {
        // A broken review.json shows no review states here; writes of it are refused and
        // /api/project says where it is broken.
        let review = self.read_review().unwrap_or_default();
        let spacing = self.key_spacing();
        let written = self.written();
        self.scene()
            .frames
            .iter()
            .enumerate()
            .map(|(i, f)| {
                let key = self.label_path(i).is_file();
                let planes: Option<FramePlanes> = if written.contains(&f.stem) {
                    std::fs::read(self.core.out().planes_path(&f.stem))
                        .ok()
                        .and_then(|b| serde_json::from_slice(&b).ok())
                } else {
                    None
                };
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
        let f = &self.scene().frames[index];
        let image = self.scene().workspace.images_dir.join(&f.name);
        let rel = planeforge_core::settings::relative_to(&image, &self.settings().labels_dir())
            .unwrap_or_else(|| PathBuf::from(&f.name));
        LabelFile::new(&rel.to_string_lossy(), f.camera.width as u32, f.camera.height as u32)
    }

    /// Writes a frame's label file if it is still the version `if_match` names. An empty shape
    /// list removes the file (the frame is no longer a key frame).
    pub fn put_labels(&self, index: usize, if_match: Option<&str>, body: &[u8]) -> Result<String, PutError> {
        let file: LabelFile = serde_json::from_slice(body)
            .map_err(|e| PutError::Bad(format!("label file: {e} (line {}, column {})", e.line(), e.column())))?;
        check_label_limits(&file).map_err(PutError::TooLarge)?;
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
            drop(_guard);
            self.refresh_keys();
            return Ok(etag_of(None));
        }
        let bytes = serde_json::to_vec_pretty(&file).map_err(|e| PutError::Io(e.into()))?;
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| PutError::Io(anyhow::anyhow!("{}: {e}", dir.display())))?;
        }
        planeforge_core::atomic::write_atomic(&path, &bytes).map_err(|e| PutError::Io(e.into()))?;
        drop(_guard);
        // The labels decide a camera-height scale.
        self.refresh_keys();
        Ok(etag_of(Some(&bytes)))
    }

    /// Every plane labelled in any key frame, by id; label files that do not parse are skipped
    /// (GET …/labels of that frame says what is wrong with them).
    pub fn planes(&self) -> Vec<SequencePlane> {
        let mut by_id: BTreeMap<u32, SequencePlane> = BTreeMap::new();
        for i in 0..self.scene().frames.len() {
            let Ok((Some(bytes), _)) = self.read_labels(i) else { continue };
            let Ok(file) = serde_json::from_slice::<LabelFile>(&bytes) else { continue };
            for lp in planeforge_core::labels::raster::labelled_planes(&file) {
                let e = by_id.entry(lp.plane_id).or_insert_with(|| SequencePlane {
                    plane_id: lp.plane_id,
                    class: lp.class.clone(),
                    frames: Vec::new(),
                });
                e.frames.push(self.scene().frames[i].stem.clone());
            }
        }
        by_id.into_values().collect()
    }

    pub fn set_review(&self, index: usize, state: Option<&str>) -> anyhow::Result<()> {
        let _guard = self.write_lock.lock().map_err(|_| anyhow::anyhow!("write lock poisoned"))?;
        let mut review = self.read_review()?;
        let stem = self.scene().frames[index].stem.clone();
        match state {
            Some(s) => {
                review.frames.insert(stem, s.to_string());
            }
            None => {
                review.frames.remove(&stem);
            }
        }
        planeforge_core::atomic::write_json(&self.review_path(), &review)?;
        Ok(())
    }

    /// A frame's maps in metres (None: the frame has no depth map), from the cache when there.
    pub fn maps(&self, index: usize) -> anyhow::Result<Option<Arc<FrameMaps>>> {
        cached(&self.maps_cache, index, || {
            let src = self.source();
            Ok(propagate::source::load_frame(&src, index, false, self.settings().propagate.normals_from_depth)?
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

    /// Plane growing and proposals as the project's fit settings configure them.
    pub fn detect_settings(&self) -> DetectSettings {
        DetectSettings {
            max_depth_m: self.settings().fit.max_depth_m,
            seed: self.settings().fit.seed,
            ..DetectSettings::default()
        }
    }

    /// The answer for a plane found in `mask`; `fitted` is the region's fit when the plane came
    /// from one (else the mask is fitted for its statistics).
    fn answer(
        &self,
        index: usize,
        maps: &FrameMaps,
        plane_cam: &Plane,
        mask: &Mask,
        outline: bool,
        fitted: Option<RegionFit>,
    ) -> FitAnswer {
        let f = &self.scene().frames[index];
        let metric = self.metric();
        let pose = metric.clone().unwrap_or_else(|| self.labelling_metric()).pose(&f.cam_from_world);
        let world = plane_cam.to_world(&pose);
        let stats = fitted.or_else(|| {
            fit_region(mask, &maps.depth, maps.normals.as_ref(), &maps.camera, 1.0, &self.settings().fit).ok()
        });
        let (sx, sy) = (f.camera.width as f64 / maps.width() as f64, f.camera.height as f64 / maps.height() as f64);
        let polygons = if outline {
            detect::mask_to_polygons(mask)
                .into_iter()
                .map(|p| p.into_iter().map(|[x, y]| [x * sx, y * sy]).collect())
                .collect()
        } else {
            Vec::new()
        };
        FitAnswer {
            plane_cam: plane_cam.to_array(),
            plane_world: world.to_array(),
            inlier_ratio: stats.as_ref().map_or(0.0, |s| s.inlier_ratio),
            rms_m: stats.as_ref().map_or(0.0, |s| s.rms),
            // In image pixels, whatever the map's resolution.
            pixels: (mask.count() as f64 * sx * sy).round() as usize,
            polygons,
            metric: metric.is_some(),
        }
    }

    /// Click-to-fit: the plane grown from the image pixel (x, y).
    pub fn fit_seed(&self, index: usize, x: f64, y: f64) -> anyhow::Result<Option<FitAnswer>> {
        let Some(maps) = self.proposal_maps(index)? else { anyhow::bail!("the frame has no depth map") };
        let f = &self.scene().frames[index];
        let c = (x / f.camera.width as f64 * maps.width() as f64).floor();
        let r = (y / f.camera.height as f64 * maps.height() as f64).floor();
        if !(c >= 0.0 && r >= 0.0) {
            return Ok(None);
        }
        let seed = (c as usize, r as usize);
        let grown =
            detect::grow_from_seed(&maps.depth, maps.normals.as_ref(), &maps.camera, seed, &self.detect_settings());
        Ok(grown.map(|(plane, mask)| self.answer(index, &maps, &plane, &mask, true, None)))
    }

    /// The plane of polygons (image pixels) minus holes.
    pub fn fit_polygons(
        &self,
        index: usize,
        regions: Vec<Vec<[f64; 2]>>,
        holes: Vec<Vec<[f64; 2]>>,
    ) -> anyhow::Result<Result<FitAnswer, String>> {
        let Some(maps) = self.maps(index)? else { anyhow::bail!("the frame has no depth map") };
        let f = &self.scene().frames[index];
        let lp = LabelledPlane { plane_id: 0, class: String::new(), regions, holes };
        let mask = rasterise(&lp, f.camera.width as u32, f.camera.height as u32, maps.width(), maps.height());
        match fit_region(&mask, &maps.depth, maps.normals.as_ref(), &maps.camera, 1.0, &self.settings().fit) {
            Ok(fit) => {
                let plane = fit.plane_cam;
                Ok(Ok(self.answer(index, &maps, &plane, &mask, false, Some(fit))))
            }
            Err(e) => Ok(Err(e.to_string())),
        }
    }

    /// The dominant planes of a frame, largest first.
    pub fn propose(&self, index: usize, max_planes: usize) -> anyhow::Result<Vec<FitAnswer>> {
        let Some(maps) = self.proposal_maps(index)? else { anyhow::bail!("the frame has no depth map") };
        let found = detect::propose_planes(
            &maps.depth,
            maps.normals.as_ref(),
            &maps.camera,
            max_planes,
            &self.detect_settings(),
        );
        Ok(found.iter().map(|(p, m)| self.answer(index, &maps, p, m, true, None)).collect())
    }

    /// Propagates every key frame's planes to the frames `index` reaches (and `index` itself),
    /// through the same library call as `planeforge propagate --frames`, with the labels and
    /// scale as they are on disk now. Refused (nothing written) while the scale cannot be
    /// resolved or `review.json` is broken.
    pub fn propagate_from(&self, index: usize) -> anyhow::Result<serde_json::Value> {
        // Checked first: the review states of the re-propagated frames are cleared afterwards.
        self.read_review()?;
        let state = self.refresh_keys();
        if !state.keys.iter().any(|k| k.frame == index) {
            anyhow::bail!("frame {} has no labels; save it first", self.scene().frames[index].stem);
        }
        let n = self.scene().frames.len();
        let p = &self.settings().propagate;
        let lo = index.saturating_sub(p.behind);
        let hi = (index + p.ahead).min(n.saturating_sub(1));
        let targets: Vec<usize> = (lo..=hi).collect();
        let report = self.core.propagate_with(&state.keys, &state.scale, Some(&targets), &|_p| {})?;
        let mut notes = state.notes.clone();
        notes.extend(report.messages.iter().cloned());
        // A re-propagated frame is no longer accepted or rejected: it must be looked at again.
        {
            let _guard = self.write_lock.lock().map_err(|_| anyhow::anyhow!("write lock poisoned"))?;
            let mut review = self.read_review()?;
            for &t in &targets {
                if t != index {
                    review.frames.remove(&self.scene().frames[t].stem);
                }
            }
            planeforge_core::atomic::write_json(&self.review_path(), &review)?;
        }
        let metric = match &state.scale {
            ScaleState::Resolved(m) => m.clone(),
            ScaleState::Unresolved(_) => unreachable!("propagation refuses an unresolved scale"),
        };
        Ok(serde_json::json!({
            "key_frames": report.key_frames,
            "planes": report.planes,
            "frames_written": report.frames_written,
            "frames_for_review": report.frames_for_review,
            "targets": targets.iter().map(|&t| self.scene().frames[t].stem.clone()).collect::<Vec<_>>(),
            "metres_per_unit": metric.metres_per_unit,
            "scale_source": metric.source,
            "messages": notes.iter().map(|m| m.to_string()).collect::<Vec<_>>(),
        }))
    }

    /// The frame's plane records, when `out/`'s run record lists it as written.
    pub fn quality(&self, index: usize) -> Option<FramePlanes> {
        self.core.out().planes(&self.scene().frames[index].stem).ok().flatten()
    }

    /// The propagated planes of a frame as a label file of outline polygons (for "fix").
    pub fn propagated_labels(&self, index: usize) -> anyhow::Result<Option<LabelFile>> {
        let Some(q) = self.quality(index) else { return Ok(None) };
        let Some(path) = self.segmentation_path(index) else { return Ok(None) };
        let Ok(img) = image::open(path) else { return Ok(None) };
        let seg = img.to_luma8();
        let f = &self.scene().frames[index];
        let (sx, sy) = (f.camera.width as f64 / seg.width() as f64, f.camera.height as f64 / seg.height() as f64);
        let mut file = self.empty_labels(index);
        for l in &q.labels {
            let mut mask = Mask::new(seg.width() as usize, seg.height() as usize);
            for (x, y, v) in seg.enumerate_pixels() {
                if v.0[0] as u32 == l.label {
                    mask.set(y as usize, x as usize, true);
                }
            }
            let class = l.class.clone().unwrap_or_else(|| "plane".to_string());
            for poly in detect::mask_to_polygons(&mask) {
                let pts = poly.into_iter().map(|[x, y]| [x * sx, y * sy]).collect();
                let mut shape = planeforge_core::labels::Shape::region(&class, l.plane_id, pts);
                shape.source = Some("corrected".to_string());
                file.shapes.push(shape);
            }
        }
        Ok(Some(file))
    }

    /// The frame's label map file, when `out/`'s run record lists it as written.
    pub fn segmentation_path(&self, index: usize) -> Option<PathBuf> {
        self.is_written(index).then(|| self.core.out().segmentation_path(&self.scene().frames[index].stem))
    }
}

fn metres_per_unit(s: &ScaleState) -> Option<f64> {
    match s {
        ScaleState::Resolved(m) => Some(m.metres_per_unit),
        ScaleState::Unresolved(_) => None,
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
