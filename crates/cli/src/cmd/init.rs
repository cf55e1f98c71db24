//! `planeforge init`: a project folder for a COLMAP workspace, made only after the workspace has
//! been read and checked.
use crate::cmd::inspect::Summary;
use anyhow::{bail, Context};
use planeforge_core::project::{Overrides, Project};
use planeforge_core::scene::{Scene, SceneOptions};
use planeforge_core::settings::{relative_to, Settings, CONFIG_FILE};
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum DepthArg {
    /// Filtered maps of COLMAP's geometric-consistency pass.
    Geometric,
    /// Maps of the first, photometric pass.
    Photometric,
}

#[derive(clap::Args)]
pub struct Args {
    /// Project folder to create: planeforge.toml, labels/, out/.
    pub project: PathBuf,
    /// COLMAP workspace: images/, sparse/ (or sparse/0, …) and optionally stereo/ with dense maps
    /// (the `dense/` folder that `planeforge sfm` writes).
    #[arg(long, value_name = "WORKSPACE")]
    pub colmap: PathBuf,
    /// Sparse sub-model to use (sparse/<NAME>); default: the one with most registered images.
    #[arg(long, value_name = "NAME")]
    pub model: Option<String>,
    /// Dense maps to prefer; the other kind fills in where the preferred one is missing.
    #[arg(long, value_enum, default_value = "geometric")]
    pub depth: DepthArg,
    /// Metres per model unit.
    #[arg(long, value_name = "F", group = "scale_source")]
    pub scale: Option<f64>,
    /// Camera height above the road in metres (scale from the road plane of the key frames).
    #[arg(long, value_name = "M", group = "scale_source")]
    pub camera_height: Option<f64>,
    /// COLMAP model folder with metric poses of the same images (scale by similarity alignment).
    #[arg(long, value_name = "FILE", group = "scale_source")]
    pub poses: Option<PathBuf>,
    /// Order frames by this timestamps file instead of the natural order of image names.
    #[arg(long, value_name = "FILE")]
    pub timestamps: Option<PathBuf>,
    /// Replace an existing planeforge.toml (labels/ and out/ are kept).
    #[arg(long)]
    pub force: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let config = args.project.join(CONFIG_FILE);
    if config.exists() && !args.force {
        bail!("{} already exists; pass --force to replace it (labels/ and out/ are kept)", config.display());
    }
    let workspace = absolute(&args.colmap).with_context(|| format!("workspace {}", args.colmap.display()))?;
    let timestamps = args.timestamps.as_deref().map(absolute).transpose().context("timestamps file")?;
    let poses = args.poses.as_deref().map(absolute).transpose().context("poses")?;
    for (flag, v) in [("--scale", args.scale), ("--camera-height", args.camera_height)] {
        if let Some(v) = v {
            if !(v.is_finite() && v > 0.0) {
                bail!("{flag} must be a positive number, got {v}");
            }
        }
    }
    let depth = match args.depth {
        DepthArg::Geometric => "geometric",
        DepthArg::Photometric => "photometric",
    };

    // Everything is checked before anything is written, so a failed init leaves nothing behind.
    let options = SceneOptions {
        model: args.model.clone(),
        depth_kind: planeforge_core::settings::parse_depth_kind(depth).ok(),
        timestamps: timestamps.clone(),
        scale: args.scale,
    };
    let scene = Scene::open(&workspace, &options).with_context(|| format!("reading {}", workspace.display()))?;
    if scene.is_empty() {
        bail!("{}: the model has no registered images", scene.workspace.sparse_dir.display());
    }
    let mut missing: Vec<&str> = Vec::new();
    for i in 0..scene.len() {
        if !scene.image_path(i)?.is_file() {
            missing.push(scene.frames[i].name.as_str());
        }
    }
    if !missing.is_empty() {
        let shown: Vec<&str> = missing.iter().take(3).copied().collect();
        bail!(
            "{}: {} of {} registered images are missing (e.g. {}); the workspace needs its images/ folder",
            scene.workspace.images_dir.display(),
            missing.len(),
            scene.len(),
            shown.join(", ")
        );
    }
    let summary = Summary::of(&scene, 50)?;

    std::fs::create_dir_all(&args.project).with_context(|| format!("creating {}", args.project.display()))?;
    let project = absolute(&args.project)?;
    let mut settings = Settings::for_project(&project);
    settings.workspace.path = stored_path(&workspace, &project);
    settings.workspace.model = args.model.clone();
    settings.workspace.depth = depth.to_string();
    settings.workspace.timestamps = timestamps.as_deref().map(|t| stored_path(t, &project));
    settings.scale.factor = args.scale;
    settings.scale.camera_height = args.camera_height;
    settings.scale.poses = poses.as_deref().map(|p| stored_path(p, &project));
    for dir in [settings.labels_dir(), settings.out_dir()] {
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    settings.save()?;
    // The file as written must lead back to the same scene, or later commands would fail.
    let reopened = Project::open(&args.project, &Overrides::none()).context("re-opening the project as written")?;
    if reopened.scene.len() != scene.len() {
        bail!(
            "{}: re-reading the project found {} frames instead of {}",
            config.display(),
            reopened.scene.len(),
            scene.len()
        );
    }

    println!("project     {}", args.project.display());
    println!("workspace   {} (stored as {})", workspace.display(), settings.workspace.path.display());
    println!("model       {} ({})", summary.model_dir.display(), summary.model_format);
    summary.print_cameras();
    println!(
        "frames      {} in {} order ({} … {}), all found in {}",
        summary.registered_images,
        if timestamps.is_some() { "timestamp" } else { "name" },
        summary.first_image.as_deref().unwrap_or("-"),
        summary.last_image.as_deref().unwrap_or("-"),
        summary.images_dir.display()
    );
    println!(
        "points      {} 3-D points, mean reprojection error {:.3} px",
        summary.points, summary.mean_reprojection_error
    );
    summary.print_dense();
    if summary.dense_of("depth", "geometric").map_or(0, |d| d.frames) == 0
        && summary.dense_of("depth", "photometric").map_or(0, |d| d.frames) == 0
    {
        println!("warning     no depth maps: planes cannot be fitted until stereo/depth_maps exists");
    }
    let scale = match (&settings.scale.factor, &settings.scale.camera_height, &settings.scale.poses) {
        (Some(f), _, _) => format!("{f} m per model unit"),
        (_, Some(h), _) => format!("from a camera height of {h} m above the road"),
        (_, _, Some(p)) => format!("from the metric poses in {}", p.display()),
        _ => "none given: 1 model unit is taken as 1 m".to_string(),
    };
    println!("scale       {scale}");
    println!("wrote       {}, labels/, out/", config.display());
    Ok(())
}

/// The path to store in planeforge.toml: relative to the project when the two share a folder
/// (so they can move together), absolute otherwise.
fn stored_path(path: &Path, project: &Path) -> PathBuf {
    relative_to(path, project).unwrap_or_else(|| path.to_path_buf())
}

fn absolute(path: &Path) -> anyhow::Result<PathBuf> {
    std::fs::canonicalize(path).with_context(|| format!("{}: not found", path.display()))
}
