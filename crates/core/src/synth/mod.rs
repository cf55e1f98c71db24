//! A synthetic street with exact ground truth, written as a COLMAP workspace and a planeforge
//! project (see [`write`] for the folder layout). It stands in for real data in the demo, the
//! tests and the benchmarks, so it imitates what the pipeline sees from a car camera and from
//! COLMAP: a textured street with planar and non-planar surfaces, a drive with speed changes
//! and turns, noisy poses and dense maps at an arbitrary scale.
//!
//! Determinism: the street, drive and noise follow from `seed` alone; per-pixel randomness is
//! a hash of (seed, frame, pixel), so the same configuration writes byte-identical files.
//!
//! Pixel convention: pixel (c, r) of every image and map shows the ray through its centre
//! (c + 0.5, r + 0.5), unprojected through the camera model (COLMAP's sparse convention, also
//! used for the dense maps here; COLMAP's own fusion uses integer coordinates).
pub mod contact;
pub mod grid;
pub mod hash;
pub mod labels;
pub mod layout;
pub mod noise;
pub mod path;
pub mod prim;
pub mod render;
pub mod rig;
pub mod sparse;
pub mod texture;
pub mod write;

pub use noise::{NoiseModel, NoisePreset};
pub use render::{Frame, Sample};
pub use rig::Lens;

use crate::atomic::write_json;
use crate::error::{Error, Result};
use crate::records::{GtPlane, GtPlanes, ScaleRecord};
use crate::settings::{ScaleSettings, Settings, WorkspaceSettings};
use hash::stream;
use planeforge_colmap::{DenseMap, Pose};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::{mpsc, Mutex};
use std::time::Instant;
use write::{image_name, write_rgb_png, write_u16_png, Layout};

/// Everything that decides a synthetic street. Defaults: 100 frames of 1280×720 at 10 fps,
/// PINHOLE camera with fx ≈ 1000 px, `colmap` noise, a key frame every 10 frames.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SynthConfig {
    pub seed: u64,
    pub frames: usize,
    pub width: usize,
    pub height: usize,
    /// Focal length in pixels; default 1000 · width / 1280.
    pub focal: Option<f64>,
    #[serde(serialize_with = "ser_lens")]
    pub lens: Lens,
    pub fps: f64,
    /// Drive out and back to the start (U-turn at the far end).
    pub looped: bool,
    #[serde(serialize_with = "ser_noise")]
    pub noise: NoisePreset,
    /// Key frames (with labels) are frames 0, k, 2k, …
    pub keyframe_every: usize,
    /// Label vertex jitter, pixels.
    pub jitter: f64,
    /// Metres per model unit of `S/colmap`; default drawn from the seed.
    pub metres_per_unit: Option<f64>,
    /// Cast shadow rays (sharper images; costs time).
    pub shadows: bool,
    /// Douglas–Peucker tolerance of traced labels, pixels.
    pub simplify: f64,
    /// Smallest labelled plane part in pixels; default width·height / 2500 (at least 20).
    pub min_label_area: Option<usize>,
}

fn ser_lens<S: serde::Serializer>(l: &Lens, s: S) -> std::result::Result<S::Ok, S::Error> {
    match l {
        Lens::Pinhole => s.serialize_str("pinhole"),
        Lens::SimpleRadial { k } => s.serialize_str(&format!("simple-radial:{k}")),
    }
}

fn ser_noise<S: serde::Serializer>(n: &NoisePreset, s: S) -> std::result::Result<S::Ok, S::Error> {
    s.serialize_str(n.as_str())
}

impl Default for SynthConfig {
    fn default() -> Self {
        SynthConfig {
            seed: 1,
            frames: 100,
            width: 1280,
            height: 720,
            focal: None,
            lens: Lens::Pinhole,
            fps: 10.0,
            looped: false,
            noise: NoisePreset::Colmap,
            keyframe_every: 10,
            jitter: 0.0,
            metres_per_unit: None,
            shadows: true,
            simplify: 1.0,
            min_label_area: None,
        }
    }
}

impl SynthConfig {
    pub fn focal_px(&self) -> f64 {
        self.focal.unwrap_or(1000.0 * self.width as f64 / 1280.0)
    }

