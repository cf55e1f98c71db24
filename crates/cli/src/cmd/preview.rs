//! `planeforge preview`: side-by-side frame pictures, a contact sheet and an HTML quality report.
use super::export::BarProgress;
use anyhow::Context;
use planeforge_core::export::preview::{self, PreviewOptions};
use planeforge_core::project::Overrides;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Propagated project folder.
    pub project: PathBuf,
    /// Output folder: frames/<stem>.png, contact_sheet.png, index.html.
    #[arg(long, short)]
    pub out: PathBuf,
    /// Width of each of the three panels (image | planes | depth), pixels.
    #[arg(long, default_value_t = 400)]
    pub panel_width: u32,
    /// Nearest and farthest depth of the (logarithmic) depth colour scale, metres.
    #[arg(long, default_value = "1,80", value_parser = parse_range)]
    pub depth_range: (f64, f64),
    /// Frames on the contact sheet (spread over the sequence).
    #[arg(long, default_value_t = 24)]
    pub sheet_frames: usize,
    /// Columns of the contact sheet.
    #[arg(long, default_value_t = 4)]
    pub sheet_columns: u32,
    /// Replace a previous preview in a non-empty output folder.
    #[arg(long)]
    pub overwrite: bool,
    /// Override a project setting while opening it, e.g. `--set workspace.depth=photometric`
    /// (repeatable; the keys of planeforge.toml, values in TOML syntax).
    #[arg(long = "set", value_name = "TABLE.KEY=VALUE")]
    pub set: Vec<String>,
}

fn parse_range(s: &str) -> Result<(f64, f64), String> {
    let (a, b) = s.split_once(',').ok_or_else(|| format!("{s:?} is not NEAR,FAR"))?;
    let (a, b): (f64, f64) = (
        a.trim().parse().map_err(|_| format!("{a:?} is not a number"))?,
        b.trim().parse().map_err(|_| format!("{b:?} is not a number"))?,
    );
    if !(a > 0.0 && b > a) {
        return Err(format!("depth range {s}: need 0 < NEAR < FAR"));
    }
    Ok((a, b))
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let mut overrides = Overrides::none();
    overrides.assign_all(&a.set).context("--set")?;
    let opts = PreviewOptions {
        panel_width: a.panel_width,
        depth_near: a.depth_range.0,
        depth_far: a.depth_range.1,
        sheet_columns: a.sheet_columns,
        sheet_frames: a.sheet_frames,
        overwrite: a.overwrite,
        overrides,
    };
    let r = preview::preview(&a.project, &a.out, &opts, &BarProgress::default())
        .with_context(|| format!("preview of {} into {}", a.project.display(), a.out.display()))?;
    println!(
        "preview of {} frames ({} flagged for review, {} out of reach or skipped, {} not propagated) in {}: open {}",
        r.frames,
        r.flagged,
        r.left_out,
        r.missing,
        a.out.display(),
        a.out.join("index.html").display()
    );
    Ok(())
}
