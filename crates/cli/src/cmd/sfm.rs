//! `planeforge sfm`: COLMAP's command-line program run with the recipe for a car's image sequence
//! (known intrinsics shared by all images, sequential matching, forward-motion-friendly mapper
//! initialisation, undistortion, dense stereo: COLMAP's where it has CUDA, planeforge's own
//! (`planeforge mvs`, CPU) where it has not).
//!
//! COLMAP is always started directly with an argument list, never through a shell, so paths and
//! values reach it unchanged whatever characters they hold.
use crate::progress;
use anyhow::{bail, Context};
use planeforge_colmap::{Reconstruction, Workspace};
use std::ffi::OsString;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum CameraModelArg {
    /// fx, fy, cx, cy: undistorted images.
    #[value(name = "PINHOLE")]
    Pinhole,
    /// f, cx, cy, k: one radial distortion term.
    #[value(name = "SIMPLE_RADIAL")]
    SimpleRadial,
}

impl CameraModelArg {
    fn colmap_name(self) -> &'static str {
        match self {
            CameraModelArg::Pinhole => "PINHOLE",
            CameraModelArg::SimpleRadial => "SIMPLE_RADIAL",
        }
    }
    fn param_names(self) -> &'static str {
        match self {
            CameraModelArg::Pinhole => "fx,fy,cx,cy",
            CameraModelArg::SimpleRadial => "f,cx,cy,k",
        }
    }
}

/// Which multi-view stereo makes the dense maps.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum MvsArg {
    /// COLMAP's patch_match_stereo and stereo_fusion (needs COLMAP built with CUDA).
    Colmap,
    /// planeforge's own PatchMatch stereo on the CPU (`planeforge mvs`).
    Planeforge,
}

#[derive(clap::Args)]
pub struct Args {
    /// Folder of the sequence's images (all of them are used, sub-folders included).
    #[arg(long, value_name = "DIR")]
    pub images: PathBuf,
    /// Folder for COLMAP's output: database.db, sparse/<n>/, dense/ (undistorted workspace for
    /// `planeforge init`), logs/<step>.log.
    #[arg(long, value_name = "DIR")]
    pub workspace: PathBuf,
    /// Camera model shared by all images.
    #[arg(long, value_enum, ignore_case = true, default_value = "PINHOLE")]
    pub camera_model: CameraModelArg,
    /// Known intrinsics in pixels, comma separated (PINHOLE: fx,fy,cx,cy; SIMPLE_RADIAL: f,cx,cy,k).
    /// They stay fixed during bundle adjustment. Without them COLMAP estimates and refines them.
    #[arg(long, value_name = "P,P,...", value_delimiter = ',', allow_negative_numbers = true)]
    pub camera_params: Option<Vec<f64>>,
    /// Each image is matched with this many following images (plus quadratically spaced ones).
    #[arg(long, default_value_t = 30, value_name = "N")]
    pub overlap: u32,
    /// Also match images that look alike (revisited places); needs --vocab-tree.
    #[arg(long, requires = "vocab_tree")]
    pub loop_detection: bool,
    /// COLMAP vocabulary tree file for --loop-detection.
    #[arg(long, value_name = "FILE")]
    pub vocab_tree: Option<PathBuf>,
    /// Largest image side used for feature extraction (and for dense maps with --dense);
    /// COLMAP's default is 3200.
    #[arg(long, value_name = "N")]
    pub max_image_size: Option<u32>,
    /// Most SIFT features per image; COLMAP's default is 8192.
    #[arg(long, value_name = "N")]
    pub max_features: Option<u32>,
    /// Also compute depth and normal maps: COLMAP's patch-match stereo and fusion where COLMAP has
    /// CUDA, planeforge's own multi-view stereo on the CPU where it has not (see --mvs).
    #[arg(long)]
    pub dense: bool,
    /// Which stereo makes the dense maps [default: colmap with CUDA, else planeforge]; implies --dense.
    #[arg(long, value_enum, value_name = "WHICH")]
    pub mvs: Option<MvsArg>,
    /// The COLMAP program to run.
    #[arg(long, value_name = "PATH", default_value = "colmap")]
    pub colmap: PathBuf,
    /// Remove an earlier run's database.db, sparse/, dense/ and logs/ in the workspace first.
    #[arg(long)]
    pub force: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let num_images = check_inputs(&args)?;
    let ws = &args.workspace;
    prepare_workspace(ws, args.force)?;
    let logs = ws.join("logs");
    let database = ws.join("database.db");
    let sparse = ws.join("sparse");
    let dense = ws.join("dense");
    std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
    std::fs::create_dir_all(&sparse).with_context(|| format!("creating {}", sparse.display()))?;

