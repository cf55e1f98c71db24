//! The `planeforge` binary: flags → settings → library calls. Thin by design.
use clap::{Parser, Subcommand};

mod cmd;
mod progress;

/// Piecewise-planar datasets from an image sequence and its COLMAP reconstruction.
///
/// Typical flow: sfm (→ mvs) → init → label → propagate → export → train → eval.
/// `planeforge demo` runs the whole flow on a synthetic street.
#[derive(Parser)]
#[command(name = "planeforge", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run the whole pipeline on a synthetic street and print its accuracy.
    Demo(cmd::demo::Args),
    /// Summarise a COLMAP workspace or model folder.
    Inspect(cmd::inspect::Args),
    /// Run COLMAP on a folder of images (known intrinsics, sequential matching).
    Sfm(cmd::sfm::Args),
    /// Dense depth and normal maps on the CPU (our own multi-view stereo) for a COLMAP workspace.
    Mvs(cmd::mvs::Args),
    /// Create a planeforge project for a COLMAP workspace.
    Init(cmd::init::Args),
    /// Generate a synthetic street with exact ground truth, as a COLMAP workspace and project.
    Synth(cmd::synth::Args),
    /// Serve the labelling and review UI in the browser.
    Label(cmd::label::Args),
    /// Fit the key frames' planes and propagate them to every frame.
    Propagate(cmd::propagate::Args),
    /// Export a propagated project as training data (planerecover, planercnn, labelme, coco).
    Export(cmd::export::Args),
    /// Write side-by-side previews and an HTML report of a propagated project.
    Preview(cmd::preview::Args),
    /// Write the 3-D planes and camera frusta as a PLY mesh.
    Mesh(cmd::mesh::Args),
    /// Log a project to a Rerun recording (cargo feature `rerun`).
    View(cmd::view::Args),
    /// Compare predicted plane maps and parameters with ground truth.
    Eval(cmd::eval::Args),
    /// Train the PlaneRecover network on an exported dataset.
    Train(cmd::train::Args),
    /// Predict plane maps and parameters with a trained network.
    Predict(cmd::predict::Args),
    /// Reproducible experiments (the dissertation's re-training).
    Experiment(cmd::experiment::Args),
    /// Many sequences from one manifest, on this machine or as a Slurm job array.
    Batch(cmd::batch::Args),
    /// Benchmarks printing JSON lines (ransac, synth, colmap, eval, propagate, mvs).
    Bench(cmd::bench::Args),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => cmd::demo::run(a),
        Command::Inspect(a) => cmd::inspect::run(a),
        Command::Sfm(a) => cmd::sfm::run(a),
        Command::Mvs(a) => cmd::mvs::run(a),
        Command::Init(a) => cmd::init::run(a),
        Command::Synth(a) => cmd::synth::run(a),
        Command::Label(a) => cmd::label::run(a),
        Command::Propagate(a) => cmd::propagate::run(a),
        Command::Export(a) => cmd::export::run(a),
        Command::Preview(a) => cmd::preview::run(a),
        Command::Mesh(a) => cmd::mesh::run(a),
        Command::View(a) => cmd::view::run(a),
        Command::Eval(a) => cmd::eval::run(a),
        Command::Train(a) => cmd::train::run(a),
        Command::Predict(a) => cmd::predict::run(a),
        Command::Experiment(a) => cmd::experiment::run(a),
        Command::Batch(a) => cmd::batch::run(a),
        Command::Bench(a) => cmd::bench::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
