//! `planeforge eval`: compare predicted plane maps and parameters with ground truth.
use anyhow::bail;
use anyhow::Context;
use planeforge_core::atomic::{write_atomic, write_json};
use planeforge_core::eval::{evaluate_with_progress, EvalOptions, Matching};
use planeforge_core::labels::LabelFile;
use planeforge_core::project::{Overrides, Project};
use planeforge_core::settings::CONFIG_FILE;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Compare predicted plane maps and parameters with ground truth; print the metrics of
/// spec/metrics.md (dissertation, PlaneRecover, PlaneRCNN/PlaneTR/PlaneRecTR), each named by variant.
#[derive(clap::Args)]
pub struct Args {
    /// Predictions laid out like PROJECT/out: segmentation/<stem>.png (8-bit, 0 = non-planar) and
    /// planes/<stem>.json (camera-frame planes). A project folder holding out/ works too.
    #[arg(long)]
    pub pred: PathBuf,
    /// Ground truth: the same layout, or a synthetic gt/ folder (16-bit segmentation, planes.json,
    /// sparse/0, depth/), or the synthetic street holding gt/.
    #[arg(long)]
    pub gt: PathBuf,
    /// Write every dataset number with its definition, the curves and the skipped frames as JSON.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write one CSV line of per-frame numbers per evaluated frame.
    #[arg(long)]
    pub per_frame: Option<PathBuf>,
    /// Plane matching for the dissertation's metrics: hungarian (optimal), dissertation (its
    /// greedy order) or global-greedy.
    #[arg(long, default_value = "hungarian", value_parser = parse_matching)]
    pub matching: Matching,
    /// COLMAP model with the cameras of an out/-style ground truth (depth metrics need intrinsics).
    #[arg(long)]
    pub sparse: Option<PathBuf>,
    /// Resize predicted label maps to the ground truth's size by nearest neighbour instead of
    /// skipping frames whose sizes differ.
    #[arg(long)]
    pub resize_pred: bool,
    /// Fail on any skipped or missing frame instead of counting it.
    #[arg(long)]
    pub strict: bool,
    /// Also print DICE, orientation and offset error and ABS_REL vs distance from the key frame.
    #[arg(long)]
    pub by_key_distance: bool,
    /// Count only the ground-truth planes that the key-frame label files in DIR name (a project
    /// folder means its labels/); every other plane of a synthetic gt/ is non-planar. This
    /// measures a propagation against what its key frames asked for.
    #[arg(long, value_name = "DIR")]
    pub only_labelled: Option<PathBuf>,
    /// Ground-truth planes with fewer pixels than this in a frame count as non-planar there.
    #[arg(long, value_name = "PIXELS", default_value_t = 0)]
    pub min_gt_pixels: usize,
    /// Ground-truth plane pixels farther than this many metres (by the ground-truth depth) count
    /// as non-planar, as propagation leaves them (the project's `max_depth_m`).
    #[arg(long, value_name = "METRES")]
    pub max_gt_depth: Option<f64>,
    /// Override a setting of the project given to --pred or --only-labelled (its out/ folder with
    /// `--set`-style keys, e.g. to read another workspace's frames); repeatable.
    #[arg(long = "set", value_name = "TABLE.KEY=VALUE")]
    pub set: Vec<String>,
}

/// A project folder given where a plane-map folder or a label folder is expected: opened through
/// `core::project` (None when `dir` holds no planeforge.toml).
fn open_project(dir: &Path, overrides: &Overrides) -> anyhow::Result<Option<Project>> {
    if !dir.join(CONFIG_FILE).is_file() {
        return Ok(None);
    }
    Ok(Some(Project::open(dir, overrides).with_context(|| format!("opening the project {}", dir.display()))?))
}

/// Plane ids named by the label files of `dir` (or of `dir/labels`).
fn labelled_ids(dir: &Path) -> anyhow::Result<BTreeSet<u32>> {
    let dir = if dir.join("labels").is_dir() { dir.join("labels") } else { dir.to_path_buf() };
    let mut ids = BTreeSet::new();
    let mut files = 0;
    for entry in std::fs::read_dir(&dir).with_context(|| format!("reading label folder {}", dir.display()))? {
        let path = entry.with_context(|| format!("reading label folder {}", dir.display()))?.path();
        if path.extension().is_some_and(|x| x == "json") {
            let file = LabelFile::read(&path)?;
            ids.extend(file.shapes.iter().filter_map(|s| s.plane()));
            files += 1;
        }
    }
    if ids.is_empty() {
        bail!("{}: {files} label file(s) name no plane id", dir.display());
    }
    Ok(ids)
}

fn parse_matching(s: &str) -> Result<Matching, String> {
    Matching::parse(s).ok_or_else(|| format!("unknown matching '{s}' (hungarian, dissertation, global-greedy)"))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut overrides = Overrides::none();
    overrides.assign_all(&args.set).context("--set")?;
    // A project's predictions are its out/ folder, its key labels its labels/ folder.
    let pred = match open_project(&args.pred, &overrides)? {
        Some(p) => {
            p.out().record().with_context(|| format!("reading {}", p.out().record_path().display()))?;
            p.out().path().to_path_buf()
        }
        None => args.pred.clone(),
    };
    let labelled = match args.only_labelled.as_deref() {
        Some(dir) => Some(match open_project(dir, &overrides)? {
            Some(p) => p.settings.labels_dir(),
            None => dir.to_path_buf(),
        }),
        None => None,
    };
    let opts = EvalOptions {
        matching: args.matching,
        resize_pred: args.resize_pred,
        strict: args.strict,
        sparse: args.sparse.clone(),
        gt_plane_ids: labelled.as_deref().map(labelled_ids).transpose()?,
        min_gt_pixels: args.min_gt_pixels,
        max_gt_depth: args.max_gt_depth,
    };
    if let Some(ids) = &opts.gt_plane_ids {
        println!("ground truth: the {} planes named by the key-frame labels; others count as non-planar", ids.len());
    }
    if let Some(m) = opts.max_gt_depth {
        println!("ground truth: plane pixels farther than {m} m count as non-planar");
    }
    if opts.min_gt_pixels > 0 {
        println!("ground truth: planes under {} pixels in a frame count as non-planar there", opts.min_gt_pixels);
    }
    let bar = crate::progress::bar(0, "eval");
    let report = evaluate_with_progress(&pred, &args.gt, &opts, &|total| {
        bar.set_length(total as u64);
        bar.inc(1);
    })
    .with_context(|| format!("evaluating {} against {}", args.pred.display(), args.gt.display()))?;
    bar.finish_and_clear();
    print!("{}", report.to_table());
    if args.by_key_distance || report.frames.iter().any(|f| f.key_distance.is_some()) {
        let table = report.key_distance_table();
        if table.lines().count() > 1 {
            println!("\nby distance from the key frame ({} matching)", report.matching.name());
            print!("{table}");
        }
    }
    if let Some(path) = &args.json {
        write_json(path, &report.to_json()).with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    if let Some(path) = &args.per_frame {
        write_atomic(path, report.per_frame_csv().as_bytes()).with_context(|| format!("writing {}", path.display()))?;
        println!("wrote {}", path.display());
    }
    Ok(())
}
