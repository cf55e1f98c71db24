//! `planeforge bench mvs`: the multi-view stereo on the PandaSet fixture's real street (960×540
//! images, true poses with the real SfM's points), timed by pass, stage and scale, and measured
//! against the LiDAR depth in the same run: the floor (sparse points interpolated), the
//! photometric maps and the geometric maps, with the planar prior on and off. Also the NCC inner
//! loop's eight lanes against the same cost in plain scalar code. Prints a table on stderr and
//! one JSON line per measurement on stdout.
use anyhow::{bail, Context};
use planeforge_colmap::MapKind;
use planeforge_mvs::eval::{evaluate, Maps, Summary};
use planeforge_mvs::image::{Gray, Sampler};
use planeforge_mvs::ncc::{cost1, cost8, Hyp8, Lanes, RefPatch, Window};
use planeforge_mvs::view::{Intrinsics, SourceView};
use planeforge_mvs::{Options, Pass, Request, Stereo};
use std::path::{Path, PathBuf};
use std::time::Instant;
use wide::f32x8;

#[derive(clap::Args)]
pub struct Args {
    /// The PandaSet fixture (images in gt/images, the model in mvs-eval/sparse/0, LiDAR in gt/).
    #[arg(long, default_value = "../shared/data/pandaset-002-front")]
    pandaset: PathBuf,
    /// Frames to compute (the geometric pass uses the sources among them).
    #[arg(long, default_value = "50..79")]
    frames: String,
    /// Frames to evaluate [default: those computed].
    #[arg(long)]
    eval: Option<String>,
    /// Largest side of the maps.
    #[arg(long)]
    max_image_size: Option<u32>,
    /// Source views per frame.
    #[arg(long, default_value_t = Options::default().sources)]
    sources: usize,
    /// Only with the planar prior (skip the run without it).
    #[arg(long)]
    prior_only: bool,
    /// Only the NCC inner-loop measurement.
    #[arg(long)]
    ncc_only: bool,
    /// Keep the computed workspaces here instead of a temporary folder.
    #[arg(long)]
    keep: Option<PathBuf>,
}

fn cpu_s() -> f64 {
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: getrusage only writes the struct it is given.
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return f64::NAN;
    }
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
}

/// CPU time of the calling thread: the NCC loops run on one thread, so this is their cost
/// whatever the neighbours on a shared machine do to the wall clock.
fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    if unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) } != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

fn load_avg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().next().unwrap_or("?").to_string())
        .unwrap_or_default()
}

/// A workspace over the fixture: images and the mvs-eval model by symbolic link.
fn workspace(fixture: &Path, dir: &Path) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir.join("sparse")).with_context(|| format!("creating {}", dir.display()))?;
    let link = |from: PathBuf, to: PathBuf| -> anyhow::Result<()> {
        if !to.exists() {
            std::os::unix::fs::symlink(&from, &to).with_context(|| format!("linking {}", to.display()))?;
        }
        Ok(())
    };
    link(fixture.join("gt/images").canonicalize()?, dir.join("images"))?;
    for n in ["cameras.txt", "images.txt", "points3D.txt"] {
        link(fixture.join("mvs-eval/sparse/0").join(n).canonicalize()?, dir.join("sparse").join(n))?;
    }
    Ok(())
}

fn row(label: &str, s: &Summary) -> String {
    format!(
        "| {label} | {:.3} | {:.3} | {:.1} | {:.1} | {:.1} | {:.3} | {:.3} | {:.3} | {:.3} ({:.3}) |",
        s.coverage,
        s.abs_rel,
        100.0 * s.within1,
        100.0 * s.within2,
        100.0 * s.within5,
        s.completeness,
        s.road_coverage,
        s.building_coverage,
        s.normals_counting,
        s.normals_estimated
    )
}

fn json(maps: &str, prior: Option<bool>, s: &Summary) -> serde_json::Value {
    serde_json::json!({
        "bench": "mvs_accuracy", "maps": maps, "planar_prior": prior, "pixels": s.pixels,
        "coverage": s.coverage, "abs_rel": s.abs_rel, "within_1pct": s.within1, "within_2pct": s.within2,
        "within_5pct": s.within5, "completeness_5pct": s.completeness, "road_coverage": s.road_coverage,
        "building_coverage": s.building_coverage, "normals_10deg": s.normals_counting,
        "normals_10deg_of_estimated": s.normals_estimated,
        "completeness_by_depth": {"3-10": s.bins[0][1], "10-20": s.bins[1][1], "20-40": s.bins[2][1]},
    })
}