    fn check(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Invalid(m));
        if self.frames < 2 {
            return bad(format!("--frames {} must be at least 2 (points need two views)", self.frames));
        }
        if self.frames > 999_999 {
            return bad(format!("--frames {} exceeds the 6-digit image names", self.frames));
        }
        if !(self.fps > 0.0 && self.fps <= 120.0) {
            return bad(format!("--fps {} must be in (0, 120]", self.fps));
        }
        if self.keyframe_every == 0 {
            return bad("--keyframe-every must be at least 1".into());
        }
        if !(self.jitter >= 0.0 && self.jitter < 100.0) {
            return bad(format!("--jitter {} must be in [0, 100) pixels", self.jitter));
        }
        if !(self.simplify >= 0.0 && self.simplify.is_finite()) {
            return bad(format!("label simplification {} must be ≥ 0 pixels", self.simplify));
        }
        if let Some(s) = self.metres_per_unit {
            if !(s > 0.0 && s.is_finite()) {
                return bad(format!("--scale {s} must be a positive number of metres per model unit"));
            }
        }
        if let Lens::SimpleRadial { k } = self.lens {
            if !(k.abs() < 0.5) {
                return bad(format!("radial distortion k = {k} is outside (−0.5, 0.5)"));
            }
        }
        Ok(())
    }
}

/// Progress of [`generate`], reported from the calling thread.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Progress {
    /// Street, drive and sparse model are ready; `frames` frames follow.
    Started { frames: usize },
    /// `done` frames rendered (files of at most two frames still being written).
    Frame { done: usize, total: usize },
    /// Everything is on disk.
    Finished,
}

/// What [`generate`] made.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    pub frames: usize,
    pub width: usize,
    pub height: usize,
    pub planes: usize,
    pub points3d: usize,
    pub observations: usize,
    pub mean_reprojection_error_px: f64,
    pub key_frames: usize,
    pub metres_per_unit: f64,
    /// Share of all pixels per plane class, plus "non-planar" (clutter) and "sky".
    pub pixel_share: std::collections::BTreeMap<String, f64>,
    pub seconds: f64,
}

/// A prepared street: geometry, camera, true and noisy poses.
pub struct Synth {
    pub config: SynthConfig,
    pub world: render::World,
    pub rig: rig::Rig,
    pub drive: path::Drive,
    /// True metric `cam_from_world` per frame.
    pub poses: Vec<Pose>,
    /// Noisy metric `cam_from_world` per frame (the model's poses before scaling).
    pub noisy_poses: Vec<Pose>,
    pub names: Vec<String>,
    pub metres_per_unit: f64,
    pub noise: NoiseModel,
}

impl Synth {
    pub fn new(config: &SynthConfig) -> Result<Synth> {
        config.check()?;
        let rig = rig::Rig::new(config.width, config.height, config.focal_px(), config.lens)?;
        let seed = config.seed;
        // Lane centre: the middle of the driving lane inside the parking lane, fixed per street.
        let probe = layout::build(seed, layout::Extent { s_min: 0.0, s_max: 1.0 });
        let lane = (probe.half_width - probe.parking) / 2.0;
        let drive = path::Drive::new(seed, config.frames, config.fps, config.looped, lane);
        let street = layout::build(seed, drive.extent());
        if street.planes.len() >= u16::MAX as usize {
            return Err(Error::Invalid(format!(
                "the street has {} planes, more than a 16-bit segmentation holds; use fewer frames",
                street.planes.len()
            )));
        }
        let poses = drive.poses(&street.centreline);
        let noise = NoiseModel::preset(config.noise);
        let drift = noise::drift(&noise, seed, poses.len());
        let noisy_poses =
            poses.iter().enumerate().map(|(i, p)| noise::perturb_pose(p, &noise, seed, i, &drift[i])).collect();
        let metres_per_unit = config.metres_per_unit.unwrap_or_else(|| {
            let u = hash::unit(hash::mix(seed ^ 0x5ca1e));
            (0.2f64.ln() + u * (5.0f64.ln() - 0.2f64.ln())).exp()
        });
        let names = (0..config.frames).map(image_name).collect();
        let world = render::World::new(street, seed, config.shadows);
        Ok(Synth { config: config.clone(), world, rig, drive, poses, noisy_poses, names, metres_per_unit, noise })
    }

    /// Renders frame `i` with exact ground truth.
    pub fn render(&self, i: usize) -> Frame {
        render::render(&self.world, &self.rig, &self.poses[i], i, self.config.seed)
    }

