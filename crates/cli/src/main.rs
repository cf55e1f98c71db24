//! The `planeforge` binary: flags → settings → library calls. Thin by design.
use clap::{Parser, Subcommand};

mod cmd;
mod progress;

/// Piecewise-planar datasets from an image sequence and its COLMAP reconstruction.
///
/// Typical flow: sfm → init → label → propagate → export → train → eval.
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
    /// Create a planeforge project for a COLMAP workspace.
    Init(cmd::init::Args),
    /// Generate a synthetic street with exact ground truth, as a COLMAP workspace and project.
    Synth(cmd::synth::Args),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => cmd::demo::run(a),
        Command::Inspect(a) => cmd::inspect::run(a),
        Command::Sfm(a) => cmd::sfm::run(a),
        Command::Init(a) => cmd::init::run(a),
        Command::Synth(a) => cmd::synth::run(a),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
