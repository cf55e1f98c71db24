//! `planeforge bench <what>`: benchmarks that print one JSON line each, with ratios against a
//! baseline measured in the same run where there is one.
use clap::Subcommand;

mod colmap;
mod eval;
mod mvs;
mod propagate;
mod ransac;
mod synth;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    what: What,
}

#[derive(Subcommand)]
enum What {
    /// RANSAC on a point file (.npy float32 N×3): median_ms, cpu_ms, f1.
    Ransac(ransac::Args),
    /// Synthetic street generation throughput (frames/s).
    Synth(synth::Args),
    /// COLMAP model and dense-map read throughput (MB/s).
    Colmap(colmap::Args),
    /// Evaluation throughput.
    Eval(eval::Args),
    /// Propagation cost per target frame.
    Propagate(propagate::Args),
    /// Multi-view stereo on the real street: time by pass, stage and scale; accuracy against LiDAR.
    Mvs(mvs::Args),
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.what {
        What::Ransac(a) => ransac::run(a),
        What::Synth(a) => synth::run(a),
        What::Colmap(a) => colmap::run(a),
        What::Eval(a) => eval::run(a),
        What::Propagate(a) => propagate::run(a),
        What::Mvs(a) => mvs::run(a),
    }
}
