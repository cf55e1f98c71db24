//! `planeforge inspect` and `planeforge init`, run as the built binary on the PandaSet fixture
//! and on small workspaces written here.
use planeforge_colmap::{Camera, CameraModel, Image, Pose, Reconstruction};
use planeforge_core::project::{Overrides, Project};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// The project as every command opens it.
fn open(dir: &Path) -> Project {
    Project::open(dir, &Overrides::none()).unwrap()
}

fn pandaset() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/pandaset-002-front")
}

fn planeforge(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_planeforge")).args(args).output().expect("running planeforge")
}

fn ok(out: &Output) -> String {
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(out.status.success(), "planeforge failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    stdout
}

fn inspect_json(path: &Path) -> Value {
    let out = planeforge(&["inspect", path.to_str().unwrap(), "--json"]);
    serde_json::from_str(&ok(&out)).expect("inspect --json prints JSON")
}

#[test]
fn inspect_reports_the_pandaset_sfm_model_in_both_formats() {
    let intrinsics: Value =
        serde_json::from_str(&std::fs::read_to_string(pandaset().join("intrinsics.json")).unwrap()).unwrap();
    let binary = inspect_json(&pandaset().join("colmap/sparse/0"));
    let text = inspect_json(&pandaset().join("colmap/sparse-txt/0"));
    assert_eq!(binary["model_format"], "binary");
    assert_eq!(text["model_format"], "text");
    for j in [&binary, &text] {
        let cams = j["cameras"].as_array().unwrap();
        assert_eq!(cams.len(), 1);
        assert_eq!(cams[0]["model"], "PINHOLE");
        assert_eq!((cams[0]["width"].as_u64(), cams[0]["height"].as_u64()), (Some(1920), Some(1080)));
        assert_eq!(cams[0]["images"], 30);
        for (k, name) in ["fx", "fy", "cx", "cy"].iter().enumerate() {
            let got = cams[0]["params"][k].as_f64().unwrap();
            let want = intrinsics[name].as_f64().unwrap();
            assert!((got - want).abs() < 1e-6, "{name}: {got} vs {want}");
            assert_eq!(cams[0]["param_names"][k], *name);
        }
        assert_eq!(j["registered_images"], 30);
        assert_eq!(j["points"], 4800);
        assert_eq!(j["keypoints"], 118_538);
        assert_eq!(j["observations"], 41_366);
        let err = j["mean_reprojection_error"].as_f64().unwrap();
        assert!((err - 0.684).abs() < 5e-4, "mean reprojection error {err}");
        let track = j["mean_track_length"].as_f64().unwrap();
        assert!((track - 8.62).abs() < 5e-3, "mean track length {track}");
        assert_eq!(j["first_image"], "50.jpg");
        assert_eq!(j["last_image"], "79.jpg");
        // The model's folder is beside the images (pandaset-002-front/images).
        assert_eq!(j["images_found"], 30);
        let dense = j["dense"].as_array().unwrap();
        assert_eq!(dense.len(), 4);
        assert!(dense.iter().all(|d| d["frames"] == 0 && d["coverage_percent"].is_null()));
    }
    // Text and binary describe the same model.
    for key in ["cameras", "points", "keypoints", "observations", "registered_images"] {
        assert_eq!(binary[key], text[key], "{key}");
    }
    let (a, b) =
        (binary["mean_reprojection_error"].as_f64().unwrap(), text["mean_reprojection_error"].as_f64().unwrap());
    assert!((a - b).abs() < 1e-9);
}

#[test]
fn inspect_text_shows_depth_coverage_of_the_gt_workspace() {
    let out = ok(&planeforge(&["inspect", pandaset().join("gt").to_str().unwrap()]));
    assert!(out.contains("PINHOLE 960×540"), "{out}");
    assert!(out.contains("30 registered (50.jpg … 79.jpg)"), "{out}");
    assert!(out.contains("4000 3-D points"), "{out}");
    // Fixture README: valid depth on 61.7 % of pixels on average.
    let line = out.lines().find(|l| l.starts_with("depth geometric")).unwrap_or_else(|| panic!("{out}"));
    assert!(line.contains("30 of 30 frames, 61.7 % valid pixels"), "{line}");
    assert!(out.lines().any(|l| l.starts_with("normal geometric") && l.ends_with("none")), "{out}");
}

#[test]
fn inspect_of_a_missing_folder_fails_with_its_name() {
    let out = planeforge(&["inspect", "/nonexistent/ws-xyz"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/ws-xyz"), "{err}");
}

#[test]
fn init_accepts_the_pandaset_gt_workspace() {
    let dir = tempfile::tempdir().unwrap();
    let project = dir.path().join("proj");
    let gt = pandaset().join("gt");
    let out = ok(&planeforge(&[
        "init",
        project.to_str().unwrap(),
        "--colmap",
        gt.to_str().unwrap(),
        "--camera-height",
        "2.15",
    ]));
    assert!(out.contains("frames      30 in name order (50.jpg … 79.jpg)"), "{out}");
    let line = out.lines().find(|l| l.starts_with("depth geometric")).unwrap_or_else(|| panic!("{out}"));
    assert!(line.contains("30 of 30 frames, 61.7 % valid pixels"), "{line}");
    assert!(out.lines().any(|l| l.starts_with("normal geometric") && l.ends_with("none")), "{out}");
    assert!(out.contains("camera height of 2.15 m"), "{out}");
    assert!(project.join("labels").is_dir() && project.join("out").is_dir());

    let opened = open(&project);
    let settings = &opened.settings;
    assert_eq!(settings.workspace_path().canonicalize().unwrap(), gt.canonicalize().unwrap());
    assert_eq!(settings.scale.camera_height, Some(2.15));
    assert_eq!(settings.workspace.depth, "geometric");
    assert_eq!(opened.scene.len(), 30);
    // No road is labelled yet: the camera-height scale is not known, and says so.
    assert!(opened.metric().is_err());

    // A second init does not overwrite the project unless asked to.
    let again = planeforge(&["init", project.to_str().unwrap(), "--colmap", gt.to_str().unwrap()]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));
    assert_eq!(open(&project).settings.scale.camera_height, Some(2.15));
    ok(&planeforge(&[
        "init",
        project.to_str().unwrap(),
        "--colmap",
        gt.to_str().unwrap(),
        "--force",
        "--scale",
        "0.5",
    ]));
    let opened = open(&project);
    assert_eq!((opened.settings.scale.factor, opened.settings.scale.camera_height), (Some(0.5), None));
    assert_eq!(opened.scene.scale, 0.5);
}

/// A workspace with a small text model and (optionally) its image files.
fn small_workspace(root: &Path, names: &[&str], with_images: bool) {
    let mut model = Reconstruction::default();
    model.cameras.insert(
        1,
        Camera { id: 1, model: CameraModel::SimpleRadial, width: 16, height: 12, params: vec![20.0, 8.0, 6.0, 0.01] },
    );
    let mut images = BTreeMap::new();
    for (k, name) in names.iter().enumerate() {
        let id = k as u32 + 1;
        let pose = Pose::from_qt([1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -(k as f64)]);
        images.insert(id, Image { id, cam_from_world: pose, camera_id: 1, name: name.to_string(), points2d: vec![] });
        if with_images {
            let path = root.join("images").join(name);
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(path, b"image").unwrap();
        }
    }
    model.images = images;
    model.write_text(&root.join("sparse/0")).unwrap();
}

#[test]
fn a_project_moves_with_its_workspace() {
    let dir = tempfile::tempdir().unwrap();
    let before = dir.path().join("before");
    small_workspace(&before.join("ws"), &["10.png", "9.png", "11.png"], true);
    std::fs::write(before.join("times.txt"), "9.png 3\n10.png 2\n11.png 1\n").unwrap();
    let project = before.join("proj");
    let out = ok(&planeforge(&[
        "init",
        project.to_str().unwrap(),
        "--colmap",
        before.join("ws").to_str().unwrap(),
        "--timestamps",
        before.join("times.txt").to_str().unwrap(),
        "--depth",
        "photometric",
    ]));
    assert!(out.contains("frames      3 in timestamp order (11.png … 9.png)"), "{out}");
    assert!(out.contains("no depth maps"), "{out}");
    let text = std::fs::read_to_string(project.join("planeforge.toml")).unwrap();
    assert!(text.contains("path = \"../ws\""), "{text}");
    assert!(text.contains("timestamps = \"../times.txt\""), "{text}");

    let after = dir.path().join("after");
    std::fs::rename(&before, &after).unwrap();
    let opened = open(&after.join("proj"));
    let scene = &opened.scene;
    let names: Vec<&str> = scene.frames.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["11.png", "10.png", "9.png"]);
    assert_eq!(scene.workspace.root.canonicalize().unwrap(), after.join("ws").canonicalize().unwrap());
    assert_eq!(scene.depth_kind, planeforge_colmap::MapKind::Photometric);
}

#[test]
fn init_refuses_bad_workspaces_and_leaves_nothing_behind() {
    let dir = tempfile::tempdir().unwrap();
    let ws = dir.path().join("ws");
    small_workspace(&ws, &["1.png", "2.png"], false);
    let project = dir.path().join("proj");
    let out = planeforge(&["init", project.to_str().unwrap(), "--colmap", ws.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("2 of 2 registered images are missing") && err.contains("1.png"), "{err}");
    assert!(!project.exists());

    // A workspace without a model.
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(empty.join("images")).unwrap();
    let out = planeforge(&["init", project.to_str().unwrap(), "--colmap", empty.to_str().unwrap()]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no COLMAP model"));
    assert!(!project.exists());

    // At most one source of scale.
    let out = planeforge(&[
        "init",
        project.to_str().unwrap(),
        "--colmap",
        ws.to_str().unwrap(),
        "--scale",
        "1",
        "--camera-height",
        "2",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot be used with"));
    let out = planeforge(&["init", project.to_str().unwrap(), "--colmap", ws.to_str().unwrap(), "--scale=-3"]);
    assert!(!out.status.success());
    assert!(!project.exists());
}
