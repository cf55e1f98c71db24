//! `planeforge sfm --dense` with the real COLMAP on ten PandaSet frames at reduced size, checked
//! against PandaSet's own poses (dense maps by planeforge's stereo where COLMAP has no CUDA); plus the failure paths, which need no COLMAP.
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use planeforge_colmap::{CameraModel, Reconstruction, Workspace};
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

fn colmap_available() -> bool {
    Command::new("colmap").arg("-h").output().is_ok()
}

/// Frames `range` of the fixture as symlinks in `dir` (COLMAP reads every image of the folder).
fn link_frames(dir: &Path, range: std::ops::Range<usize>) {
    std::fs::create_dir_all(dir).unwrap();
    for k in range {
        let name = format!("{k}.jpg");
        std::os::unix::fs::symlink(pandaset().join("images").join(&name), dir.join(&name)).unwrap();
    }
}

fn intrinsics() -> [f64; 4] {
    let v: Value = serde_json::from_str(&std::fs::read_to_string(pandaset().join("intrinsics.json")).unwrap()).unwrap();
    ["fx", "fy", "cx", "cy"].map(|k| v[k].as_f64().unwrap())
}

/// PandaSet camera→world rotation and position of frame `k`.
fn gt_pose(poses: &Value, k: usize) -> (UnitQuaternion<f64>, Vector3<f64>) {
    let h = &poses[k]["heading"];
    let p = &poses[k]["position"];
    let q = Quaternion::new(
        h["w"].as_f64().unwrap(),
        h["x"].as_f64().unwrap(),
        h["y"].as_f64().unwrap(),
        h["z"].as_f64().unwrap(),
    );
    (
        UnitQuaternion::from_quaternion(q),
        Vector3::new(p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap(), p["z"].as_f64().unwrap()),
    )
}

