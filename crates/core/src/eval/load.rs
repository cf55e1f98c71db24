//! Reading evaluation folders.
//!
//! `--pred` is laid out like `PROJECT/out`: `segmentation/<stem>.png` (8-bit, 0 = non-planar,
//! 1..N) and `planes/<stem>.json` ([`FramePlanes`], camera-frame planes in metres). A project
//! folder holding `out/` is accepted too.
//!
//! `--gt` is either the same layout, or a synthetic `gt/` folder (a synthetic street holding
//! `gt/` is accepted too): `segmentation/<stem>.png` (16-bit, global plane id + 1),
//! `planes.json` ([`GtPlanes`], world frame), `sparse/0` (true metric poses and cameras) and
//! `depth/<image name>.bin` or `depth/<stem>.bin` (COLMAP dense format, metres).
//!
//! Depth metrics need intrinsics: a `gt/` folder brings them; for an `out/`-style ground truth
//! pass a COLMAP model in [`EvalOptions::sparse`], without it ground-truth depth is unavailable
//! and only the depth-free metrics are computed (the report says so per frame).
use super::input::{FrameInput, LabelMap, Rays};
use super::report::{EvalReport, Skip};
use super::{evaluate_frame, EvalOptions};
use crate::atomic::read_json;
use crate::error::{Error, Result};
use crate::plane::Plane;
use crate::records::{FramePlanes, GtPlanes};
use nalgebra::Vector3;
use planeforge_colmap::{Camera, DepthMap, Pose, Reconstruction};
use rayon::prelude::*;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

/// Reads both folders and evaluates every frame present in both (see the module docs).
pub fn evaluate(pred_dir: &Path, gt_dir: &Path, opts: &EvalOptions) -> Result<EvalReport> {
    evaluate_with_progress(pred_dir, gt_dir, opts, &|_| {})
}

/// [`evaluate`], calling `on_frame(total)` after each frame (for a progress bar).
pub fn evaluate_with_progress(
    pred_dir: &Path,
    gt_dir: &Path,
    opts: &EvalOptions,
    on_frame: &(dyn Fn(usize) + Sync),
) -> Result<EvalReport> {
    let source = Source::open(pred_dir, gt_dir, opts)?;
    let total = source.common.len();
    let results: Vec<Result<std::result::Result<super::FrameEval, Skip>>> = source
        .common
        .par_iter()
        .map(|stem| {
            let r = source.load(stem, opts).map(|input| {
                input.and_then(|f| evaluate_frame(&f, opts).map_err(|reason| Skip { stem: stem.clone(), reason }))
            });
            on_frame(total);
            r
        })
        .collect();
    let results: Vec<_> = results.into_iter().collect::<Result<_>>()?;
    let report = EvalReport::from_results(opts.matching, results, source.missing_pred, source.missing_gt);
    if opts.strict {
        if let Some(s) = report.skipped.first() {
            return Err(Error::Invalid(format!(
                "frame {}: {} ({} frames skipped)",
                s.stem,
                s.reason,
                report.skipped.len()
            )));
        }
        if let Some(s) = report.missing_prediction.first() {
            return Err(Error::Invalid(format!(
                "{}: no prediction for ground-truth frame {s} ({} missing)",
                source.pred.display(),
                report.missing_prediction.len()
            )));
        }
        if let Some(s) = report.missing_ground_truth.first() {
            return Err(Error::Invalid(format!(
                "{}: no ground truth for predicted frame {s} ({} missing)",
                source.gt.display(),
                report.missing_ground_truth.len()
            )));
        }
    }
    Ok(report)
}

/// Loads every frame present in both folders as in-memory inputs (the benchmark times this
/// apart from the metrics). Frames that cannot be paired come back as skips.
pub fn load_frames(
    pred_dir: &Path,
    gt_dir: &Path,
    opts: &EvalOptions,
) -> Result<Vec<std::result::Result<FrameInput, Skip>>> {
    let source = Source::open(pred_dir, gt_dir, opts)?;
    source.common.par_iter().map(|stem| source.load(stem, opts)).collect()
}

/// Reads a single-channel 8- or 16-bit PNG label map.
pub fn read_label_png(path: &Path) -> Result<LabelMap> {
    let img = image::ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?
        .decode()
        .map_err(|e| Error::Image { path: path.to_path_buf(), source: e })?;
    let (w, h) = (img.width() as usize, img.height() as usize);
    let data = match img {
        image::DynamicImage::ImageLuma8(b) => b.into_raw().into_iter().map(u16::from).collect(),
        image::DynamicImage::ImageLuma16(b) => b.into_raw(),
        other => {
            return Err(Error::format(
                path,
                format!("expected a single-channel 8- or 16-bit label PNG, found {:?}", other.color()),
            ))
        }
    };
    Ok(LabelMap::new(w, h, data))
}