    let colmap = Colmap { program: args.colmap.clone(), logs: logs.clone() };
    let dense_engine = if args.dense || args.mvs.is_some() {
        let cuda = colmap.has_cuda()?;
        match args.mvs {
            Some(MvsArg::Colmap) if !cuda => bail!(
                "--mvs colmap: COLMAP ({}) was built without CUDA and cannot compute depth maps; use --mvs planeforge",
                args.colmap.display()
            ),
            Some(m) => Some(m),
            None => Some(if cuda { MvsArg::Colmap } else { MvsArg::Planeforge }),
        }
    } else {
        None
    };
    let want_dense = dense_engine == Some(MvsArg::Colmap);
    let total = match dense_engine {
        Some(MvsArg::Colmap) => 6,
        Some(MvsArg::Planeforge) => 5,
        None => 4,
    };
    let fixed = args.camera_params.is_some();

    let mut extract = vec![
        arg("--database_path"),
        database.clone().into(),
        arg("--image_path"),
        args.images.clone().into(),
        arg("--ImageReader.camera_model"),
        arg(args.camera_model.colmap_name()),
        arg("--ImageReader.single_camera"),
        arg("1"),
        arg("--SiftExtraction.use_gpu"),
        arg("0"),
    ];
    if let Some(p) = &args.camera_params {
        let joined: Vec<String> = p.iter().map(f64::to_string).collect();
        extract.extend([arg("--ImageReader.camera_params"), arg(&joined.join(","))]);
    }
    if let Some(n) = args.max_image_size {
        extract.extend([arg("--SiftExtraction.max_image_size"), arg(&n.to_string())]);
    }
    if let Some(n) = args.max_features {
        extract.extend([arg("--SiftExtraction.max_num_features"), arg(&n.to_string())]);
    }
    colmap.step(1, total, "feature_extractor", &extract)?;

    let mut matching = vec![
        arg("--database_path"),
        database.clone().into(),
        arg("--SiftMatching.use_gpu"),
        arg("0"),
        arg("--SequentialMatching.overlap"),
        arg(&args.overlap.to_string()),
        arg("--SequentialMatching.quadratic_overlap"),
        arg("1"),
    ];
    if args.loop_detection {
        if let Some(tree) = &args.vocab_tree {
            matching.extend([
                arg("--SequentialMatching.loop_detection"),
                arg("1"),
                arg("--SequentialMatching.vocab_tree_path"),
                tree.clone().into(),
            ]);
        }
    }
    colmap.step(2, total, "sequential_matcher", &matching)?;

    // COLMAP's defaults (forward motion ≤ 0.95, triangulation angle ≥ 16°) reject every initial
    // pair of a car driving straight ahead.
    let mut mapper = vec![
        arg("--database_path"),
        database.clone().into(),
        arg("--image_path"),
        args.images.clone().into(),
        arg("--output_path"),
        sparse.clone().into(),
        arg("--Mapper.init_max_forward_motion"),
        arg("1.0"),
        arg("--Mapper.init_min_tri_angle"),
        arg("4"),
    ];
    if fixed {
        for flag in ["focal_length", "principal_point", "extra_params"] {
            mapper.extend([arg(&format!("--Mapper.ba_refine_{flag}")), arg("0")]);
        }
    }
    colmap.step(3, total, "mapper", &mapper)?;