    /// One pixel of frame `i`, exactly as [`Synth::render`] computes it.
    pub fn sample(&self, i: usize, col: usize, row: usize) -> Sample {
        let view = render::View::new(&self.poses[i], i, self.config.seed);
        render::sample(&self.world, &self.rig, &view, col, row)
    }

    pub fn gt_planes(&self) -> GtPlanes {
        GtPlanes {
            planes: self
                .world
                .street
                .planes
                .iter()
                .enumerate()
                .map(|(i, p)| GtPlane { id: i as u32, class: p.class.to_string(), n: [p.n.x, p.n.y, p.n.z], d: p.d })
                .collect(),
        }
    }

    pub fn is_key_frame(&self, i: usize) -> bool {
        i % self.config.keyframe_every == 0
    }

    fn trace_options(&self) -> labels::TraceOptions {
        let area = self.config.width * self.config.height;
        labels::TraceOptions {
            min_area: self.config.min_label_area.unwrap_or((area / 2500).max(20)),
            min_hole: (area / 10_000).max(8),
            simplify: self.config.simplify,
            jitter: self.config.jitter,
        }
    }
}

/// Writes the synthetic street for `config` into `out` (see [`write`] for the layout).
/// Existing generator outputs in `out` are replaced.
pub fn generate(config: &SynthConfig, out: &Path, progress: &mut dyn FnMut(Progress)) -> Result<Summary> {
    let start = Instant::now();
    let synth = Synth::new(config)?;
    let lay = Layout::new(out);
    clear_previous(&lay)?;
    lay.create_dirs()?;
    let seed = config.seed;
    let n = config.frames;

    let sparse = sparse::build(
        &synth.world,
        &synth.rig,
        &synth.names,
        &synth.poses,
        &synth.noisy_poses,
        synth.metres_per_unit,
        synth.noise.pixel,
        seed,
    )?;
    progress(Progress::Started { frames: n });

    let classes: Vec<&str> = synth.world.street.planes.iter().map(|p| p.class).collect();
    let trace_opts = synth.trace_options();
    let failure: Mutex<Option<Error>> = Mutex::new(None);
    let fail = |e: Error| {
        let mut f = failure.lock().unwrap_or_else(|p| p.into_inner());
        if f.is_none() {
            *f = Some(e);
        }
    };
    let failed = || failure.lock().map(|f| f.is_some()).unwrap_or(true);
    let mut key_frames = 0;
    let mut class_pixels = vec![0u64; classes.len() + 2];
    let (tx, rx) = mpsc::sync_channel::<FrameFiles>(2);
    let rx = Mutex::new(rx);
    std::thread::scope(|scope| {
        for _ in 0..2 {
            let rx = &rx;
            let lay = &lay;
            let classes = &classes;
            let fail = &fail;
            let synth = &synth;
            scope.spawn(move || loop {
                let job = match rx.lock() {
                    Ok(r) => r.recv(),
                    Err(_) => return,
                };
                let Ok(job) = job else { return };
                if let Err(e) = write_frame(lay, synth, classes, &trace_opts, job) {
                    fail(e);
                }
            });
        }
        for i in 0..n {
            if failed() {
                break;
            }
            let frame = synth.render(i);
            let texture = noise::texture_measure(&frame.rgb, frame.width, frame.height);
            let geo = noise::degrade(
                &frame,
                &synth.rig.rays,
                &texture,
                &synth.noise.geometric,
                stream(seed, 0x6e0, i as u64),
                synth.metres_per_unit,
            );
            let photo = noise::degrade(
                &frame,
                &synth.rig.rays,
                &texture,
                &synth.noise.photometric,
                stream(seed, 0x9407, i as u64),
                synth.metres_per_unit,
            );
            if synth.is_key_frame(i) {
                key_frames += 1;
            }
            let sky = classes.len() + 1;
            for (p, z) in frame.plane.iter().zip(&frame.depth) {
                let slot = if *p > 0 {
                    *p as usize - 1
                } else if *z > 0.0 {
                    classes.len()
                } else {
                    sky
                };
                class_pixels[slot] += 1;
            }
            if tx.send(FrameFiles { index: i, frame, geo, photo }).is_err() {
                break;
            }
            progress(Progress::Frame { done: i + 1, total: n });
        }
        drop(tx);
    });
    if let Some(e) = failure.into_inner().unwrap_or_else(|p| p.into_inner()) {
        return Err(e);
    }

    sparse.model.write_binary(&lay.sparse())?;
    sparse.model.write_text(&lay.sparse())?;
    sparse.truth.write_binary(&lay.gt_sparse())?;
    sparse.truth.write_text(&lay.gt_sparse())?;
    write_json(&lay.gt().join("planes.json"), &synth.gt_planes())?;
    write_json(&lay.gt().join("scale.json"), &ScaleRecord { metres_per_unit: synth.metres_per_unit })?;
    write_stereo_configs(&lay, &synth.names)?;
    write_json(&lay.root.join("synth.json"), config)?;
    let settings = Settings {
        project_dir: out.to_path_buf(),
        workspace: WorkspaceSettings { path: PathBuf::from("colmap"), ..WorkspaceSettings::default() },
        scale: ScaleSettings { factor: Some(synth.metres_per_unit), ..ScaleSettings::default() },
        ..Settings::default()
    };
    settings.save()?;
    progress(Progress::Finished);
    let total = (n * config.width * config.height) as f64;
    let mut pixel_share = std::collections::BTreeMap::new();
    for (slot, count) in class_pixels.iter().enumerate() {
        let name = match slot {
            s if s < classes.len() => classes[s],
            s if s == classes.len() => "non-planar",
            _ => "sky",
        };
        *pixel_share.entry(name.to_string()).or_insert(0.0) += *count as f64 / total;
    }
    Ok(Summary {
        frames: n,
        width: config.width,
        height: config.height,
        planes: synth.world.street.planes.len(),
        points3d: sparse.model.points3d.len(),
        observations: sparse.model.num_observations(),
        mean_reprojection_error_px: sparse.model.mean_reprojection_error(),
        key_frames,
        metres_per_unit: synth.metres_per_unit,
        pixel_share,
        seconds: start.elapsed().as_secs_f64(),
    })
}

