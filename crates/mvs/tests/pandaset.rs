//! The real street against LiDAR: a workspace of the PandaSet fixture's half-resolution images
//! with the `mvs-eval` model (true poses, the real SfM's points; no LiDAR goes in), compared with
//! the LiDAR depth and classes of `gt/` on pixels at 3-40 m. Counting rules: `planeforge_mvs::eval`.
use planeforge_colmap::MapKind;
use planeforge_mvs::eval::{evaluate, Maps, Summary};
use planeforge_mvs::{Options, Request, Stereo};
use std::path::{Path, PathBuf};

/// The fixture in the `shared/` folder beside the checkout (or beside a folder above it).
fn fixture() -> PathBuf {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    here.ancestors()
        .skip(2)
        .map(|a| a.join("shared/data/pandaset-002-front"))
        .find(|p| p.is_dir())
        .unwrap_or_else(|| here.join("../../../shared/data/pandaset-002-front"))
}

/// `dir/images` → the fixture's 960×540 images, `dir/sparse` → the mvs-eval model.
fn workspace(dir: &Path) {
    let f = fixture();
    std::os::unix::fs::symlink(f.join("gt/images"), dir.join("images")).unwrap();
    std::fs::create_dir_all(dir.join("sparse")).unwrap();
    for n in ["cameras.txt", "images.txt", "points3D.txt"] {
        std::os::unix::fs::symlink(f.join("mvs-eval/sparse/0").join(n), dir.join("sparse").join(n)).unwrap();
    }
}

fn print(label: &str, s: &Summary) {
    eprintln!(
        "| {label} | {:.3} | {:.4} | {:.1} | {:.1} | {:.1} | {:.3} | {:.3} | {:.3} | {:.3} ({:.3}) | {:.2}/{:.2}/{:.2} |",
        s.coverage,
        s.abs_rel,
        100.0 * s.within1,
        100.0 * s.within2,
        100.0 * s.within5,
        s.completeness,
        s.road_coverage,
        s.building_coverage,
        s.normals_counting,
        s.normals_estimated,
        s.bins[0][1],
        s.bins[1][1],
        s.bins[2][1],
    );
}

struct Measured {
    floor: Summary,
    photometric: Summary,
    geometric: Summary,
}

fn measure(frames: (usize, usize), eval: (usize, usize), opts: &Options) -> Measured {
    let dir = tempfile::tempdir().unwrap();
    workspace(dir.path());
    let stereo = Stereo::open(dir.path(), opts).unwrap();
    let t = std::time::Instant::now();
    let report = stereo
        .run(&Request { frames: Some(format!("{}..{}", frames.0, frames.1)), overwrite: false }, &|e| {
            if let planeforge_mvs::Event::FrameDone { pass, name, .. } = e {
                eprintln!("  {} {name} at {:.1} s", pass.as_str(), t.elapsed().as_secs_f64());
            }
        })
        .unwrap();
    eprintln!("{} frame passes in {:.1} s", report.frames.len(), t.elapsed().as_secs_f64());
    for f in &report.frames {
        let st: Vec<String> = f.stages.iter().map(|s| format!("{} {:.2}", s.name, s.seconds)).collect();
        eprintln!(
            "  {} {} {}×{} {} sources {:.2} s kept {:.3}: {}",
            f.name,
            f.pass.as_str(),
            f.width,
            f.height,
            f.sources,
            f.seconds,
            f.kept,
            st.join(", ")
        );
    }
    let gt = fixture().join("gt");
    let names: Vec<String> = (eval.0..=eval.1).map(|k| format!("{k}.jpg")).collect();
    let run = |m: Maps| evaluate(&stereo, &gt, &names, m, (3.0, 40.0)).unwrap().summary();
    let (floor, photo, geo) =
        (run(Maps::SparseInterpolation), run(Maps::Dense(MapKind::Photometric)), run(Maps::Dense(MapKind::Geometric)));
    eprintln!("| maps | coverage | abs_rel | ≤1 % | ≤2 % | ≤5 % | completeness | road cov. | building cov. | normals ≤10° counting (estimated) | completeness 3-10/10-20/20-40 m |");
    let m = Measured { floor, photometric: photo, geometric: geo };
    print("sparse interpolation", &m.floor);
    print("photometric", &m.photometric);
    print("geometric", &m.geometric);
    m
}

fn range_from_env(name: &str, default: (usize, usize)) -> (usize, usize) {
    std::env::var(name)
        .ok()
        .and_then(|v| v.split_once("..").and_then(|(a, b)| Some((a.parse().ok()?, b.parse().ok()?))))
        .unwrap_or(default)
}

/// Full size, frames and evaluation range from PANDASET_FRAMES / PANDASET_EVAL (default all),
/// asserting the targets.
#[test]
#[ignore]
fn pandaset_full() {
    let frames = range_from_env("PANDASET_FRAMES", (50, 79));
    let eval = range_from_env("PANDASET_EVAL", frames);
    let prior = std::env::var("PANDASET_PRIOR").map_or(true, |v| v != "0");
    let m = measure(frames, eval, &Options { planar_prior: prior, ..Options::default() });
    // The targets of issue 12 (not all met yet: see the README).
    let g = &m.geometric;
    eprintln!("floor {:?}\nphotometric {:?}", m.floor, m.photometric);
    assert!(g.abs_rel <= 0.05, "abs_rel {:.3}", g.abs_rel);
    assert!(g.within5 >= 0.85, "{:.1} % within 5 %", 100.0 * g.within5);
    assert!(g.completeness >= 0.70, "completeness {:.3}", g.completeness);
    assert!(
        g.road_coverage >= 0.70 && g.building_coverage >= 0.70,
        "road {:.3}, building {:.3}",
        g.road_coverage,
        g.building_coverage
    );
    assert!(g.normals_counting >= 0.80, "normals within 10° on {:.3}", g.normals_counting);
}