/// Applies [`EvalOptions::gt_plane_ids`] (to global-id maps only) and
/// [`EvalOptions::min_gt_pixels`]: the planes that do not count become non-planar.
fn restrict_gt(gt: &mut LabelMap, opts: &EvalOptions, global_ids: bool) {
    let ids = opts.gt_plane_ids.as_ref().filter(|_| global_ids);
    if ids.is_none() && opts.min_gt_pixels == 0 {
        return;
    }
    let mut count = vec![0usize; usize::from(u16::MAX) + 1];
    for &l in &gt.data {
        count[usize::from(l)] += 1;
    }
    let keep: Vec<bool> = (0..count.len())
        .map(|l| {
            l == 0 || (count[l] >= opts.min_gt_pixels.max(1) && ids.is_none_or(|ids| ids.contains(&(l as u32 - 1))))
        })
        .collect();
    for l in &mut gt.data {
        if !keep[usize::from(*l)] {
            *l = 0;
        }
    }
}

enum GtKind {
    /// `gt/`: world planes keyed by label (= id + 1), poses and cameras by image stem.
    Synthetic { planes: BTreeMap<u16, Plane>, images: HashMap<String, (Pose, u32, String)> },
    /// `out/`-style: planes per frame; cameras (by image stem) only when a model was given.
    Out { images: HashMap<String, u32> },
}

struct Source {
    pred: PathBuf,
    gt: PathBuf,
    kind: GtKind,
    cameras: BTreeMap<u32, Camera>,
    common: Vec<String>,
    missing_pred: Vec<String>,
    missing_gt: Vec<String>,
    rays: Mutex<HashMap<(u32, usize, usize), Arc<Rays>>>,
}

fn stems(dir: &Path) -> Result<BTreeSet<String>> {
    let seg = dir.join("segmentation");
    let entries = std::fs::read_dir(&seg).map_err(|e| Error::io(&seg, e))?;
    let mut out = BTreeSet::new();
    for e in entries {
        let e = e.map_err(|e| Error::io(&seg, e))?;
        let p = e.path();
        if p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")) {
            if let Some(s) = p.file_stem().and_then(|s| s.to_str()) {
                out.insert(s.to_string());
            }
        }
    }
    Ok(out)
}

fn stem_of(name: &str) -> String {
    Path::new(name).file_stem().map_or_else(|| name.to_string(), |s| s.to_string_lossy().into_owned())
}

fn plane_from(n: [f64; 3], d: f64, path: &Path, what: &str) -> Result<Plane> {
    Plane::new(Vector3::new(n[0], n[1], n[2]), d)
        .ok_or_else(|| Error::format(path, format!("{what}: normal {n:?} / offset {d} is not a plane")))
}

fn label_u16(label: u32, path: &Path) -> Result<u16> {
    u16::try_from(label).map_err(|_| Error::format(path, format!("label {label} does not fit a 16-bit label map")))
}

impl Source {
    fn open(pred_dir: &Path, gt_dir: &Path, opts: &EvalOptions) -> Result<Source> {
        let pred = if !pred_dir.join("segmentation").is_dir() && pred_dir.join("out/segmentation").is_dir() {
            pred_dir.join("out")
        } else {
            pred_dir.to_path_buf()
        };
        let gt = if !gt_dir.join("planes.json").is_file() && gt_dir.join("gt/planes.json").is_file() {
            gt_dir.join("gt")
        } else {
            gt_dir.to_path_buf()
        };
        let (kind, cameras) = if gt.join("planes.json").is_file() {
            let gp: GtPlanes = read_json(&gt.join("planes.json"))?;
            let path = gt.join("planes.json");
            let mut planes = BTreeMap::new();
            for p in &gp.planes {
                let label = label_u16(p.id + 1, &path)?;
                if planes.insert(label, plane_from(p.n, p.d, &path, &format!("plane {}", p.id))?).is_some() {
                    return Err(Error::format(&path, format!("plane id {} appears twice", p.id)));
                }
            }
            let model = Reconstruction::read(&gt.join("sparse/0"))?;
            let images = model
                .images
                .values()
                .map(|im| (stem_of(&im.name), (im.cam_from_world, im.camera_id, im.name.clone())))
                .collect();
            (GtKind::Synthetic { planes, images }, model.cameras)
        } else {
            let (images, cameras) = match &opts.sparse {
                Some(dir) => {
                    let model = Reconstruction::read(dir)?;
                    (model.images.values().map(|im| (stem_of(&im.name), im.camera_id)).collect(), model.cameras)
                }
                None => (HashMap::new(), BTreeMap::new()),
            };
            (GtKind::Out { images }, cameras)
        };
        let ps = stems(&pred)?;
        let gs = stems(&gt)?;
        if ps.intersection(&gs).next().is_none() {
            return Err(Error::Invalid(format!(
                "{} ({} frames) and {} ({} frames) have no frame stem in common under segmentation/",
                pred.display(),
                ps.len(),
                gt.display(),
                gs.len()
            )));
        }
        Ok(Source {
            common: ps.intersection(&gs).cloned().collect(),
            missing_pred: gs.difference(&ps).cloned().collect(),
            missing_gt: ps.difference(&gs).cloned().collect(),
            pred,
            gt,
            kind,
            cameras,
            rays: Mutex::new(HashMap::new()),
        })
    }

