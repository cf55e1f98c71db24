//! `planeforge eval`: compare predicted plane maps and parameters with ground truth.
use anyhow::Context;
use planeforge_core::atomic::{write_atomic, write_json};
use planeforge_core::eval::{evaluate_with_progress, EvalOptions, Matching};
use std::path::PathBuf;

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
}

fn parse_matching(s: &str) -> Result<Matching, String> {
    Matching::parse(s).ok_or_else(|| format!("unknown matching '{s}' (hungarian, dissertation, global-greedy)"))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let opts = EvalOptions {
        matching: args.matching,
        resize_pred: args.resize_pred,
        strict: args.strict,
        sparse: args.sparse.clone(),
    };
    let bar = crate::progress::bar(0, "eval");
    let report = evaluate_with_progress(&args.pred, &args.gt, &opts, &|total| {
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