struct FrameFiles {
    index: usize,
    frame: Frame,
    geo: (Vec<f32>, Vec<f32>),
    photo: (Vec<f32>, Vec<f32>),
}

fn write_frame(
    lay: &Layout,
    synth: &Synth,
    classes: &[&str],
    trace_opts: &labels::TraceOptions,
    job: FrameFiles,
) -> Result<()> {
    let FrameFiles { index, frame, geo, photo } = job;
    let name = &synth.names[index];
    let stem = name.trim_end_matches(".png");
    let (w, h) = (frame.width, frame.height);
    write_rgb_png(&lay.images().join(name), &frame.rgb, w, h)?;
    write_u16_png(&lay.gt_segmentation(stem), &frame.plane, w, h)?;
    if synth.is_key_frame(index) {
        let shapes = labels::trace(&frame.plane, w, h, classes, trace_opts, labels::key(synth.config.seed, index));
        let file = labels::label_file(&format!("../colmap/images/{name}"), w, h, index, shapes);
        file.write(&lay.label(stem))?;
    }
    let map = |c: usize, data: Vec<f32>| DenseMap { width: w, height: h, channels: c, data };
    map(1, frame.depth).write(&lay.gt_depth(name))?;
    map(3, frame.normal).write(&lay.gt_normal(name))?;
    map(1, geo.0).write(&lay.depth_map(name, "geometric"))?;
    map(3, geo.1).write(&lay.normal_map(name, "geometric"))?;
    map(1, photo.0).write(&lay.depth_map(name, "photometric"))?;
    map(3, photo.1).write(&lay.normal_map(name, "photometric"))?;
    Ok(())
}

/// `patch-match.cfg` and `fusion.cfg` as COLMAP's undistorter writes them.
fn write_stereo_configs(lay: &Layout, names: &[String]) -> Result<()> {
    let mut pm = String::new();
    let mut fusion = String::new();
    for name in names {
        pm.push_str(&format!("{name}\n__auto__, 20\n"));
        fusion.push_str(&format!("{name}\n"));
    }
    crate::atomic::write_atomic(&lay.stereo().join("patch-match.cfg"), pm.as_bytes())?;
    crate::atomic::write_atomic(&lay.stereo().join("fusion.cfg"), fusion.as_bytes())
}

/// Removes what an earlier run wrote, so a smaller rerun leaves no stale frames.
fn clear_previous(lay: &Layout) -> Result<()> {
    for d in [lay.colmap(), lay.gt(), lay.labels()] {
        if d.exists() {
            std::fs::remove_dir_all(&d).map_err(|e| Error::io(&d, e))?;
        }
    }
    Ok(())
}