    fn rays_for(&self, camera_id: u32, w: usize, h: usize) -> Result<Option<Arc<Rays>>> {
        let Some(cam) = self.cameras.get(&camera_id) else { return Ok(None) };
        let mut cache = self.rays.lock().map_err(|_| Error::Invalid("ray cache poisoned".into()))?;
        if let Some(r) = cache.get(&(camera_id, w, h)) {
            return Ok(Some(r.clone()));
        }
        let cam = if cam.width as usize == w && cam.height as usize == h {
            cam.clone()
        } else {
            cam.scaled_to(w as u64, h as u64)
        };
        let rays = Arc::new(Rays::from_camera(&cam)?);
        cache.insert((camera_id, w, h), rays.clone());
        Ok(Some(rays))
    }

    fn frame_planes(
        dir: &Path,
        stem: &str,
    ) -> Result<std::result::Result<(FramePlanes, BTreeMap<u16, Plane>), String>> {
        let path = dir.join("planes").join(format!("{stem}.json"));
        if !path.is_file() {
            return Ok(Err(format!("{} is missing: its labels have no plane parameters", path.display())));
        }
        let fp: FramePlanes = read_json(&path)?;
        let mut planes = BTreeMap::new();
        for l in &fp.labels {
            let label = label_u16(l.label, &path)?;
            let plane = plane_from(l.n_cam, l.d_cam, &path, &format!("label {}", l.label))?;
            if planes.insert(label, plane).is_some() {
                return Err(Error::format(&path, format!("label {} appears twice", l.label)));
            }
        }
        Ok(Ok((fp, planes)))
    }

    /// One frame's input; `Ok(Err(skip))` when it cannot be paired, `Err` for unreadable files.
    fn load(&self, stem: &str, opts: &EvalOptions) -> Result<std::result::Result<FrameInput, Skip>> {
        let skip = |reason: String| Ok(Err(Skip { stem: stem.to_string(), reason }));
        let mut pred = read_label_png(&self.pred.join("segmentation").join(format!("{stem}.png")))?;
        let (fp, pred_planes) = match Self::frame_planes(&self.pred, stem)? {
            Ok(x) => x,
            Err(r) => return skip(r),
        };
        if (fp.width as usize, fp.height as usize) != (pred.width, pred.height) {
            return skip(format!(
                "predicted planes/{stem}.json says {}x{} but segmentation/{stem}.png is {}x{}",
                fp.width, fp.height, pred.width, pred.height
            ));
        }
        let mut gt = read_label_png(&self.gt.join("segmentation").join(format!("{stem}.png")))?;
        let (w, h) = (gt.width, gt.height);
        if opts.resize_pred && (pred.width, pred.height) != (w, h) {
            pred = pred.resized_nearest(w, h);
        }
        let key_distance = (!fp.quality.source_key_frames.is_empty()).then_some(fp.quality.key_distance);
        let (gt_planes, gt_depth, rays) = match &self.kind {
            GtKind::Synthetic { planes, images } => {
                let Some((pose, camera_id, name)) = images.get(stem) else {
                    return skip(format!("{}: no image with stem {stem} in sparse/0", self.gt.display()));
                };
                let cam_planes: BTreeMap<u16, Plane> = planes.iter().map(|(&l, p)| (l, p.to_cam(pose))).collect();
                let mut depth = None;
                for candidate in [format!("{name}.bin"), format!("{stem}.bin")] {
                    let path = self.gt.join("depth").join(candidate);
                    if path.is_file() {
                        let d = DepthMap::read(&path)?;
                        if (d.width(), d.height()) != (w, h) {
                            return skip(format!(
                                "{} is {}x{} but segmentation/{stem}.png is {w}x{h}",
                                path.display(),
                                d.width(),
                                d.height()
                            ));
                        }
                        let mut data = d.0.data;
                        data.truncate(w * h);
                        depth = Some(data);
                        break;
                    }
                }
                (cam_planes, depth, self.rays_for(*camera_id, w, h)?)
            }
            GtKind::Out { images } => {
                let (gfp, planes) = match Self::frame_planes(&self.gt, stem)? {
                    Ok(x) => x,
                    Err(r) => return skip(format!("ground truth: {r}")),
                };
                let cam = images.get(stem).or_else(|| images.get(&stem_of(&gfp.image))).copied();
                let rays = match cam {
                    Some(id) => self.rays_for(id, w, h)?,
                    None => None,
                };
                (planes, None, rays)
            }
        };
        if let (Some(limit), Some(depth)) = (opts.max_gt_depth, &gt_depth) {
            for (l, &z) in gt.data.iter_mut().zip(depth) {
                if f64::from(z) > limit {
                    *l = 0;
                }
            }
        }
        restrict_gt(&mut gt, opts, matches!(self.kind, GtKind::Synthetic { .. }));
        Ok(Ok(FrameInput { stem: stem.to_string(), gt, pred, gt_planes, pred_planes, gt_depth, rays, key_distance }))
    }
}
