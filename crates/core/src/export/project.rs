//! A propagated project as the exporters read it: the project opened through
//! [`Project::open`](crate::project::Project::open), the scale its run record says `out/` was
//! written in, and per frame `out/planes/<stem>.json` with `out/segmentation/<stem>.png`.
//! Everything that can be checked without decoding the maps is checked in [`Propagated::open`],
//! before any exporter writes a file.
use crate::error::{Error, Result};
use crate::project::{FrameState, Overrides, Project, RunRecord};
use crate::records::FramePlanes;
use crate::scene::Scene;
use crate::settings::Settings;
use image::GrayImage;
use nalgebra::Vector3;
use planeforge_colmap::{DepthMap, Pose};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// One propagated frame.
#[derive(Clone, Debug)]
pub struct PropagatedFrame {
    /// Index in the scene's sequence order.
    pub index: usize,
    pub stem: String,
    pub planes: FramePlanes,
    pub segmentation: PathBuf,
}

pub struct Propagated {
    pub dir: PathBuf,
    pub settings: Settings,
    pub scene: Scene,
    /// Metres per model unit `out/` was written in (from its run record).
    pub scale: f64,
    /// Where the scale came from (for reports).
    pub scale_source: String,
    /// The propagated frames, in sequence order.
    pub frames: Vec<PropagatedFrame>,
    /// Stems of frames left out because no key frame reaches them (the run record says so).
    pub out_of_reach: Vec<String>,
    /// Stems of frames propagation skipped, with the reason (no usable depth map, …).
    pub skipped: Vec<(String, String)>,
    /// Stems of frames without output that should have it (only with `allow_missing`): never
    /// propagated, or written by a run but missing on disk.
    pub missing: Vec<String>,
    pub record: RunRecord,
}

impl Propagated {
    /// Opens a project. Frames the run record lists as out of reach or skipped are left out (and
    /// counted); without `allow_missing`, a frame that should have output but has none is an
    /// error naming it.
    pub fn open(dir: &Path, overrides: &Overrides, allow_missing: bool) -> Result<Propagated> {
        let project = Project::open(dir, overrides)?;
        let out = project.out().clone();
        let Some(record) = out.record()? else {
            let legacy = out.path().join("planes").is_dir();
            return Err(Error::Invalid(format!(
                "{}: no run record ({}){}; run `planeforge propagate {}` first",
                dir.display(),
                out.record_path().display(),
                if legacy { ", so the files in it cannot be told apart from an older run's" } else { "" },
                dir.display()
            )));
        };
        let (scale, scale_source) = record_scale(&record, &project)?;
        let Project { settings, scene, .. } = project;
        let mut frames = Vec::new();
        let mut out_of_reach = Vec::new();
        let mut skipped = Vec::new();
        let mut missing = Vec::new();
        let mut missing_files = Vec::new();
        let mut never = 0usize;
        for f in &scene.frames {
            let entry = record.frames.get(&f.stem);
            match entry.map(|e| e.state) {
                Some(FrameState::OutOfReach) => {
                    out_of_reach.push(f.stem.clone());
                    continue;
                }
                Some(FrameState::Skipped) => {
                    let why = entry.and_then(|e| e.reason.clone()).unwrap_or_default();
                    skipped.push((f.stem.clone(), why));
                    continue;
                }
                None => {
                    never += 1;
                    missing.push(f.stem.clone());
                    continue;
                }
                Some(FrameState::Written) => {}
            }
            let pj = out.planes_path(&f.stem);
            let sp = out.segmentation_path(&f.stem);
            let (has_p, has_s) = (pj.is_file(), sp.is_file());
            if !(has_p && has_s) {
                missing.push(f.stem.clone());
                if !has_p {
                    missing_files.push(pj);
                }
                if !has_s {
                    missing_files.push(sp);
                }
                continue;
            }
            frames.push((f.index, f.stem.clone(), pj, sp));
        }
        if !missing.is_empty() && !allow_missing {
            let mut why = Vec::new();
            if !missing_files.is_empty() {
                let shown: Vec<String> = missing_files.iter().take(4).map(|p| p.display().to_string()).collect();
                why.push(format!(
                    "{} written by propagation but missing ({}{})",
                    missing.len() - never,
                    shown.join(", "),
                    if missing_files.len() > 4 { ", …" } else { "" }
                ));
            }
            if never > 0 {
                let shown: Vec<&str> =
                    missing.iter().filter(|s| !record.frames.contains_key(*s)).take(4).map(String::as_str).collect();
                why.push(format!(
                    "{never} never propagated ({}{})",
                    shown.join(", "),
                    if never > 4 { ", …" } else { "" }
                ));
            }
            return Err(Error::Invalid(format!(
                "{} of {} frames in reach of a key frame have no output: {}; propagate them again or pass --skip-missing",
                missing.len(),
                scene.len(),
                why.join("; ")
            )));
        }
        if frames.is_empty() {
            return Err(Error::Invalid(format!(
                "{}: no frame has propagated output in {} ({} out of reach, {} skipped, {} missing)",
                dir.display(),
                out.path().display(),
                out_of_reach.len(),
                skipped.len(),
                missing.len()
            )));
        }
        let mut out_frames = Vec::with_capacity(frames.len());
        for (index, stem, pj, sp) in frames {
            let planes: FramePlanes = crate::atomic::read_json(&pj)?;
            check_planes(&planes, &pj, &scene, index)?;
            let (w, h) = image::image_dimensions(&sp).map_err(|e| Error::Image { path: sp.clone(), source: e })?;
            if (w, h) != (planes.width, planes.height) {
                return Err(Error::format(
                    &sp,
                    format!("is {w}×{h} but {} says {}×{}", pj.display(), planes.width, planes.height),
                ));
            }
            out_frames.push(PropagatedFrame { index, stem, planes, segmentation: sp });
        }
        Ok(Propagated {
            dir: dir.to_path_buf(),
            settings,
            scene,
            scale,
            scale_source,
            frames: out_frames,
            out_of_reach,
            skipped,
            missing,
            record,
        })
    }

