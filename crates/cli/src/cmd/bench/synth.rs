//! `planeforge bench synth`: generation throughput with every map written.
use planeforge_core::synth::{self, SynthConfig};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value_t = 100)]
    pub frames: usize,
    #[arg(long, default_value_t = 1280)]
    pub width: usize,
    #[arg(long, default_value_t = 720)]
    pub height: usize,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Skip shadow rays.
    #[arg(long)]
    pub no_shadows: bool,
    /// Where to write (default: a temporary folder, removed afterwards).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let config = SynthConfig {
        seed: args.seed,
        frames: args.frames,
        width: args.width,
        height: args.height,
        shadows: !args.no_shadows,
        ..SynthConfig::default()
    };
    let tmp;
    let out = match &args.out {
        Some(p) => p.clone(),
        None => {
            tmp = std::env::temp_dir().join(format!("planeforge-bench-synth-{}", std::process::id()));
            tmp.clone()
        }
    };
    let summary = synth::generate(&config, &out, &mut |_| {})?;
    let bytes = dir_size(&out);
    if args.out.is_none() {
        let _ = std::fs::remove_dir_all(&out);
    }
    let line = serde_json::json!({
        "bench": "synth",
        "frames": summary.frames,
        "width": summary.width,
        "height": summary.height,
        "shadows": config.shadows,
        "threads": rayon::current_num_threads(),
        "seconds": summary.seconds,
        "frames_per_s": summary.frames as f64 / summary.seconds,
        "megapixels_per_s": (summary.frames * summary.width * summary.height) as f64 / 1e6 / summary.seconds,
        "bytes_written": bytes,
        "planes": summary.planes,
        "points3d": summary.points3d,
    });
    println!("{line}");
    Ok(())
}

fn dir_size(dir: &std::path::Path) -> u64 {
    let mut total = 0;
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&d) else { continue };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if let Ok(m) = e.metadata() {
                total += m.len();
            }
        }
    }
    total
}
