//! `planeforge mvs` on five frames of the real street (every third) at reduced size: maps written as COLMAP
//! writes them, a second run resumes (skips), COLMAP's own stereo_fusion fuses our maps, the
//! same seed gives the same bytes on one thread and on two; and the bad-input paths.
use planeforge_colmap::{DepthMap, NormalMap};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The fixture in the `shared/` folder beside the checkout (or beside a folder above it).
fn pandaset() -> PathBuf {
    let here = Path::new(env!("CARGO_MANIFEST_DIR"));
    here.ancestors()
        .skip(2)
        .map(|a| a.join("shared/data/pandaset-002-front"))
        .find(|p| p.is_dir())
        .unwrap_or_else(|| here.join("../../../shared/data/pandaset-002-front"))
}

fn planeforge(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_planeforge")).args(args).output().expect("running planeforge")
}

/// `dir/images` → the fixture's 960×540 images, `dir/sparse` → the mvs-eval model.
fn workspace(dir: &Path) {
    let f = pandaset();
    std::fs::create_dir_all(dir.join("sparse")).unwrap();
    std::os::unix::fs::symlink(f.join("gt/images"), dir.join("images")).unwrap();
    for n in ["cameras.txt", "images.txt", "points3D.txt"] {
        std::os::unix::fs::symlink(f.join("mvs-eval/sparse/0").join(n), dir.join("sparse").join(n)).unwrap();
    }
}

fn json(out: &Output) -> Value {
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "planeforge mvs failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_str(stdout.trim()).unwrap_or_else(|e| panic!("{e}: {stdout}"))
}

fn colmap_available() -> bool {
    Command::new("colmap").arg("-h").output().is_ok()
}

#[test]
fn maps_resume_and_fuse_in_colmap() {
    let dir = tempfile::tempdir().unwrap();
    let ws = dir.path().join("ws");
    workspace(&ws);
    let wss = ws.to_str().unwrap();
    // Every third frame: 1.5 m between neighbours, enough parallax for consistent views.
    let args = ["mvs", wss, "--frames", "59,62,65,68,71", "--max-image-size", "320", "--json"];
    let first = json(&planeforge(&args));
    let frames = first["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 10, "five photometric and five geometric: {first}");
    for k in [59, 62, 65, 68, 71] {
        for kind in ["photometric", "geometric"] {
            let d = DepthMap::read(&ws.join(format!("stereo/depth_maps/{k}.jpg.{kind}.bin"))).unwrap();
            let n = NormalMap::read(&ws.join(format!("stereo/normal_maps/{k}.jpg.{kind}.bin"))).unwrap();
            assert_eq!((d.width(), d.height(), n.width(), n.height()), (320, 180, 320, 180));
            let valid = (0..180 * 320).filter(|&i| d.depth(i / 320, i % 320) > 0.0).count() as f64 / (180.0 * 320.0);
            eprintln!("{k} {kind}: {:.1} % of pixels have depth", 100.0 * valid);
            // The end frames' geometric maps have sources on one side only (few consistent views).
            let least = match kind {
                "photometric" => 0.2,
                _ if (62..=68).contains(&k) => 0.05,
                _ => 0.0,
            };
            assert!(valid > least, "{k} {kind}: only {:.1} % of pixels have depth", 100.0 * valid);
            // Unit normals facing the camera wherever there is depth.
            for i in (0..180 * 320).step_by(97) {
                let (r, c) = (i / 320, i % 320);
                if d.depth(r, c) > 0.0 {
                    let v = n.normal(r, c);
                    let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
                    assert!((len - 1.0).abs() < 1e-3, "{k} {kind} ({r}, {c}): |n| = {len}");
                }
            }
        }
    }
    // Against the LiDAR (read by the checker only) on the middle frames, which have sources on both
    // sides: the kept depths must be accurate; how much is kept is printed (see the README's table).
    let stereo =
        planeforge_mvs::Stereo::open(&ws, &planeforge_mvs::Options { max_image_size: Some(320), ..Default::default() })
            .unwrap();
    let names: Vec<String> = [62, 65, 68].iter().map(|k| format!("{k}.jpg")).collect();
    let gt = pandaset().join("gt");
    let measure = |m| planeforge_mvs::eval::evaluate(&stereo, &gt, &names, m, (3.0, 40.0)).unwrap().summary();
    let floor = measure(planeforge_mvs::eval::Maps::SparseInterpolation);
    let geo = measure(planeforge_mvs::eval::Maps::Dense(planeforge_colmap::MapKind::Geometric));
    eprintln!("floor {floor:?}\ngeometric {geo:?}");
    assert!(geo.abs_rel <= 0.05, "geometric abs_rel {:.3}", geo.abs_rel);
    assert!(geo.within5 >= 0.85, "geometric: {:.1} % within 5 %", 100.0 * geo.within5);
    assert!(geo.coverage >= 0.05, "geometric coverage {:.3}", geo.coverage);

    let cfg = std::fs::read_to_string(ws.join("stereo/fusion.cfg")).unwrap();
    assert_eq!(cfg.lines().count(), 5, "{cfg}");

    // A second run finds every map and skips it.
    let again = json(&planeforge(&args));
    assert_eq!(again["frames"].as_array().unwrap().len(), 0, "{again}");
    assert_eq!(again["skipped"], 10);

    if !colmap_available() {
        if std::env::var_os("CI").is_some() {
            panic!("colmap is not installed; CI must install it (scripts/test.sh does)");
        }
        eprintln!("note: colmap not installed, skipping stereo_fusion");
        return;
    }
    let ply = ws.join("fused.ply");
    let out = Command::new("colmap")
        .env("QT_QPA_PLATFORM", "offscreen")
        .args(["stereo_fusion", "--workspace_path", wss, "--workspace_format", "COLMAP", "--input_type", "geometric"])
        .arg("--output_path")
        .arg(&ply)
        .output()
        .unwrap();
    let log = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "stereo_fusion failed:\n{log}");
    let bytes = std::fs::read(&ply).unwrap();
    let header = String::from_utf8_lossy(&bytes[..bytes.len().min(400)]).into_owned();
    let vertices: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .and_then(|n| n.trim().parse().ok())
        .unwrap_or_else(|| panic!("no vertex count in {header}"));
    eprintln!("stereo_fusion: {vertices} points");
    assert!(vertices > 500, "stereo_fusion fused only {vertices} points:\n{log}");
}