/// The NCC cost of one source view for the same pixels and planes: eight lanes against scalar.
fn ncc_ratio(fixture: &Path) -> anyhow::Result<serde_json::Value> {
    let path = fixture.join("gt/images/65.jpg");
    let other = fixture.join("gt/images/63.jpg");
    let (a, b) = (Gray::load(&path, 960, 540)?, Gray::load(&other, 960, 540)?);
    let k = Intrinsics { fx: 985.0, fy: 985.0, cx: 485.0, cy: 241.6 };
    let sampler = Sampler::new(&b);
    // A source 1 m behind and 0.2 m to the side; a plane 15 m ahead, slightly slanted.
    let ident = planeforge_colmap::Pose::identity();
    let src = planeforge_colmap::Pose::from_qt([1.0, 0.0, 0.0, 0.0], [0.2, 0.0, 1.0]);
    let view = SourceView::new(&ident, &src, k, &sampler, None);
    let win = Window::new(5, 2, 5.0, 0.2);
    let n = [0.05f32, -0.2, -0.978];
    let rows: Vec<usize> = (100..440).step_by(4).collect();
    let cols: Vec<usize> = (16..944).collect();
    // Four planes per pixel, as a visit evaluates several hypotheses against one reference window.
    let depths = [12.0f32, 15.0, 18.0, 21.0];
    let t = thread_cpu_s();
    let mut acc = 0f64;
    let mut evals = 0usize;
    let mut patch_s = 0.0;
    for &r in &rows {
        for ch in cols.chunks_exact(8) {
            let cs: [usize; 8] = ch.try_into().unwrap();
            let lanes = Lanes::new(cs, r, &k);
            let tp = thread_cpu_s();
            let patch = RefPatch::new(&win, &a, &lanes);
            patch_s += thread_cpu_s() - tp;
            for &d in &depths {
                let hyp = Hyp8 { d: f32x8::splat(d), n: n.map(f32x8::splat) };
                acc += cost8(&win, &patch, &k, &lanes, &hyp, &view).photo.reduce_add() as f64;
                evals += 8;
            }
        }
    }
    let lanes_s = thread_cpu_s() - t;
    let t = thread_cpu_s();
    let mut acc1 = 0f64;
    for &r in &rows {
        for &c in cols.iter().take(cols.len() / 8 * 8) {
            for &d in &depths {
                acc1 += cost1(&win, &a, &k, c, r, d, n, &view) as f64;
            }
        }
    }
    let scalar_s = thread_cpu_s() - t;
    let e = evals as f64;
    Ok(serde_json::json!({
        "bench": "mvs_ncc", "evaluations": evals, "samples_per_window": win.len(),
        "lanes_cpu_ns_per_pixel": lanes_s / e * 1e9, "of_which_reference_window_ns": patch_s / e * 1e9,
        "scalar_cpu_ns_per_pixel": scalar_s / e * 1e9,
        "speedup": scalar_s / lanes_s, "mean_cost_lanes": acc / e, "mean_cost_scalar": acc1 / e,
    }))
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let fixture = &args.pandaset;
    if !fixture.join("mvs-eval/sparse/0").is_dir() || !fixture.join("gt/stereo/depth_maps").is_dir() {
        bail!("{}: not the PandaSet fixture (expected mvs-eval/sparse/0 and gt/stereo/depth_maps)", fixture.display());
    }
    let ncc = ncc_ratio(fixture)?;
    if args.ncc_only {
        println!("{ncc}");
        return Ok(());
    }
    eprintln!(
        "NCC inner loop (one thread, CPU time): {:.0} ns per pixel, plane and view in eight lanes, {:.0} ns scalar ({:.2}× faster)",
        ncc["lanes_cpu_ns_per_pixel"].as_f64().unwrap_or(0.0),
        ncc["scalar_cpu_ns_per_pixel"].as_f64().unwrap_or(0.0),
        ncc["speedup"].as_f64().unwrap_or(0.0)
    );
    println!("{ncc}");

    let tmp = tempfile::tempdir().context("temporary folder")?;
    let base = args.keep.clone().unwrap_or_else(|| tmp.path().to_path_buf());
    let priors: &[bool] = if args.prior_only { &[true] } else { &[true, false] };
    let mut table = Vec::new();
    let mut floor_done = false;
    for &prior in priors {
        let dir = base.join(if prior { "prior-on" } else { "prior-off" });
        workspace(fixture, &dir)?;
        let opts = Options {
            planar_prior: prior,
            max_image_size: args.max_image_size,
            sources: args.sources,
            ..Options::default()
        };
        let stereo = Stereo::open(&dir, &opts)?;
        let load = load_avg();
        let (t, c) = (Instant::now(), cpu_s());
        let report = stereo.run(&Request { frames: Some(args.frames.clone()), overwrite: true }, &|_| {})?;
        let (wall, cpu) = (t.elapsed().as_secs_f64(), cpu_s() - c);
        for pass in [Pass::Photometric, Pass::Geometric] {
            let frames: Vec<_> = report.frames.iter().filter(|f| f.pass == pass).collect();
            if frames.is_empty() {
                continue;
            }
            let n = frames.len() as f64;
            let mpx = frames[0].width as f64 * frames[0].height as f64 / 1e6;
            let secs = frames.iter().map(|f| f.seconds).sum::<f64>() / n;
            let mut stages: Vec<(String, f64)> = Vec::new();
            for f in &frames {
                for s in &f.stages {
                    match stages.iter_mut().find(|(name, _)| *name == s.name) {
                        Some(e) => e.1 += s.seconds / n,
                        None => stages.push((s.name.clone(), s.seconds / n)),
                    }
                }
            }
            let sources = frames.iter().map(|f| f.sources).sum::<usize>() as f64 / n;
            let st: Vec<String> = stages.iter().map(|(k, v)| format!("{k} {v:.2} s")).collect();
            eprintln!(
                "prior {}: {} {} frames, {secs:.2} s per frame, {:.2} s per Mpixel ({}×{}, {sources:.1} sources): {}",
                if prior { "on" } else { "off" },
                pass.as_str(),
                frames.len(),
                secs / mpx,
                frames[0].width,
                frames[0].height,
                st.join(", ")
            );
            println!(
                "{}",
                serde_json::json!({
                    "bench": "mvs_time", "planar_prior": prior, "pass": pass.as_str(), "frames": frames.len(),
                    "width": frames[0].width, "height": frames[0].height, "sources": sources,
                    "s_per_frame": secs, "s_per_mpixel": secs / mpx,
                    "stages": stages.iter().map(|(k, v)| serde_json::json!({"stage": k, "s_per_frame": v})).collect::<Vec<_>>(),
                })
            );
        }
        let computed = report.frames.iter().filter(|f| f.pass == Pass::Photometric).count().max(1) as f64;
        let mpx = report.frames.first().map_or(0.0, |f| f.width as f64 * f.height as f64 / 1e6);
        eprintln!(
            "prior {}: both passes {wall:.1} s wall, {cpu:.1} s CPU for {computed} frames: {:.1} s wall per Mpixel per frame \
             (load average {load} at the start)",
            if prior { "on" } else { "off" },
            wall / computed / mpx.max(1e-9)
        );
        println!(
            "{}",
            serde_json::json!({"bench": "mvs_total", "planar_prior": prior, "frames": computed, "wall_s": wall, "cpu_s": cpu,
                "wall_s_per_mpixel_frame": wall / computed / mpx.max(1e-9), "cpu_s_per_mpixel_frame": cpu / computed / mpx.max(1e-9),
                "load_average_at_start": load})
        );
        let eval_list = args.eval.clone().unwrap_or_else(|| args.frames.clone());
        let names: Vec<String> = planeforge_mvs::run::parse_frames(&eval_list, &stereo.frames)?
            .into_iter()
            .map(|i| stereo.frames[i].name.clone())
            .collect();
        let gt = fixture.join("gt");
        let measure = |m: Maps| evaluate(&stereo, &gt, &names, m, (3.0, 40.0)).map(|c| c.summary());
        if !floor_done {
            let s = measure(Maps::SparseInterpolation)?;
            table.push(row("sparse points interpolated (floor)", &s));
            println!("{}", json("sparse_interpolation", None, &s));
            floor_done = true;
        }
        let tag = if prior { "prior on" } else { "prior off" };
        for kind in [MapKind::Photometric, MapKind::Geometric] {
            let s = measure(Maps::Dense(kind))?;
            table.push(row(&format!("{}, {tag}", kind.as_str()), &s));
            println!("{}", json(kind.as_str(), Some(prior), &s));
        }
    }
    eprintln!("| maps | coverage | abs_rel | ≤ 1 % | ≤ 2 % | ≤ 5 % | completeness 5 % | road cov. | building cov. | normals ≤ 10° (of estimated) |");
    eprintln!("|---|---|---|---|---|---|---|---|---|---|");
    for r in table {
        eprintln!("{r}");
    }
    Ok(())
}
