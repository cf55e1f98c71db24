//! `planeforge export`: a propagated project as training data or interchange files.
use anyhow::{bail, Context};
use planeforge_core::export::{
    self, resize::Fit, resize::Size, sample::DepthSource, split::SplitRule, ExportOptions, Format,
};
use planeforge_core::project::Overrides;
use std::path::PathBuf;
use std::sync::Mutex;

#[derive(clap::Args)]
#[command(after_help = "\
Formats:
  planerecover  SS/FFFFFF.jpg, _depth.png (uint16 cm, 3 channels), _label.png (0/1), _cam.txt, train_<n>.txt,
                tst_<n>.txt; per test frame eval/segmentation + eval/planes (read by `planeforge eval`)
  planercnn     ScanNet layout: scans/<scene>/frames/{color,depth,pose}, annotation/{planes.npy,plane_info.npy,
                segmentation}
  planeae       train/*.npz, val/*.npz (PlaneNet keys, 20 planes max, 20 = non-planar), train.txt, val.txt
  labelme       SS/<stem>.json + image copy: plane masks as polygons, holes as role \"hole\" shapes
  coco          annotations.json (compressed RLE per plane and frame) + image copies

Several projects become sequences 00, 01, ... Default split: 10 % of the frames for testing, whole key-frame
windows at a time (seed 1).")]
pub struct Args {
    /// Propagated project folder(s); each becomes one sequence.
    #[arg(required = true)]
    pub projects: Vec<PathBuf>,
    /// planerecover, planercnn, planeae, labelme or coco.
    #[arg(long, short)]
    pub format: Format,
    /// Output folder (must be empty or missing unless --overwrite).
    #[arg(long, short)]
    pub out: PathBuf,
    /// Export size HEIGHTxWIDTH. Default: 192x320 (planerecover), 480x640 (planercnn), 192x256 (planeae),
    /// the image size (labelme, coco).
    #[arg(long)]
    pub size: Option<Size>,
    /// How the image reaches the export aspect ratio: crop (centred, square pixels kept) or stretch.
    #[arg(long, default_value = "crop")]
    pub fit: Fit,
    /// Depth source: map (COLMAP depth, holes 0) or planes (plane-induced depth on planar pixels).
    #[arg(long, default_value = "map")]
    pub depth: DepthSource,
    /// Every K-th key-frame window (or frame, with --split-frames) goes to test.
    #[arg(long, conflicts_with = "test_fraction")]
    pub test_every: Option<usize>,
    /// Share of frames for testing, chosen window by window with --seed (default 0.1; 0 = all train).
    #[arg(long)]
    pub test_fraction: Option<f64>,
    /// Seed of the --test-fraction choice.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Split single frames, even neighbours from one key-frame window.
    #[arg(long)]
    pub split_frames: bool,
    /// Size HEIGHTxWIDTH of the evaluation label maps written for test frames (default: --size).
    #[arg(long)]
    pub eval_size: Option<Size>,
    /// JPEG quality 1-100.
    #[arg(long, default_value_t = 95)]
    pub jpeg_quality: u8,
    /// Export the frames that have output instead of failing when frames in reach of a key frame
    /// have none (frames out of every key frame's reach are always left out, and counted).
    #[arg(long)]
    pub skip_missing: bool,
    /// Leave out frames whose quality record asks for review.
    #[arg(long)]
    pub skip_review: bool,
    /// Base name of the training list (default train_<n>; PlaneRecover's train.py expects train_8000).
    #[arg(long)]
    pub train_list: Option<String>,
    /// Base name of the test list (default tst_<n>).
    #[arg(long)]
    pub test_list: Option<String>,
    /// COCO: polygons for planes without holes (RLE for the others) instead of RLE everywhere.
    #[arg(long)]
    pub coco_polygons: bool,
    /// Replace the export in a non-empty output folder.
    #[arg(long)]
    pub overwrite: bool,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Override a project setting while opening each project, e.g. `--set workspace.depth=photometric`
    /// (repeatable; the keys of planeforge.toml, values in TOML syntax).
    #[arg(long = "set", value_name = "TABLE.KEY=VALUE")]
    pub set: Vec<String>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let split = match (a.test_every, a.test_fraction) {
        (Some(k), _) => SplitRule::Every(k),
        (None, Some(f)) if f == 0.0 => SplitRule::None,
        (None, Some(f)) => SplitRule::Fraction { fraction: f, seed: a.seed },
        (None, None) => SplitRule::Fraction { fraction: 0.1, seed: a.seed },
    };
    if a.coco_polygons && a.format != Format::Coco {
        bail!("--coco-polygons only applies to --format coco");
    }
    let mut overrides = Overrides::none();
    overrides.assign_all(&a.set).context("--set")?;
    let opts = ExportOptions {
        format: a.format,
        size: a.size,
        fit: a.fit,
        depth: a.depth,
        split,
        split_per_frame: a.split_frames,
        eval_size: a.eval_size,
        jpeg_quality: a.jpeg_quality,
        overwrite: a.overwrite,
        skip_missing: a.skip_missing,
        skip_review: a.skip_review,
        train_list: a.train_list,
        test_list: a.test_list,
        coco_polygons: a.coco_polygons,
        overrides,
    };
    let progress = BarProgress::default();
    let r = export::export(&a.projects, &a.out, &opts, &progress)
        .with_context(|| format!("export to {}", a.out.display()))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    let size = r.size.map_or("image size".to_string(), |s| s.to_string());
    println!(
        "{} export in {}: {} frames ({} train, {} test) from {} sequence(s) at {size}",
        r.format,
        r.out.display(),
        r.frames,
        r.train,
        r.test,
        r.sequences
    );
    if r.skipped_out_of_reach + r.skipped_by_propagation + r.skipped_missing + r.skipped_review > 0 {
        println!(
            "  left out: {} frames out of every key frame's reach, {} skipped by propagation (no usable depth), \
             {} without propagated output, {} flagged for review",
            r.skipped_out_of_reach, r.skipped_by_propagation, r.skipped_missing, r.skipped_review
        );
    }
    if matches!(a.format, Format::PlaneRecover | Format::PlaneRcnn | Format::PlaneAe) {
        let d = r.depth;
        let total = (d.valid + d.invalid).max(1) as f64;
        println!(
            "  depth: {:.1} % of pixels valid, {} without depth written as 0, {} clipped far, {} clipped near; {} frames had no depth map",
            100.0 * d.valid as f64 / total,
            d.invalid,
            d.clipped_far,
            d.clipped_near,
            r.frames_without_depth
        );
    }
    println!(
        "  {} plane instances{}; {} files",
        r.plane_instances,
        if r.planes_over_cap > 0 {
            format!(" ({} beyond the 20-plane cap became non-planar)", r.planes_over_cap)
        } else {
            String::new()
        },
        r.files
    );
    Ok(())
}

/// A library `Progress` drawn with the CLI's bar, one bar per stage.
#[derive(Default)]
pub struct BarProgress {
    bar: Mutex<Option<indicatif::ProgressBar>>,
}

impl export::Progress for BarProgress {
    fn start(&self, total: u64, what: &str) {
        if let Ok(mut b) = self.bar.lock() {
            *b = Some(crate::progress::bar(total, what));
        }
    }
    fn advance(&self, n: u64) {
        if let Ok(b) = self.bar.lock() {
            if let Some(b) = b.as_ref() {
                b.inc(n);
            }
        }
    }
    fn finish(&self) {
        if let Ok(mut b) = self.bar.lock() {
            if let Some(b) = b.take() {
                b.finish_and_clear();
            }
        }
    }
}
