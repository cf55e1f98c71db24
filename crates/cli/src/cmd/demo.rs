//! `planeforge demo`: the whole pipeline on a synthetic street, as a list of steps run in order:
//! synth → propagate → export → preview → eval. Each step is the same code path as its
//! subcommand, driven with that subcommand's own flags, so the demo shows exactly what a user
//! gets from the commands of the README.
use crate::cmd::synth::generate_with_bar;
use anyhow::Context;
use clap::Parser;
use planeforge_core::project::{Overrides, Project};
use planeforge_core::synth::SynthConfig;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// Working folder of the demo: DIR/street (the synthetic project, its out/), DIR/export,
    /// DIR/preview and DIR/eval.json.
    #[arg(long, default_value = "planeforge-demo")]
    pub dir: PathBuf,
    /// Frames of the synthetic street (41: the key frames 0, 10, …, 40 reach every frame).
    #[arg(long, default_value_t = 41)]
    pub frames: usize,
    /// Seed of the street; the same seed gives the same bytes.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// One step of the demo: a name and what it does.
struct Step {
    name: &'static str,
    run: fn(&Args, &Path) -> anyhow::Result<()>,
}

/// The demo's street: small enough that all maps of 41 frames stay near 250 MB on disk
/// (≈ 50 bytes per pixel per frame across image, maps and ground truth).
pub fn street_config(args: &Args) -> SynthConfig {
    SynthConfig { seed: args.seed, frames: args.frames, width: 480, height: 270, ..SynthConfig::default() }
}

/// A subcommand's flags parsed from words, so a step runs with that command's defaults.
#[derive(Parser)]
struct Words<A: clap::Args> {
    #[command(flatten)]
    args: A,
}

fn parse<A: clap::Args>(words: &[&str]) -> anyhow::Result<A> {
    Ok(Words::<A>::try_parse_from(words).with_context(|| format!("demo step `{}`", words.join(" ")))?.args)
}

fn path(p: &Path) -> &str {
    p.to_str().unwrap_or(".")
}

fn synth_step(args: &Args, street: &Path) -> anyhow::Result<()> {
    let summary = generate_with_bar(&street_config(args), street)?;
    println!(
        "synth: {} frames at {}x{}, {} planes, {} points, {:.1} s → {}",
        summary.frames,
        summary.width,
        summary.height,
        summary.planes,
        summary.points3d,
        summary.seconds,
        street.display()
    );
    Ok(())
}

fn propagate_step(_: &Args, street: &Path) -> anyhow::Result<()> {
    super::propagate::run(parse(&["propagate", path(street)])?)
}

fn export_step(args: &Args, street: &Path) -> anyhow::Result<()> {
    let out = args.dir.join("export");
    super::export::run(parse(&[
        "export",
        path(street),
        "--format",
        "planerecover",
        "--out",
        path(&out),
        "--overwrite",
    ])?)
}

fn preview_step(args: &Args, street: &Path) -> anyhow::Result<()> {
    let out = args.dir.join("preview");
    super::preview::run(parse(&["preview", path(street), "--out", path(&out), "--overwrite"])?)
}

fn eval_step(args: &Args, street: &Path) -> anyhow::Result<()> {
    // Against what the key frames asked for: the planes they label, as near as the project's
    // depth limit, and no slivers under 1/2500 of the frame (the propagation tests' rule).
    let c = street_config(args);
    let min = (c.width * c.height / 2500).to_string();
    let far = Project::open(street, &Overrides::none())?.settings.fit.max_depth_m.to_string();
    let json = args.dir.join("eval.json");
    let words = [
        "eval",
        "--pred",
        path(street),
        "--gt",
        path(street),
        "--only-labelled",
        path(street),
        "--min-gt-pixels",
        &min,
        "--max-gt-depth",
        &far,
        "--by-key-distance",
        "--json",
        path(&json),
    ];
    super::eval::run(parse(&words)?)
}

const STEPS: &[Step] = &[
    Step { name: "synth", run: synth_step },
    Step { name: "propagate", run: propagate_step },
    Step { name: "export", run: export_step },
    Step { name: "preview", run: preview_step },
    Step { name: "eval", run: eval_step },
];

pub fn run(args: Args) -> anyhow::Result<()> {
    let street = args.dir.join("street");
    if street.join("planeforge.toml").exists() {
        // A street from an earlier demo is replaced as a whole; the generator refuses to mix.
        std::fs::remove_dir_all(&street).with_context(|| format!("removing the earlier demo {}", street.display()))?;
    }
    for (i, step) in STEPS.iter().enumerate() {
        eprintln!("== {}/{} {}", i + 1, STEPS.len(), step.name);
        (step.run)(&args, &street).with_context(|| format!("demo step {}", step.name))?;
    }
    Ok(())
}
