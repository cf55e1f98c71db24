//! Other readers accept a synthetic street's sparse model: COLMAP's `model_converter` and
//! pycolmap. Each test fails when its tool is missing under `CI=true` and is skipped with a note
//! otherwise (scripts/test.sh installs both).
use planeforge_colmap::Reconstruction;
use planeforge_core::synth::{self, Lens, SynthConfig};
use std::path::Path;
use std::process::Command;

fn street(dir: &Path) -> Reconstruction {
    let cfg = SynthConfig {
        seed: 2,
        frames: 5,
        width: 192,
        height: 108,
        lens: Lens::SimpleRadial { k: -0.06 },
        ..SynthConfig::default()
    };
    synth::generate(&cfg, dir, &mut |_| {}).unwrap();
    Reconstruction::read(&dir.join("colmap/sparse/0")).unwrap()
}

/// Whether the tool is usable; panics under CI when it is not.
fn available(tool: &str, probe: &mut Command) -> bool {
    let ok = probe.output().map(|o| o.status.success()).unwrap_or(false);
    if !ok {
        if std::env::var("CI").as_deref() == Ok("true") {
            panic!("{tool} is required in CI (scripts/test.sh installs it)");
        }
        eprintln!("note: {tool} not found; skipping this check");
    }
    ok
}

#[test]
fn colmap_model_converter_reads_the_sparse_model() {
    if !available("colmap", Command::new("colmap").arg("help")) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let model = street(dir.path());
    for (input, kind) in [("colmap/sparse/0", "TXT"), ("gt/sparse/0", "BIN")] {
        let out = dir.path().join(format!("converted-{kind}"));
        std::fs::create_dir_all(&out).unwrap();
        let status = Command::new("colmap")
            .args(["model_converter", "--input_path"])
            .arg(dir.path().join(input))
            .arg("--output_path")
            .arg(&out)
            .args(["--output_type", kind])
            .output()
            .unwrap();
        assert!(status.status.success(), "model_converter failed: {}", String::from_utf8_lossy(&status.stderr));
        let back = Reconstruction::read(&out).unwrap();
        assert_eq!(back.images.len(), model.images.len());
        assert_eq!(back.points3d.len(), model.points3d.len());
        assert_eq!(back.cameras[&1].model, model.cameras[&1].model);
        if input == "colmap/sparse/0" {
            for (id, img) in &model.images {
                let b = &back.images[id];
                assert_eq!(b.name, img.name);
                assert!((b.cam_from_world.translation - img.cam_from_world.translation).norm() < 1e-9);
                assert_eq!(b.points2d.len(), img.points2d.len());
            }
        }
    }
}

#[test]
fn pycolmap_reads_the_sparse_model() {
    if !available("pycolmap", Command::new("python3").args(["-c", "import pycolmap"])) {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let model = street(dir.path());
    let script = r#"
import sys, pycolmap
for sub in ("colmap/sparse/0", "gt/sparse/0"):
    r = pycolmap.Reconstruction(sys.argv[1] + "/" + sub)
    cam = r.cameras[1]
    img = r.images[1]
    print(sub, r.num_reg_images(), r.num_points3D(), cam.model.name, img.name,
          "%.9f" % r.compute_mean_reprojection_error(),
          " ".join("%.12f" % v for v in img.cam_from_world().translation))
"#;
    let out = Command::new("python3").args(["-c", script]).arg(dir.path()).output().unwrap();
    assert!(out.status.success(), "pycolmap failed: {}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<Vec<&str>> = text.lines().map(|l| l.split_whitespace().collect()).collect();
    assert_eq!(lines.len(), 2, "{text}");
    let noisy = &lines[0];
    assert_eq!(noisy[1].parse::<usize>().unwrap(), model.images.len());
    assert_eq!(noisy[2].parse::<usize>().unwrap(), model.points3d.len());
    assert_eq!(noisy[3], "SIMPLE_RADIAL");
    assert_eq!(noisy[4], "000000.png");
    // pycolmap recomputes the reprojection error from poses, camera and points: it must agree
    // with the errors written by the generator.
    let err: f64 = noisy[5].parse().unwrap();
    assert!((err - model.mean_reprojection_error()).abs() < 1e-4, "{err} vs {}", model.mean_reprojection_error());
    let t: Vec<f64> = noisy[6..9].iter().map(|v| v.parse().unwrap()).collect();
    let ours = model.images[&1].cam_from_world.translation;
    for k in 0..3 {
        assert!((t[k] - ours[k]).abs() < 1e-9);
    }
    let truth = &lines[1];
    assert!(truth[5].parse::<f64>().unwrap() < 1e-6, "true model reprojects exactly: {}", truth[5]);
}