    let found = Workspace::discover(ws, None).map_err(|_| {
        anyhow::anyhow!(
            "COLMAP's mapper reconstructed no model from {num_images} images (see {}): too few matches, or no \
             initial image pair",
            logs.join("mapper.log").display()
        )
    })?;
    let model_dir = found.sparse_dir;
    let model = Reconstruction::read(&model_dir)?;
    let sub_models = std::fs::read_dir(&sparse).map(|d| d.filter_map(|e| e.ok()).filter(|e| e.path().is_dir()).count());

    colmap.step(
        4,
        total,
        "image_undistorter",
        &[
            arg("--image_path"),
            args.images.clone().into(),
            arg("--input_path"),
            model_dir.clone().into(),
            arg("--output_path"),
            dense.clone().into(),
            arg("--output_type"),
            arg("COLMAP"),
        ],
    )?;

    if want_dense {
        let mut stereo = vec![
            arg("--workspace_path"),
            dense.clone().into(),
            arg("--workspace_format"),
            arg("COLMAP"),
            arg("--PatchMatchStereo.geom_consistency"),
            arg("true"),
        ];
        if let Some(n) = args.max_image_size {
            stereo.extend([arg("--PatchMatchStereo.max_image_size"), arg(&n.to_string())]);
        }
        colmap.step(5, total, "patch_match_stereo", &stereo)?;
        colmap.step(
            6,
            total,
            "stereo_fusion",
            &[
                arg("--workspace_path"),
                dense.clone().into(),
                arg("--workspace_format"),
                arg("COLMAP"),
                arg("--input_type"),
                arg("geometric"),
                arg("--output_path"),
                dense.join("fused.ply").into(),
            ],
        )?;
    }

    let mut ours = None;
    if dense_engine == Some(MvsArg::Planeforge) {
        let started = Instant::now();
        let opts =
            planeforge_mvs::Options { max_image_size: args.max_image_size, ..planeforge_mvs::Options::default() };
        let report = crate::cmd::mvs::compute(&dense, &opts, &planeforge_mvs::Request::default(), None)?;
        eprintln!("[5/5] {:<20} done in {:.1} s", "planeforge mvs", started.elapsed().as_secs_f64());
        ours = Some(report);
    }

    println!(
        "registered  {} of {num_images} images, {} points, {:.3} px mean reprojection error, mean track length {:.2}",
        model.images.len(),
        model.points3d.len(),
        model.mean_reprojection_error(),
        model.mean_track_length()
    );
    match sub_models {
        Ok(n) if n > 1 => println!("sparse      {} (the largest of {n} models)", model_dir.display()),
        _ => println!("sparse      {}", model_dir.display()),
    }
    if model.images.len() < num_images {
        println!(
            "warning     {} images were not registered: try a larger --overlap, more --max-features or a larger \
             --max-image-size",
            num_images - model.images.len()
        );
    }
    if want_dense {
        println!(
            "dense       {} (depth and normal maps in stereo/ by COLMAP's patch-match stereo, fused.ply)",
            dense.display()
        );
    } else if let Some(report) = &ours {
        println!("dense       {} (depth and normal maps in stereo/ by planeforge mvs, CPU)", dense.display());
        for line in crate::cmd::mvs::pass_lines(report) {
            println!("  {line}");
        }
    } else {
        println!(
            "dense       {} (undistorted images and model, no depth maps; --dense computes them)",
            dense.display()
        );
    }
    println!("logs        {}", logs.display());
    println!("next        planeforge init PROJECT --colmap {}", dense.display());
    Ok(())
}

fn arg(s: &str) -> OsString {
    OsString::from(s)
}

