//! `planeforge inspect`: what a COLMAP workspace or model folder holds.
use anyhow::Context;
use planeforge_colmap::{model_format, CameraModel, Format};
use planeforge_core::scene::{MapSummary, Scene, SceneOptions};
use serde::Serialize;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// A COLMAP workspace (images/, sparse/ or sparse/<n>/, optional stereo/) or a model folder
    /// holding cameras, images and points3D (.bin or .txt).
    pub path: PathBuf,
    /// Sparse sub-model to inspect (sparse/<MODEL>); default: the one with most registered images.
    #[arg(long)]
    pub model: Option<String>,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
    /// At most this many frames (spread over the sequence) are read to measure dense-map coverage.
    #[arg(long, default_value_t = 30, value_name = "N")]
    pub sample: usize,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let options = SceneOptions { model: args.model.clone(), ..SceneOptions::default() };
    let scene = Scene::open(&args.path, &options).with_context(|| format!("reading {}", args.path.display()))?;
    let summary = Summary::of(&scene, args.sample)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        summary.print();
    }
    Ok(())
}

/// Everything `inspect` reports, also used by `init`.
#[derive(Serialize)]
pub struct Summary {
    pub workspace: PathBuf,
    pub model_dir: PathBuf,
    /// "binary" or "text".
    pub model_format: &'static str,
    pub images_dir: PathBuf,
    pub cameras: Vec<CameraSummary>,
    pub registered_images: usize,
    /// Registered images whose file exists in `images_dir`.
    pub images_found: usize,
    pub first_image: Option<String>,
    pub last_image: Option<String>,
    pub points: usize,
    /// 2-D keypoints over all images, with or without a 3-D point.
    pub keypoints: usize,
    /// Track elements over all points (keypoints that see a 3-D point).
    pub observations: usize,
    pub mean_track_length: f64,
    /// Mean of the points' reprojection errors, pixels.
    pub mean_reprojection_error: f64,
    pub dense: Vec<DenseSummary>,
}

#[derive(Serialize)]
pub struct CameraSummary {
    pub id: u32,
    pub model: &'static str,
    pub width: u64,
    pub height: u64,
    pub params: Vec<f64>,
    pub param_names: Vec<&'static str>,
    /// Registered images taken with this camera.
    pub images: usize,
}

#[derive(Serialize)]
pub struct DenseSummary {
    /// "depth" or "normal".
    pub map: &'static str,
    /// "geometric" or "photometric".
    pub kind: &'static str,
    /// Frames that have this map.
    pub frames: usize,
    /// Frames whose maps were read to measure the coverage.
    pub sampled: usize,
    /// Mean share of valid pixels, percent; null when there are no maps.
    pub coverage_percent: Option<f64>,
}

impl Summary {
    pub fn of(scene: &Scene, sample: usize) -> anyhow::Result<Summary> {
        let model = &scene.model;
        let cameras = model
            .cameras
            .values()
            .map(|c| CameraSummary {
                id: c.id,
                model: c.model.name(),
                width: c.width,
                height: c.height,
                params: c.params.clone(),
                param_names: param_names(c.model),
                images: model.images.values().filter(|i| i.camera_id == c.id).count(),
            })
            .collect();
        let images_found = (0..scene.len()).filter(|&i| scene.image_path(i).is_ok_and(|p| p.is_file())).count();
        let dense = scene
            .dense_summary(sample)
            .with_context(|| format!("reading dense maps in {}", scene.workspace.root.display()))?
            .into_iter()
            .map(DenseSummary::from)
            .collect();
        Ok(Summary {
            workspace: scene.workspace.root.clone(),
            model_dir: scene.workspace.sparse_dir.clone(),
            model_format: match model_format(&scene.workspace.sparse_dir) {
                Some(Format::Binary) => "binary",
                _ => "text",
            },
            images_dir: scene.workspace.images_dir.clone(),
            cameras,
            registered_images: scene.len(),
            images_found,
            first_image: scene.frames.first().map(|f| f.name.clone()),
            last_image: scene.frames.last().map(|f| f.name.clone()),
            points: model.points3d.len(),
            keypoints: model.num_points2d(),
            observations: model.num_observations(),
            mean_track_length: model.mean_track_length(),
            mean_reprojection_error: model.mean_reprojection_error(),
            dense,
        })
    }