    /// The frame's label map at image resolution, checked against its planes record.
    pub fn labels(&self, frame: &PropagatedFrame) -> Result<GrayImage> {
        let path = &frame.segmentation;
        let img = image::open(path).map_err(|e| Error::Image { path: path.clone(), source: e })?;
        let gray = match img {
            image::DynamicImage::ImageLuma8(g) => g,
            other => {
                return Err(Error::format(
                    path,
                    format!("expected an 8-bit single-channel PNG, found {:?}", other.color()),
                ))
            }
        };
        let known: BTreeSet<u32> = frame.planes.labels.iter().map(|l| l.label).collect();
        for (i, &v) in gray.as_raw().iter().enumerate() {
            if v != 0 && !known.contains(&(v as u32)) {
                let w = gray.width() as usize;
                return Err(Error::format(
                    path,
                    format!(
                        "pixel (col {}, row {}) has label {v}, which out/planes/{}.json does not list",
                        i % w,
                        i / w,
                        frame.stem
                    ),
                ));
            }
        }
        Ok(gray)
    }

    /// The frame's depth in metres with the map's size; None when the frame has no depth map.
    pub fn depth_metres(&self, frame: &PropagatedFrame) -> Result<Option<DepthMap>> {
        Ok(self.scene.depth(frame.index)?.map(|mut m| {
            let s = self.scale as f32;
            for v in &mut m.0.data {
                *v = if v.is_finite() && *v > 0.0 { *v * s } else { 0.0 };
            }
            m
        }))
    }

    /// `cam_from_world` in metres: the propagated record's when present, else the model pose scaled.
    pub fn pose_metres(&self, frame: &PropagatedFrame) -> Pose {
        match frame.planes.cam_from_world {
            Some(q) => Pose::from_qt([q[0], q[1], q[2], q[3]], [q[4], q[5], q[6]]),
            None => {
                let p = self.scene.frames[frame.index].cam_from_world;
                Pose { rotation: p.rotation, translation: p.translation * self.scale }
            }
        }
    }