#[test]
fn sfm_registers_ten_pandaset_frames() {
    if !colmap_available() {
        if std::env::var_os("CI").is_some() {
            panic!("colmap is not installed; CI must install it (scripts/test.sh does)");
        }
        eprintln!("note: colmap not installed, skipping the sfm run (scripts/test.sh installs it)");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let images = dir.path().join("images");
    link_frames(&images, 50..60);
    let ws = dir.path().join("ws");
    let k = intrinsics();
    let params = k.map(|v| v.to_string()).join(",");
    let out = planeforge(&[
        "sfm",
        "--images",
        images.to_str().unwrap(),
        "--workspace",
        ws.to_str().unwrap(),
        "--camera-model",
        "PINHOLE",
        "--camera-params",
        &params,
        "--max-image-size",
        "640",
        "--max-features",
        "1024",
        "--dense",
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "sfm failed:\n{stdout}\n{stderr}");
    assert!(stdout.contains("registered  10 of 10 images"), "{stdout}");
    let cuda =
        !String::from_utf8_lossy(&Command::new("colmap").args(["patch_match_stereo", "-h"]).output().unwrap().stdout)
            .contains("requires CUDA");
    if !cuda {
        // Without CUDA the dense maps come from planeforge's own stereo, at the features' size.
        assert!(stdout.contains("by planeforge mvs"), "{stdout}");
        for k in 50..60 {
            for kind in ["photometric", "geometric"] {
                let d =
                    planeforge_colmap::DepthMap::read(&ws.join(format!("dense/stereo/depth_maps/{k}.jpg.{kind}.bin")))
                        .unwrap();
                assert_eq!((d.width(), d.height()), (640, 360), "{k} {kind}");
                let valid = (0..640 * 360).filter(|&i| d.depth(i / 640, i % 640) > 0.0).count();
                assert!(valid > 640 * 360 / 5, "{k} {kind}: {valid} pixels with depth");
            }
        }
    }
    for step in ["feature_extractor", "sequential_matcher", "mapper", "image_undistorter"] {
        let log = std::fs::read_to_string(ws.join("logs").join(format!("{step}.log"))).unwrap();
        assert!(log.starts_with("$ colmap ") && log.lines().count() > 3, "{step}.log:\n{log}");
    }

    let model = Reconstruction::read(&Workspace::discover(&ws, None).unwrap().sparse_dir).unwrap();
    assert_eq!(model.images.len(), 10, "all ten images registered");
    assert_eq!(model.cameras.len(), 1);
    let cam = model.cameras.values().next().unwrap();
    assert_eq!(cam.model, CameraModel::Pinhole);
    assert_eq!((cam.width, cam.height), (1920, 1080));
    for (got, want) in cam.params.iter().zip(k) {
        assert!((got - want).abs() < 1e-9, "intrinsics stay fixed: {:?} vs {k:?}", cam.params);
    }
    assert!(model.points3d.len() > 200, "{} points", model.points3d.len());
    assert!(model.mean_reprojection_error() < 1.5, "{} px", model.mean_reprojection_error());

    // Gauge-free comparison with PandaSet's poses: relative rotations between frames and the
    // direction of travel seen from the first camera.
    let poses: Value = serde_json::from_str(&std::fs::read_to_string(pandaset().join("poses.json")).unwrap()).unwrap();
    let by_frame = |f: usize| model.images.values().find(|im| im.name == format!("{f}.jpg")).unwrap().cam_from_world;
    let first = by_frame(50);
    let (r0, p0) = gt_pose(&poses, 50);
    for f in 51..60 {
        let sfm = by_frame(f);
        let (r, p) = gt_pose(&poses, f);
        let rel_sfm = first.rotation * sfm.rotation.inverse();
        let rel_gt = r0.inverse() * r;
        let deg = rel_sfm.angle_to(&rel_gt).to_degrees();
        assert!(deg < 1.0, "frame {f}: relative rotation off by {deg:.3}°");
        let dir_sfm = (first.rotation * (sfm.center() - first.center())).normalize();
        let dir_gt = (r0.inverse() * (p - p0)).normalize();
        let deg = dir_sfm.angle(&dir_gt).to_degrees();
        assert!(deg < 3.0, "frame {f}: direction of travel off by {deg:.2}°");
    }
    // The undistorted workspace for `planeforge init`.
    let dense = Workspace::discover(&ws.join("dense"), None).unwrap();
    assert_eq!(Reconstruction::read(&dense.sparse_dir).unwrap().images.len(), 10);
    assert_eq!(std::fs::read_dir(&dense.images_dir).unwrap().count(), 10);

    // A second run keeps the first one's results unless told otherwise.
    let again = planeforge(&["sfm", "--images", images.to_str().unwrap(), "--workspace", ws.to_str().unwrap()]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
}

#[test]
fn sfm_reports_a_missing_or_failing_colmap() {
    let dir = tempfile::tempdir().unwrap();
    let images = dir.path().join("images");
    link_frames(&images, 50..52);
    let ws = dir.path().join("ws");
    let run = |colmap: &str| {
        planeforge(&[
            "sfm",
            "--images",
            images.to_str().unwrap(),
            "--workspace",
            ws.to_str().unwrap(),
            "--colmap",
            colmap,
            "--force",
        ])
    };
    let out = run("/nonexistent/colmap-xyz");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("COLMAP not found") && err.contains("/nonexistent/colmap-xyz"), "{err}");

    // A program that fails like COLMAP does: message on stderr, non-zero exit.
    let fake = dir.path().join("fake-colmap");
    std::fs::write(
        &fake,
        "#!/bin/sh\necho \"starting $1\"\necho 'ERROR: Failed to read image file format.' >&2\nexit 3\n",
    )
    .unwrap();
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let out = run(fake.to_str().unwrap());
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("feature_extractor failed (exit code 3)"), "{err}");
    assert!(err.contains("ERROR: Failed to read image file format."), "{err}");
    assert!(err.contains("feature_extractor.log"), "{err}");

    // Wrong number of intrinsics is caught before COLMAP starts.
    let out = planeforge(&[
        "sfm",
        "--images",
        images.to_str().unwrap(),
        "--workspace",
        dir.path().join("ws2").to_str().unwrap(),
        "--camera-params",
        "1,2,3",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("takes 4 values"));
    assert!(!dir.path().join("ws2").exists());
}
