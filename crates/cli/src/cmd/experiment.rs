//! `planeforge experiment retrain`: the dissertation's re-training experiment (chapter 5.1,
//! Table 5.1) on synthetic streets; flags → [`RetrainOptions`] → the library → the table.
use anyhow::Context;
use indicatif::ProgressBar;
use planeforge_net::device::{device, Backend};
use planeforge_net::experiment::retrain::{retrain, RetrainOptions};
use planeforge_net::experiment::Progress;
use planeforge_net::train::Schedule;
use std::path::PathBuf;
use std::sync::Mutex;

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

#[derive(clap::Subcommand)]
pub enum What {
    /// Pre-train on one synthetic street, fine-tune on another's propagated labels, and compare
    /// both on its held-out frames (the dissertation's Table 5.1), once per street seed.
    Retrain(RetrainArgs),
}

#[derive(clap::Args, Clone)]
pub struct RetrainArgs {
    /// Output folder (one sub-folder per seed with its streets, exports, runs and predictions;
    /// the table on top).
    #[arg(long, default_value = "retrain")]
    pub out: PathBuf,
    /// The full-size experiment (192×320, the published network, long training): for a GPU.
    #[arg(long)]
    pub gpu_size: bool,
    /// cpu (flex), cuda or wgpu (binaries built with `--features cuda` / `--features gpu`).
    #[arg(long, default_value = "cpu")]
    pub backend: String,
    /// Street seeds, comma-separated: street A is generated from each seed, street B from seed + 1.
    #[arg(long, default_value = "1,2,3", value_delimiter = ',')]
    pub seeds: Vec<u64>,
    /// Override the number of frames of street A of the chosen size.
    #[arg(long, value_name = "N")]
    pub frames_a: Option<usize>,
    /// Override the number of frames of street B of the chosen size.
    #[arg(long, value_name = "N")]
    pub frames_b: Option<usize>,
    /// Hold out every N-th key-frame window of street B for testing [CPU size: 4, GPU size: 10].
    #[arg(long, value_name = "N")]
    pub test_every: Option<usize>,
    /// Override the pre-training steps of the chosen size.
    #[arg(long)]
    pub pretrain_steps: Option<u64>,
    /// Override the fine-tuning steps of the chosen size.
    #[arg(long)]
    pub finetune_steps: Option<u64>,
    /// Override the pre-training learning rate of the chosen size.
    #[arg(long)]
    pub lr: Option<f64>,
    /// Override the fine-tuning learning rate of the chosen size.
    #[arg(long)]
    pub finetune_lr: Option<f64>,
    /// Depth of street B's training export: `planes` (each labelled pixel gets the depth of its
    /// propagated plane, the map elsewhere) or `map` (the COLMAP-like map with its holes and noise).
    #[arg(long, default_value = "planes")]
    pub depth: String,
    /// Mask pixels without depth in the loss while fine-tuning (PlaneRecover has no mask).
    #[arg(long)]
    pub mask_invalid: bool,
    /// Pre-train from PlaneRecover's zero-bias plane head instead of axis-aligned starting planes.
    #[arg(long)]
    pub no_plane_prior: bool,
    /// Scale of the plane head's output [PlaneRecover: 0.01].
    #[arg(long, value_name = "S")]
    pub plane_scale: Option<f64>,
    /// Weight of the loss's best-plane assignment terms in both trainings (`train --assign`)
    /// [default: 1; 0 = PlaneRecover's loss].
    #[arg(long, value_name = "W")]
    pub assign: Option<f64>,
    /// Learning-rate schedule of both trainings: constant (PlaneRecover) or cosine (half a cosine
    /// down to 5 % of the rate at the last step).
    #[arg(long, value_name = "NAME", value_parser = ["constant", "cosine"])]
    pub lr_schedule: Option<String>,
    /// Mirror half of the training batches left to right (PlaneRecover has no flips).
    #[arg(long, value_name = "BOOL")]
    pub flip: Option<bool>,
    /// Redo every stage instead of reusing finished ones.
    #[arg(long)]
    pub fresh: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.what {
        What::Retrain(a) => run_retrain(&a),
    }
}

/// Stage lines and one progress bar at a time on stderr.
struct Bars(Mutex<Option<ProgressBar>>);

impl Progress for Bars {
    fn stage(&self, name: &str) {
        eprintln!("== {name}");
    }
    fn stage_done(&self, name: &str, seconds: f64) {
        eprintln!("   {name}: {seconds:.1} s");
    }
    fn start(&self, what: &str, total: u64) {
        if let Ok(mut b) = self.0.lock() {
            if let Some(old) = b.take() {
                old.finish_and_clear();
            }
            *b = Some(crate::progress::bar(total, what));
        }
    }
    fn advance(&self, done: u64, message: &str) {
        if let Ok(b) = self.0.lock() {
            if let Some(b) = b.as_ref() {
                b.set_position(done);
                if !message.is_empty() {
                    b.set_message(message.to_string());
                }
            }
        }
    }
    fn finish(&self) {
        if let Ok(mut b) = self.0.lock() {
            if let Some(b) = b.take() {
                b.finish();
            }
        }
    }
    fn note(&self, message: &str) {
        eprintln!("   {message}");
    }
}

fn run_retrain(a: &RetrainArgs) -> anyhow::Result<()> {
    let options = RetrainOptions {
        out: a.out.clone(),
        gpu_size: a.gpu_size,
        seeds: a.seeds.clone(),
        frames_a: a.frames_a,
        frames_b: a.frames_b,
        test_every: a.test_every,
        pretrain_steps: a.pretrain_steps,
        finetune_steps: a.finetune_steps,
        lr: a.lr,
        finetune_lr: a.finetune_lr,
        depth_b: a.depth.parse().map_err(|e: String| anyhow::anyhow!("--depth: {e}"))?,
        mask_invalid: a.mask_invalid,
        plane_prior: !a.no_plane_prior,
        plane_scale: a.plane_scale,
        assign: a.assign,
        schedule: a.lr_schedule.as_deref().map(|s| match s {
            "cosine" => Schedule::Cosine { warmup: 0, final_fraction: 0.05 },
            _ => Schedule::Constant,
        }),
        flip: a.flip,
        fresh: a.fresh,
    };
    let dev = device(a.backend.parse::<Backend>()?)?;
    let report = retrain(&options, &dev, &Bars(Mutex::new(None)))
        .with_context(|| format!("the re-training experiment in {}", a.out.display()))?;
    println!("{}", report.table());
    print!("{}", report.verdict());
    println!("{:.0} s in all; {}", report.seconds, a.out.join("table.md").display());
    Ok(())
}