#[test]
fn same_seed_same_bytes_on_one_thread_and_two() {
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = Vec::new();
    for jobs in ["1", "2"] {
        let ws = dir.path().join(format!("ws{jobs}"));
        workspace(&ws);
        json(&planeforge(&[
            "mvs",
            ws.to_str().unwrap(),
            "--frames",
            "64..65",
            "--max-image-size",
            "240",
            "--json",
            "--jobs",
            jobs,
        ]));
        let mut files = Vec::new();
        for k in 64..=65 {
            for kind in ["photometric", "geometric"] {
                for sub in ["depth_maps", "normal_maps"] {
                    files.push(std::fs::read(ws.join(format!("stereo/{sub}/{k}.jpg.{kind}.bin"))).unwrap());
                }
            }
        }
        bytes.push(files);
    }
    assert!(bytes[0] == bytes[1], "maps differ between one and two threads");
}

#[test]
fn bad_input_gets_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let run = |ws: &Path| {
        let out = planeforge(&["mvs", ws.to_str().unwrap(), "--max-image-size", "64"]);
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    // A distorted camera model: the user is sent to the undistorter.
    let ws = dir.path().join("radial");
    std::fs::create_dir_all(ws.join("sparse")).unwrap();
    std::os::unix::fs::symlink(pandaset().join("gt/images"), ws.join("images")).unwrap();
    std::fs::write(ws.join("sparse/cameras.txt"), "1 SIMPLE_RADIAL 960 540 985 485 241 0.01\n").unwrap();
    for n in ["images.txt", "points3D.txt"] {
        std::fs::copy(pandaset().join("mvs-eval/sparse/0").join(n), ws.join("sparse").join(n)).unwrap();
    }
    let err = run(&ws);
    assert!(err.contains("SIMPLE_RADIAL") && err.contains("image_undistorter"), "{err}");

    // A missing image and an image of the wrong size are named.
    let ws = dir.path().join("images");
    std::fs::create_dir_all(ws.join("images")).unwrap();
    std::fs::create_dir_all(ws.join("sparse")).unwrap();
    for n in ["cameras.txt", "images.txt", "points3D.txt"] {
        std::os::unix::fs::symlink(pandaset().join("mvs-eval/sparse/0").join(n), ws.join("sparse").join(n)).unwrap();
    }
    let err = run(&ws);
    assert!(err.contains("50.jpg") && err.contains("missing"), "{err}");
    image::GrayImage::new(64, 36).save(ws.join("images/50.jpg")).unwrap();
    let err = run(&ws);
    assert!(err.contains("50.jpg") && err.contains("64×36") && err.contains("960×540"), "{err}");
    // Not a workspace at all.
    let err = run(&dir.path().join("nothing"));
    assert!(err.contains("nothing"), "{err}");
}