/// Checks what can be checked before COLMAP starts; returns the number of images.
fn check_inputs(args: &Args) -> anyhow::Result<usize> {
    if !args.images.is_dir() {
        bail!("{}: image folder not found", args.images.display());
    }
    let n = count_images(&args.images).with_context(|| format!("listing {}", args.images.display()))?;
    if n < 2 {
        bail!(
            "{}: found {n} images (jpg, png, tif, bmp); structure from motion needs at least 2",
            args.images.display()
        );
    }
    if let Some(p) = &args.camera_params {
        let want = 4;
        if p.len() != want {
            bail!(
                "--camera-params: {} takes {want} values ({}), got {}",
                args.camera_model.colmap_name(),
                args.camera_model.param_names(),
                p.len()
            );
        }
        let focal_count = if args.camera_model == CameraModelArg::Pinhole { 2 } else { 1 };
        if p.iter().any(|v| !v.is_finite()) || p[..focal_count].iter().any(|f| *f <= 0.0) {
            bail!("--camera-params: focal lengths must be positive and every value finite, got {p:?}");
        }
    }
    if let Some(tree) = &args.vocab_tree {
        if !tree.is_file() {
            bail!("{}: vocabulary tree not found", tree.display());
        }
    }
    if args.overlap == 0 {
        bail!("--overlap must be at least 1");
    }
    Ok(n)
}

fn count_images(dir: &Path) -> std::io::Result<usize> {
    let mut n = 0;
    for entry in std::fs::read_dir(dir)? {
        let path = entry?.path();
        if path.is_dir() {
            n += count_images(&path)?;
        } else if is_image(&path) {
            n += 1;
        }
    }
    Ok(n)
}

fn is_image(path: &Path) -> bool {
    let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    matches!(ext.as_str(), "jpg" | "jpeg" | "png" | "tif" | "tiff" | "bmp" | "ppm" | "pgm")
}

/// An earlier run's results would mix with this one's (the database keeps old features, the mapper
/// adds models beside old ones), so they are removed only when asked.
fn prepare_workspace(ws: &Path, force: bool) -> anyhow::Result<()> {
    let earlier: Vec<PathBuf> =
        ["database.db", "sparse", "dense", "logs"].iter().map(|n| ws.join(n)).filter(|p| p.exists()).collect();
    if earlier.is_empty() {
        return std::fs::create_dir_all(ws).with_context(|| format!("creating {}", ws.display()));
    }
    if !force {
        bail!(
            "{} already holds a reconstruction ({}); pass --force to replace it",
            ws.display(),
            earlier.iter().filter_map(|p| p.file_name()).map(|n| n.to_string_lossy()).collect::<Vec<_>>().join(", ")
        );
    }
    for p in earlier {
        let r = if p.is_dir() { std::fs::remove_dir_all(&p) } else { std::fs::remove_file(&p) };
        r.with_context(|| format!("removing {}", p.display()))?;
    }
    for extra in ["database.db-shm", "database.db-wal"] {
        let _ = std::fs::remove_file(ws.join(extra));
    }
    Ok(())
}

struct Colmap {
    program: PathBuf,
    logs: PathBuf,
}

impl Colmap {
    fn command(&self) -> Command {
        let mut cmd = Command::new(&self.program);
        // Headless machines have no display; COLMAP's Qt parts must not look for one.
        cmd.env("QT_QPA_PLATFORM", "offscreen").stdin(Stdio::null());
        cmd
    }

    fn not_found(&self, e: std::io::Error) -> anyhow::Error {
        if e.kind() == std::io::ErrorKind::NotFound {
            anyhow::anyhow!(
                "COLMAP not found as `{}`: install it (Debian/Ubuntu: apt-get install colmap) or pass --colmap PATH",
                self.program.display()
            )
        } else {
            anyhow::anyhow!("starting {}: {e}", self.program.display())
        }
    }

    /// COLMAP builds without CUDA refuse patch-match stereo, even its help text.
    fn has_cuda(&self) -> anyhow::Result<bool> {
        let out = self
            .command()
            .args(["patch_match_stereo", "-h"])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .output()
            .map_err(|e| self.not_found(e))?;
        let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        Ok(!text.contains("requires CUDA"))
    }

