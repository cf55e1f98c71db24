//! `planeforge demo`: the whole pipeline on a synthetic street, as a list of steps run in order.
use crate::cmd::synth::generate_with_bar;
use planeforge_core::synth::SynthConfig;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// Working folder of the demo (the street is written to DIR/street).
    #[arg(long, default_value = "planeforge-demo")]
    pub dir: PathBuf,
    /// Frames of the synthetic street.
    #[arg(long, default_value_t = 40)]
    pub frames: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// One step of the demo: a name and what it does.
struct Step {
    name: &'static str,
    run: fn(&Args, &Path) -> anyhow::Result<()>,
}

/// The demo's street: small enough that all maps of 40 frames stay near 250 MB on disk
/// (≈ 50 bytes per pixel per frame across image, maps and ground truth).
pub fn street_config(args: &Args) -> SynthConfig {
    SynthConfig { seed: args.seed, frames: args.frames, width: 480, height: 270, ..SynthConfig::default() }
}

fn synth_step(args: &Args, street: &Path) -> anyhow::Result<()> {
    let summary = generate_with_bar(&street_config(args), street)?;
    println!(
        "synth: {} frames, {} planes, {} points, {:.1} s → {}",
        summary.frames,
        summary.planes,
        summary.points3d,
        summary.seconds,
        street.display()
    );
    Ok(())
}

const STEPS: &[Step] = &[Step { name: "synth", run: synth_step }];

pub fn run(args: Args) -> anyhow::Result<()> {
    let street = args.dir.join("street");
    for step in STEPS {
        eprintln!("== {}", step.name);
        (step.run)(&args, &street)?;
    }
    Ok(())
}
