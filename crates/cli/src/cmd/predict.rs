//! `planeforge predict`: plane maps, plane parameters and depth from a trained run, written as an
//! `out/`-style folder that `planeforge eval --pred` reads.
//!
//! ```text
//! OUT/segmentation/<stem>.png   u8 at the network's input size: 0 = non-planar, 1..5 = planes
//! OUT/planes/<stem>.json        FramePlanes: per label its camera-frame plane (n·X + d = 0, metres)
//! OUT/depth/<stem>.png          uint16 cm, each planar pixel's plane depth (when intrinsics are known)
//! ```
use anyhow::{bail, Context};
use image::imageops;
use planeforge_core::project::OutDir;
use planeforge_net::data::{image_input, parse_cam, Export, Split};
use planeforge_net::device::{device, Backend};
use planeforge_net::predict::{predict, PredictionWriter};
use planeforge_net::run::open_trained;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// A run folder written by `planeforge train`.
    #[arg(long, value_name = "RUN")]
    pub model: PathBuf,
    /// A folder of images (.jpg/.png). Each is resized to the run's input size; a
    /// `<stem>_cam.txt` beside it (or --cam) gives the intrinsics for depth.
    #[arg(long, value_name = "DIR", conflicts_with = "data", required_unless_present = "data")]
    pub images: Option<PathBuf>,
    /// A PlaneRecover export: predicts its test list (`tst_<n>.txt`), or --split train.
    #[arg(long, value_name = "EXPORT")]
    pub data: Option<PathBuf>,
    #[arg(long, default_value = "test", value_parser = ["test", "train"])]
    pub split: String,
    /// Intrinsics for every image of --images, a PlaneRecover `_cam.txt`, at the images' own size.
    #[arg(long, value_name = "FILE")]
    pub cam: Option<PathBuf>,
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// cpu (flex), cuda or wgpu (binaries built with `--features cuda` / `--features gpu`).
    #[arg(long, default_value = "cpu")]
    pub backend: String,
}

fn read_cam(path: &Path) -> anyhow::Result<[f32; 4]> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(parse_cam(path, &text)?)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let backend: Backend = args.backend.parse()?;
    let dev = device(backend)?;
    let (info, model) = open_trained(&args.model, &dev).with_context(|| format!("opening {}", args.model.display()))?;
    let (h, w) = (info.height, info.width);
    let mut written = 0usize;
    let writer = PredictionWriter::new(&OutDir::new(&args.out))?;
    if let Some(data) = &args.data {
        let split = if args.split == "train" { Split::Train } else { Split::Test };
        let export = Export::open(data, split).with_context(|| format!("checking the export {}", data.display()))?;
        if (export.width, export.height) != (w, h) {
            bail!("the export is {}×{} but the run was trained at {w}×{h}", export.width, export.height);
        }
        let bar = crate::progress::bar(export.len() as u64, "predict");
        for (i, s) in export.samples.iter().enumerate() {
            let d = export.load(i)?;
            let pred = predict(&model, image_input(&d.rgb, h, w, &dev));
            let name = format!("{}/{}.jpg", s.folder, s.frame);
            writer.write(i, &s.stem(), &name, &pred, Some(d.k))?;
            written += 1;
            bar.inc(1);
        }
        bar.finish();
    } else if let Some(dir) = &args.images {
        let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
            .with_context(|| format!("reading {}", dir.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                let ext = p.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
                matches!(ext.as_str(), "jpg" | "jpeg" | "png")
                    && !p.to_string_lossy().ends_with("_depth.png")
                    && !p.to_string_lossy().ends_with("_label.png")
            })
            .collect();
        files.sort();
        if files.is_empty() {
            bail!("{}: no .jpg or .png images", dir.display());
        }
        let shared_cam = args.cam.as_deref().map(read_cam).transpose()?;
        let bar = crate::progress::bar(files.len() as u64, "predict");
        for (i, f) in files.iter().enumerate() {
            let img = image::open(f).with_context(|| format!("reading {}", f.display()))?.into_rgb8();
            let (iw, ih) = (img.width() as f32, img.height() as f32);
            let resized = if (img.width() as usize, img.height() as usize) == (w, h) {
                img
            } else {
                imageops::resize(&img, w as u32, h as u32, imageops::FilterType::Triangle)
            };
            let stem = f.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            let own_cam = f.with_file_name(format!("{stem}_cam.txt"));
            let k = if own_cam.is_file() { Some(read_cam(&own_cam)?) } else { shared_cam };
            // Intrinsics follow the resize (integer pixel grid, as PlaneRecover's).
            let k = k.map(|k| {
                let (sx, sy) = (w as f32 / iw, h as f32 / ih);
                [k[0] * sx, k[1] * sy, k[2] * sx, k[3] * sy]
            });
            let pred = predict(&model, image_input(resized.as_raw(), h, w, &dev));
            let name = f.file_name().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
            writer.write(i, &stem, &name, &pred, k)?;
            written += 1;
            bar.inc(1);
        }
        bar.finish();
    }
    println!("wrote {written} predictions to {} (segmentation/, planes/, depth/)", args.out.display());
    Ok(())
}