    /// Runs one COLMAP command with its output in `logs/<step>.log`, showing a spinner with the
    /// latest line meanwhile.
    fn step(&self, k: usize, total: usize, step: &str, args: &[OsString]) -> anyhow::Result<()> {
        let log_path = self.logs.join(format!("{step}.log"));
        let mut log = File::create(&log_path).with_context(|| format!("creating {}", log_path.display()))?;
        let shown: Vec<String> = args.iter().map(|a| a.to_string_lossy().into_owned()).collect();
        writeln!(log, "$ {} {step} {}", self.program.display(), shown.join(" "))
            .with_context(|| format!("writing {}", log_path.display()))?;
        let out = log.try_clone().with_context(|| format!("opening {}", log_path.display()))?;
        let err = log.try_clone().with_context(|| format!("opening {}", log_path.display()))?;
        let started = Instant::now();
        let mut child =
            self.command().arg(step).args(args).stdout(out).stderr(err).spawn().map_err(|e| self.not_found(e))?;

        let pb = progress::spinner(&format!("[{k}/{total}] {step}"));
        let mut tail = LogTail::new(&log_path);
        let status: ExitStatus = loop {
            if let Some(status) = child.try_wait().with_context(|| format!("waiting for COLMAP {step}"))? {
                break status;
            }
            if let Some(line) = tail.latest() {
                pb.set_message(line);
            }
            std::thread::sleep(Duration::from_millis(200));
        };
        pb.finish_and_clear();
        let secs = started.elapsed().as_secs_f64();
        if !status.success() {
            let last = last_lines(&log_path, 12);
            bail!(
                "COLMAP {step} failed ({}) after {secs:.1} s; last lines of {}:\n{}",
                describe(status),
                log_path.display(),
                last.iter().map(|l| format!("  {l}")).collect::<Vec<_>>().join("\n")
            );
        }
        eprintln!("[{k}/{total}] {step:<20} done in {secs:.1} s");
        Ok(())
    }
}

fn describe(status: ExitStatus) -> String {
    if let Some(code) = status.code() {
        return format!("exit code {code}");
    }
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        if let Some(sig) = status.signal() {
            return format!("killed by signal {sig}");
        }
    }
    "abnormal exit".into()
}

/// Follows a growing log file and reports its newest non-empty line.
struct LogTail {
    file: Option<File>,
    pending: String,
}

impl LogTail {
    fn new(path: &Path) -> LogTail {
        let mut file = File::open(path).ok();
        if let Some(f) = file.as_mut() {
            let _ = f.seek(SeekFrom::End(0));
        }
        LogTail { file, pending: String::new() }
    }

    fn latest(&mut self) -> Option<String> {
        let f = self.file.as_mut()?;
        let mut buf = Vec::new();
        f.read_to_end(&mut buf).ok()?;
        if buf.is_empty() {
            return None;
        }
        self.pending.push_str(&String::from_utf8_lossy(&buf));
        let complete = self.pending.rfind(['\n', '\r'])?;
        let line = self.pending[..complete].lines().rev().map(str::trim).find(|l| !l.is_empty()).map(|l| {
            let mut l = l.to_string();
            if l.len() > 100 {
                let cut = (0..=100).rev().find(|&i| l.is_char_boundary(i)).unwrap_or(0);
                l.truncate(cut);
            }
            l
        });
        self.pending = self.pending[complete + 1..].to_string();
        line
    }
}

fn last_lines(path: &Path, n: usize) -> Vec<String> {
    let text = std::fs::read(path).map(|b| String::from_utf8_lossy(&b).into_owned()).unwrap_or_default();
    let lines: Vec<&str> = text.lines().map(str::trim_end).filter(|l| !l.trim().is_empty()).collect();
    lines[lines.len().saturating_sub(n)..].iter().map(|l| l.to_string()).collect()
}