    pub fn print(&self) {
        println!("workspace   {}", self.workspace.display());
        println!("model       {} ({})", self.model_dir.display(), self.model_format);
        self.print_cameras();
        self.print_images();
        println!(
            "points      {} 3-D points, {} observations (mean track length {:.2}), {} keypoints",
            self.points, self.observations, self.mean_track_length, self.keypoints
        );
        println!("reproj.     {:.3} px mean reprojection error", self.mean_reprojection_error);
        self.print_dense();
    }

    pub fn print_cameras(&self) {
        for c in &self.cameras {
            let params: Vec<String> =
                c.param_names.iter().zip(&c.params).map(|(n, v)| format!("{n}={}", fmt_param(*v))).collect();
            let params =
                if params.len() == c.params.len() { params } else { c.params.iter().map(|v| fmt_param(*v)).collect() };
            println!(
                "camera {:<4} {} {}×{}  {}  ({} images)",
                c.id,
                c.model,
                c.width,
                c.height,
                params.join(" "),
                c.images
            );
        }
    }

    pub fn print_images(&self) {
        let range = match (&self.first_image, &self.last_image) {
            (Some(a), Some(b)) => format!(" ({a} … {b})"),
            _ => String::new(),
        };
        println!(
            "images      {} registered{range}, {} of them found in {}",
            self.registered_images,
            self.images_found,
            self.images_dir.display()
        );
    }

    pub fn print_dense(&self) {
        if self.dense.iter().all(|d| d.frames == 0) {
            println!("dense maps  none (no stereo/depth_maps or stereo/normal_maps)");
            return;
        }
        for d in &self.dense {
            let what = format!("{} {}", d.map, d.kind);
            match d.coverage_percent {
                Some(c) => println!(
                    "{:<22} {} of {} frames, {:.1} % valid pixels (mean over {} frames)",
                    what, d.frames, self.registered_images, c, d.sampled
                ),
                None => println!("{what:<22} none"),
            }
        }
    }

    /// The dense summary of one map type and kind.
    pub fn dense_of(&self, map: &str, kind: &str) -> Option<&DenseSummary> {
        self.dense.iter().find(|d| d.map == map && d.kind == kind)
    }
}

impl From<MapSummary> for DenseSummary {
    fn from(m: MapSummary) -> DenseSummary {
        DenseSummary {
            map: m.map.as_str(),
            kind: m.kind.as_str(),
            frames: m.count,
            sampled: m.sampled,
            coverage_percent: m.coverage.map(|c| (c * 1000.0).round() / 10.0),
        }
    }
}

fn fmt_param(v: f64) -> String {
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s.is_empty() || s == "-" {
        "0".into()
    } else {
        s.to_string()
    }
}

/// Parameter names in COLMAP's order, empty for models whose names are not listed here.
fn param_names(model: CameraModel) -> Vec<&'static str> {
    use CameraModel::*;
    let names: &[&'static str] = match model {
        SimplePinhole | SimpleFisheye => &["f", "cx", "cy"],
        Pinhole | Fisheye => &["fx", "fy", "cx", "cy"],
        SimpleRadial | SimpleRadialFisheye | SimpleDivision => &["f", "cx", "cy", "k"],
        Radial | RadialFisheye => &["f", "cx", "cy", "k1", "k2"],
        OpenCv => &["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2"],
        OpenCvFisheye => &["fx", "fy", "cx", "cy", "k1", "k2", "k3", "k4"],
        FullOpenCv => &["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"],
        Fov => &["fx", "fy", "cx", "cy", "omega"],
        ThinPrismFisheye => &["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "k4", "sx1", "sy1"],
        RadTanThinPrismFisheye => {
            &["fx", "fy", "cx", "cy", "k0", "k1", "k2", "k3", "k4", "k5", "p0", "p1", "s0", "s1", "s2", "s3"]
        }
        Division => &["fx", "fy", "cx", "cy", "k"],
        Eucm => &["fx", "fy", "cx", "cy", "alpha", "beta"],
        Equirectangular => &["w", "h"],
    };
    names.to_vec()
}
