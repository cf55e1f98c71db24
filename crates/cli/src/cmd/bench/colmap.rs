//! `planeforge bench colmap`: read throughput of sparse models (binary and text) and of a
//! 1920×1080 depth map, one JSON line per item. Each item is read `--repeat` times after one
//! untimed warm-up (so the files come from the page cache); the median and the fastest run (steadier
//! on a loaded machine) are reported, with the throughput of a plain `std::fs::read` of the same
//! files as the baseline and their ratio.
//! `depth_map_1920x1080_kept` keeps every map it reads, so each read lands in fresh memory (page
//! faults included), as when a scene holds all its frames' maps.
use anyhow::{bail, Context};
use planeforge_colmap::{model_format, DepthMap, Format, Reconstruction};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The PandaSet fixture, relative to the repository root.
const PANDASET: &str = "../shared/data/pandaset-002-front/colmap";

#[derive(clap::Args)]
pub struct Args {
    /// A sparse model folder (cameras, images, points3D as .bin or .txt). It is also written in the
    /// other format to a temporary folder so both readers are measured. Default: the PandaSet
    /// fixture's COLMAP-written `sparse/0` (binary) and `sparse-txt/0` (text).
    #[arg(long, value_name = "DIR")]
    pub model: Option<PathBuf>,
    /// Timed reads per item (the median is reported).
    #[arg(long, default_value_t = 10, value_name = "N")]
    pub repeat: usize,
}

/// A folder under the system temp dir, removed when dropped.
struct ScratchDir(PathBuf);

impl ScratchDir {
    fn new() -> anyhow::Result<Self> {
        let nanos =
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos()).unwrap_or(0);
        let dir = std::env::temp_dir().join(format!("planeforge-bench-colmap-{}-{nanos}", std::process::id()));
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        Ok(ScratchDir(dir))
    }
    fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for ScratchDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

const MODEL_FILES: [&str; 3] = ["cameras", "images", "points3D"];

fn model_files(dir: &Path, ext: &str) -> Vec<PathBuf> {
    MODEL_FILES.iter().map(|n| dir.join(format!("{n}.{ext}"))).collect()
}

fn total_bytes(files: &[PathBuf]) -> anyhow::Result<u64> {
    let mut n = 0;
    for f in files {
        n += std::fs::metadata(f).with_context(|| format!("reading {}", f.display()))?.len();
    }
    Ok(n)
}

/// (median, fastest) seconds of `repeat` runs of `f`, after one untimed run.
fn median_secs(repeat: usize, mut f: impl FnMut() -> anyhow::Result<()>) -> anyhow::Result<(f64, f64)> {
    f()?;
    let mut times = Vec::with_capacity(repeat);
    for _ in 0..repeat {
        let t = Instant::now();
        f()?;
        times.push(t.elapsed().as_secs_f64());
    }
    times.sort_by(f64::total_cmp);
    Ok((times[times.len() / 2], times[0]))
}

fn report(
    item: &str,
    path: &Path,
    files: &[PathBuf],
    repeat: usize,
    read: impl FnMut() -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let bytes = total_bytes(files)?;
    let (secs, best) = median_secs(repeat, read)?;
    let (raw, _) = median_secs(repeat, || {
        for f in files {
            std::hint::black_box(std::fs::read(f).with_context(|| format!("reading {}", f.display()))?);
        }
        Ok(())
    })?;
    let mb_s = bytes as f64 / 1e6 / secs;
    let raw_mb_s = bytes as f64 / 1e6 / raw;
    let line = serde_json::json!({
        "bench": "colmap",
        "item": item,
        "path": path.display().to_string(),
        "bytes": bytes,
        "repeat": repeat,
        "median_ms": secs * 1e3,
        "mb_per_s": mb_s,
        "best_ms": best * 1e3,
        "best_mb_per_s": bytes as f64 / 1e6 / best,
        "baseline": "fs::read",
        "baseline_mb_per_s": raw_mb_s,
        "ratio_to_baseline": mb_s / raw_mb_s,
    });
    // A closed pipe (`| head`) is an error to report, not a panic.
    writeln!(std::io::stdout().lock(), "{line}").context("writing to stdout")?;
    Ok(())
}

pub fn run(args: Args) -> anyhow::Result<()> {
    if args.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    let tmp = ScratchDir::new()?;
    let (bin_dir, txt_dir) = match &args.model {
        Some(dir) => {
            let rec = Reconstruction::read(dir).with_context(|| format!("reading model {}", dir.display()))?;
            match model_format(dir) {
                Some(Format::Binary) => {
                    let t = tmp.path().join("text");
                    rec.write_text(&t).context("writing the text copy")?;
                    (dir.clone(), t)
                }
                _ => {
                    let b = tmp.path().join("binary");
                    rec.write_binary(&b).context("writing the binary copy")?;
                    (b, dir.clone())
                }
            }
        }
        None => {
            let root = Path::new(PANDASET);
            if !root.is_dir() {
                bail!("{PANDASET} not found (run from the repository root, or pass --model DIR)");
            }
            (root.join("sparse/0"), root.join("sparse-txt/0"))
        }
    };

    report("model_binary", &bin_dir, &model_files(&bin_dir, "bin"), args.repeat, || {
        std::hint::black_box(Reconstruction::read_binary(&bin_dir)?);
        Ok(())
    })?;
    report("model_text", &txt_dir, &model_files(&txt_dir, "txt"), args.repeat, || {
        std::hint::black_box(Reconstruction::read_text(&txt_dir)?);
        Ok(())
    })?;

    // A synthetic depth map at the PandaSet image size: 8.3 MB of f32.
    let (w, h) = (1920usize, 1080usize);
    let data = (0..w * h).map(|i| if i % 5 == 0 { 0.0 } else { 2.0 + (i % 997) as f32 * 0.1 }).collect();
    let depth_path = tmp.path().join("50.jpg.geometric.bin");
    DepthMap::new(w, h, data).0.write(&depth_path).context("writing the synthetic depth map")?;
    report("depth_map_1920x1080", &depth_path, std::slice::from_ref(&depth_path), args.repeat, || {
        std::hint::black_box(DepthMap::read(&depth_path)?);
        Ok(())
    })?;
    // Every map kept, as a scene holding its frames' maps does: each read fills fresh memory.
    let mut kept = Vec::with_capacity(args.repeat + 1);
    report("depth_map_1920x1080_kept", &depth_path, std::slice::from_ref(&depth_path), args.repeat, || {
        kept.push(DepthMap::read(&depth_path)?);
        Ok(())
    })?;
    drop(kept);
    Ok(())
}
