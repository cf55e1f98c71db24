//! A propagated project as the exporters read it: settings, scene, metric scale and, per frame,
//! `out/planes/<stem>.json` with `out/segmentation/<stem>.png`. Everything that can be checked
//! without decoding the maps is checked in [`Propagated::open`], before any exporter writes a file.
use crate::error::{Error, Result};
use crate::records::{FramePlanes, ScaleRecord};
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
    /// Metres per model unit.
    pub scale: f64,
    /// Where the scale came from (for reports).
    pub scale_source: String,
    /// The propagated frames, in sequence order.
    pub frames: Vec<PropagatedFrame>,
    /// Stems of scene frames without propagated output (only with `allow_missing`).
    pub missing: Vec<String>,
}

impl Propagated {
    /// Opens a project. Without `allow_missing`, a frame lacking either output file is an error
    /// that names the first missing files.
    pub fn open(dir: &Path, allow_missing: bool) -> Result<Propagated> {
        let settings = Settings::load(dir)?;
        let scene = settings.open_scene()?;
        let (scale, scale_source) = resolve_scale(&settings, &scene)?;
        let planes_dir = settings.out_dir().join("planes");
        let seg_dir = settings.out_dir().join("segmentation");
        let mut frames = Vec::new();
        let mut missing = Vec::new();
        let mut missing_files = Vec::new();
        for f in &scene.frames {
            let pj = planes_dir.join(format!("{}.json", f.stem));
            let sp = seg_dir.join(format!("{}.png", f.stem));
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
        if frames.is_empty() {
            return Err(Error::Invalid(format!(
                "{}: no frame has propagated output in {} (run `planeforge propagate {}` first)",
                dir.display(),
                settings.out_dir().display(),
                dir.display()
            )));
        }
        if !missing.is_empty() && !allow_missing {
            let shown: Vec<String> = missing_files.iter().take(4).map(|p| p.display().to_string()).collect();
            return Err(Error::Invalid(format!(
                "{} of {} frames are not propagated (missing {}{}); propagate them or pass --skip-missing",
                missing.len(),
                scene.len(),
                shown.join(", "),
                if missing_files.len() > 4 { ", …" } else { "" }
            )));
        }
        let mut out = Vec::with_capacity(frames.len());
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
            out.push(PropagatedFrame { index, stem, planes, segmentation: sp });
        }
        Ok(Propagated { dir: dir.to_path_buf(), settings, scene, scale, scale_source, frames: out, missing })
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

    pub fn image_path(&self, frame: &PropagatedFrame) -> PathBuf {
        self.scene.image_path(frame.index)
    }

    /// Reads the frame's image as RGB, checking its size against the camera.
    pub fn image(&self, frame: &PropagatedFrame) -> Result<image::RgbImage> {
        let path = self.image_path(frame);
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

/// Metres per model unit of the project, and where it came from. A project must say how its
/// units become metres: exported depth and planes are metric.
pub fn resolve_scale(settings: &Settings, scene: &Scene) -> Result<(f64, String)> {
    let cfg = settings.project_dir.join(crate::settings::CONFIG_FILE);
    if let Some(f) = settings.scale.factor {
        return Ok((f, format!("[scale] factor = {f}")));
    }
    let how = if settings.scale.camera_height.is_some() {
        "camera_height"
    } else if settings.scale.poses.is_some() {
        "poses"
    } else {
        return Err(Error::format(
            &cfg,
            "no [scale] is set, so depth cannot be exported in metres: set scale.factor (metres per model \
             unit; 1.0 for a metric workspace), scale.camera_height or scale.poses",
        ));
    };
    // camera_height / poses are resolved by propagation, which records the result.
    let record = settings.out_dir().join("scale.json");
    if record.is_file() {
        let r: ScaleRecord = crate::atomic::read_json(&record)?;
        if r.metres_per_unit.is_finite() && r.metres_per_unit > 0.0 {
            return Ok((r.metres_per_unit, format!("{} ([scale] {how})", record.display())));
        }
        return Err(Error::format(&record, format!("metres_per_unit {} is not positive", r.metres_per_unit)));
    }
    if scene.scale != 1.0 {
        return Ok((scene.scale, format!("scene ([scale] {how})")));
    }
    // Fall back to the metric poses the propagation wrote: distance between two far-apart cameras.
    if let Some(s) = scale_from_records(settings, scene) {
        return Ok((s, format!("metric poses in out/planes ([scale] {how})")));
    }
    Err(Error::format(
        &cfg,
        format!(
            "[scale] {how} is set but no resolved scale was found ({} is missing); run propagation",
            record.display()
        ),
    ))
}

fn scale_from_records(settings: &Settings, scene: &Scene) -> Option<f64> {
    let dir = settings.out_dir().join("planes");
    let read = |i: usize| -> Option<(Vector3<f64>, Vector3<f64>)> {
        let f = &scene.frames[i];
        let fp: FramePlanes = crate::atomic::read_json(&dir.join(format!("{}.json", f.stem))).ok()?;
        let q = fp.cam_from_world?;
        let metric = Pose::from_qt([q[0], q[1], q[2], q[3]], [q[4], q[5], q[6]]).center().coords;
        Some((f.cam_from_world.center().coords, metric))
    };
    // The first and last frames with a metric pose: the longest baseline.
    let a = (0..scene.len()).find_map(read)?;
    let b = (0..scene.len()).rev().find_map(read)?;
    let model = (a.0 - b.0).norm();
    let metric = (a.1 - b.1).norm();
    (model > 1e-9 && metric > 0.0).then(|| metric / model)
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