    pub fn camera(&self, frame: &PropagatedFrame) -> &planeforge_colmap::Camera {
        &self.scene.frames[frame.index].camera
    }

    pub fn image_path(&self, frame: &PropagatedFrame) -> Result<PathBuf> {
        self.scene.image_path(frame.index)
    }

    /// Reads the frame's image as RGB, checking its size against the camera.
    pub fn image(&self, frame: &PropagatedFrame) -> Result<image::RgbImage> {
        let path = self.image_path(frame)?;
        let img = image::open(&path).map_err(|e| Error::Image { path: path.clone(), source: e })?.to_rgb8();
        let cam = self.camera(frame);
        if (img.width() as u64, img.height() as u64) != (cam.width, cam.height) {
            return Err(Error::format(
                &path,
                format!(
                    "is {}×{} but its camera {} is {}×{}",
                    img.width(),
                    img.height(),
                    cam.id,
                    cam.width,
                    cam.height
                ),
            ));
        }
        Ok(img)
    }
}

/// The scale `out/` was written in, from its run record: one scale for every run owning a written
/// frame, and one that says how model units became metres (exported depth and planes are metric).
fn record_scale(record: &RunRecord, project: &Project) -> Result<(f64, String)> {
    let owners: BTreeSet<u64> =
        record.frames.values().filter(|f| f.state == FrameState::Written).map(|f| f.run).collect();
    let runs: Vec<_> = owners.iter().filter_map(|id| record.run(*id)).collect();
    let Some(first) = runs.first() else {
        return Ok((1.0, "no frame written".into()));
    };
    for r in &runs[1..] {
        let (a, b) = (first.scale.metres_per_unit, r.scale.metres_per_unit);
        if (a - b).abs() > 1e-12 * a.abs().max(b.abs()) || first.scale.alignment != r.scale.alignment {
            return Err(Error::Invalid(format!(
                "{}: out/ holds frames of run {} ({} m per model unit, {}) and of run {} ({} m per model unit, {}); \
                 propagate every frame again in one run",
                project.dir().display(),
                first.id,
                a,
                first.scale.source,
                r.id,
                b,
                r.scale.source
            )));
        }
    }
    if !first.scale.given {
        return Err(Error::format(
            project.settings.config_path(),
            "no [scale] was set when out/ was propagated, so depth cannot be exported in metres: set scale.factor \
             (metres per model unit; 1.0 for a metric workspace), scale.camera_height or scale.poses, then propagate \
             again",
        ));
    }
    let from = if runs.len() == 1 {
        format!("{} (run {})", first.scale.source, first.id)
    } else {
        format!(
            "{} (runs {})",
            first.scale.source,
            runs.iter().map(|r| r.id.to_string()).collect::<Vec<_>>().join(", ")
        )
    };
    Ok((first.scale.metres_per_unit, from))
}

fn check_planes(p: &FramePlanes, path: &Path, scene: &Scene, index: usize) -> Result<()> {
    let cam = &scene.frames[index].camera;
    if (p.width as u64, p.height as u64) != (cam.width, cam.height) {
        return Err(Error::format(
            path,
            format!("size {}×{} differs from the image's {}×{}", p.width, p.height, cam.width, cam.height),
        ));
    }
    let mut seen = BTreeSet::new();
    for (i, l) in p.labels.iter().enumerate() {
        if !(1..=255).contains(&l.label) || !seen.insert(l.label) {
            return Err(Error::format(path, format!("labels[{i}]: label {} is not a unique value 1..=255", l.label)));
        }
        let n = Vector3::from(l.n_cam);
        if !(n.norm() > 0.5) || !l.d_cam.is_finite() || !(Vector3::from(l.n_world).norm() > 0.5) {
            return Err(Error::format(
                path,
                format!("labels[{i}] (label {}): plane is not a unit normal and offset", l.label),
            ));
        }
    }
    Ok(())
}
