//! `planeforge synth`: a synthetic street with exact ground truth, as a COLMAP workspace and a
//! ready planeforge project.
use crate::progress;
use anyhow::{bail, Context};
use planeforge_core::synth::{self, Lens, NoisePreset, Progress, SynthConfig};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Output folder (becomes a planeforge project: colmap/, gt/, labels/, planeforge.toml).
    #[arg(long)]
    pub out: PathBuf,
    /// Number of frames.
    #[arg(long, default_value_t = 100)]
    pub frames: usize,
    /// Seed: the same seed writes byte-identical files, another seed another street.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// COLMAP-like noise of poses and dense maps: clean | colmap | hard.
    #[arg(long, default_value = "colmap")]
    pub noise: String,
    /// Label every k-th frame (frames 0, k, 2k, …) in labels/.
    #[arg(long, default_value_t = 10)]
    pub keyframe_every: usize,
    /// Move label vertices by up to this many pixels (a hurried labeller).
    #[arg(long, default_value_t = 0.0)]
    pub jitter: f64,
    #[arg(long, default_value_t = 1280)]
    pub width: usize,
    #[arg(long, default_value_t = 720)]
    pub height: usize,
    /// Focal length in pixels [default: 1000 · width / 1280].
    #[arg(long)]
    pub focal: Option<f64>,
    /// Camera model: pinhole | simple-radial (distortion rendered into the images).
    #[arg(long, default_value = "pinhole")]
    pub camera: String,
    /// SIMPLE_RADIAL coefficient k (negative = barrel).
    #[arg(long, default_value_t = -0.08, allow_hyphen_values = true)]
    pub k: f64,
    /// Frames per second of the drive.
    #[arg(long, default_value_t = 10.0)]
    pub fps: f64,
    /// Drive out and back to the start (U-turn at the far end).
    #[arg(long = "loop")]
    pub looped: bool,
    /// Metres per model unit of colmap/ [default: drawn from the seed].
    #[arg(long)]
    pub scale: Option<f64>,
    /// Skip shadow rays (faster, flatter images).
    #[arg(long)]
    pub no_shadows: bool,
    /// Replace an earlier street in --out.
    #[arg(long)]
    pub overwrite: bool,
    /// Also write a contact sheet PNG (image | planes | depth | COLMAP depth) of four frames.
    #[arg(long)]
    pub contact_sheet: Option<PathBuf>,
}

impl Args {
    pub fn config(&self) -> anyhow::Result<SynthConfig> {
        let noise = NoisePreset::parse(&self.noise)
            .with_context(|| format!("--noise {}: expected clean, colmap or hard", self.noise))?;
        let lens = match self.camera.as_str() {
            "pinhole" => Lens::Pinhole,
            "simple-radial" => Lens::SimpleRadial { k: self.k },
            other => bail!("--camera {other}: expected pinhole or simple-radial"),
        };
        Ok(SynthConfig {
            seed: self.seed,
            frames: self.frames,
            width: self.width,
            height: self.height,
            focal: self.focal,
            lens,
            fps: self.fps,
            looped: self.looped,
            noise,
            keyframe_every: self.keyframe_every,
            jitter: self.jitter,
            metres_per_unit: self.scale,
            shadows: !self.no_shadows,
            ..SynthConfig::default()
        })
    }
}

/// Generates with a progress bar; shared with `planeforge demo`.
pub fn generate_with_bar(config: &SynthConfig, out: &std::path::Path) -> anyhow::Result<synth::Summary> {
    let bar = progress::bar(config.frames as u64, "synth");
    let summary = synth::generate(config, out, &mut |p| match p {
        Progress::Started { .. } => bar.set_message("rendering"),
        Progress::Frame { done, .. } => bar.set_position(done as u64),
        Progress::Finished => bar.finish_with_message("written"),
    })
    .with_context(|| format!("generating a synthetic street in {}", out.display()))?;
    Ok(summary)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let config = args.config()?;
    let existing = ["colmap", "gt", "labels"].iter().any(|d| args.out.join(d).exists());
    if existing && !args.overwrite {
        bail!(
            "{} already holds a street (colmap/, gt/ or labels/); pass --overwrite to replace it",
            args.out.display()
        );
    }
    let summary = generate_with_bar(&config, &args.out)?;
    if let Some(path) = &args.contact_sheet {
        let n = config.frames;
        let frames: Vec<usize> = (0..4).map(|k| (k * (n - 1)) / 3).collect();
        let sheet = synth::contact::sheet(&args.out, &frames, 320)?;
        sheet.save(path).with_context(|| format!("writing {}", path.display()))?;
    }
    println!("{}", serde_json::to_string(&summary)?);
    Ok(())
}
