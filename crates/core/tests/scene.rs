//! Scene view: order of frames, stems, timestamps, dense-map access, on the PandaSet ground-truth
//! workspace and on small workspaces written here.
use nalgebra::Vector3;
use planeforge_colmap::{Camera, CameraModel, DepthMap, Image, MapKind, NormalMap, Pose, Reconstruction};
use planeforge_core::scene::{depth_coverage, Scene, SceneOptions};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn pandaset() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/pandaset-002-front")
}

fn gt() -> PathBuf {
    pandaset().join("gt")
}

#[test]
fn pandaset_gt_frames_in_sequence_with_lidar_depth() {
    let scene = Scene::open(&gt(), &SceneOptions::default()).unwrap();
    assert_eq!(scene.len(), 30);
    let names: Vec<String> = scene.frames.iter().map(|f| f.name.clone()).collect();
    let expected: Vec<String> = (50..80).map(|k| format!("{k}.jpg")).collect();
    assert_eq!(names, expected);
    for (i, f) in scene.frames.iter().enumerate() {
        assert_eq!(f.index, i);
        assert_eq!(f.stem, format!("{}", 50 + i));
        assert_eq!(f.camera.model, CameraModel::Pinhole);
        assert_eq!((f.camera.width, f.camera.height), (960, 540));
        assert!(scene.image_path(i).unwrap().is_file());
    }
    assert_eq!(scene.find("65"), Some(15));
    assert_eq!(scene.find("65.jpg"), Some(15));
    assert_eq!(scene.find("5"), None);
    assert_eq!(scene.scale, 1.0);
    assert_eq!(scene.depth_kind, MapKind::Geometric);

    // Camera centres are PandaSet's positions (the README: centre = -Rᵀt = position).
    let poses: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(pandaset().join("poses.json")).unwrap()).unwrap();
    for (i, frame) in [(0usize, 50usize), (29, 79)] {
        let p = &poses[frame]["position"];
        let want = Vector3::new(p["x"].as_f64().unwrap(), p["y"].as_f64().unwrap(), p["z"].as_f64().unwrap());
        let got = scene.centre(i).coords;
        assert!((got - want).norm() < 1e-6, "frame {frame}: centre {got} vs position {want}");
    }

    // LiDAR depth maps at the model's resolution, no normal maps, no photometric maps.
    let depth = scene.depth(15).unwrap().expect("frame 65 has a depth map");
    assert_eq!((depth.width(), depth.height()), (960, 540));
    let cov = depth_coverage(&depth);
    assert!((0.53..=0.65).contains(&cov), "coverage {cov}");
    assert!(scene.depth_of_kind(15, MapKind::Photometric).unwrap().is_none());
    assert!(scene.normals(15).unwrap().is_none());
    let cam = scene.camera_for_map(15, depth.width(), depth.height());
    assert_eq!(cam, scene.frames[15].camera);

    // Asking for photometric maps falls back to the geometric ones that exist.
    let opts = SceneOptions { depth_kind: Some(MapKind::Photometric), ..SceneOptions::default() };
    let photo = Scene::open(&gt(), &opts).unwrap();
    assert_eq!(photo.depth(15).unwrap(), Some(depth));
}

#[test]
fn pandaset_gt_dense_summary_matches_the_fixture_readme() {
    let scene = Scene::open(&gt(), &SceneOptions::default()).unwrap();
    let summary = scene.dense_summary(100).unwrap();
    let geo = summary.iter().find(|m| m.map.as_str() == "depth" && m.kind == MapKind::Geometric).unwrap();
    assert_eq!((geo.count, geo.sampled), (30, 30));
    // README: valid depth on 61.7 % of pixels on average.
    let c = geo.coverage.unwrap() * 100.0;
    assert!((c - 61.7).abs() < 0.06, "mean coverage {c:.3} %");
    for m in summary.iter().filter(|m| !(m.map.as_str() == "depth" && m.kind == MapKind::Geometric)) {
        assert_eq!(m.count, 0);
        assert_eq!(m.coverage, None);
    }
    // Sampling reads fewer maps but keeps the count.
    let sampled = scene.dense_summary(5).unwrap();
    assert_eq!((sampled[0].count, sampled[0].sampled), (30, 5));
    assert!((sampled[0].coverage.unwrap() * 100.0 - 61.7).abs() < 3.0);
}

#[test]
fn pandaset_timestamps_json_indexed_by_frame_number() {
    // 80 timestamps for frames 0-79; images are 50.jpg..79.jpg.
    let opts = SceneOptions { timestamps: Some(pandaset().join("timestamps.json")), ..SceneOptions::default() };
    let scene = Scene::open(&gt(), &opts).unwrap();
    let names: Vec<&str> = scene.frames.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names.first(), Some(&"50.jpg"));
    assert_eq!(names.last(), Some(&"79.jpg"));
    assert!(scene.frames.windows(2).all(|w| w[0].image_id < w[1].image_id));
}

/// A small text model: one PINHOLE camera, images with the given names, no points.
fn write_workspace(root: &Path, names: &[&str]) {
    let mut model = Reconstruction::default();
    model.cameras.insert(
        1,
        Camera { id: 1, model: CameraModel::Pinhole, width: 8, height: 6, params: vec![10.0, 10.0, 4.0, 3.0] },
    );
    let mut images = BTreeMap::new();
    for (k, name) in names.iter().enumerate() {
        let id = k as u32 + 1;
        let pose = Pose::from_qt([1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -(k as f64)]);
        images.insert(id, Image { id, cam_from_world: pose, camera_id: 1, name: name.to_string(), points2d: vec![] });
    }
    model.images = images;
    model.write_text(&root.join("sparse")).unwrap();
}

#[test]
fn natural_order_and_stems_of_nested_names() {
    let dir = tempfile::tempdir().unwrap();
    write_workspace(dir.path(), &["10.jpg", "2.jpg", "sub/3.png", "1.jpg", "frame_0100.png", "frame_99.png"]);
    let scene = Scene::open(dir.path(), &SceneOptions::default()).unwrap();
    let names: Vec<&str> = scene.frames.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["1.jpg", "2.jpg", "10.jpg", "frame_99.png", "frame_0100.png", "sub/3.png"]);
    let stems: Vec<&str> = scene.frames.iter().map(|f| f.stem.as_str()).collect();
    assert_eq!(stems, ["1", "2", "10", "frame_99", "frame_0100", "sub_3"]);
    // Poses stay attached to their image: image "10.jpg" (id 1) was written with t = (0, 0, 0).
    assert_eq!(scene.frames[2].image_id, 1);
    assert_eq!(scene.centre(2).coords, Vector3::zeros());
}

#[test]
fn clashing_stems_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    write_workspace(dir.path(), &["a/1.jpg", "a_1.png"]);
    let err = Scene::open(dir.path(), &SceneOptions::default()).err().unwrap().to_string();
    assert!(err.contains("a_1") && err.contains("stem"), "{err}");
}

#[test]
fn image_names_that_leave_the_image_folder_are_refused() {
    for name in ["../../../../etc/passwd", "a/../../x.png", "/etc/passwd", "..\\..\\x.png"] {
        let dir = tempfile::tempdir().unwrap();
        write_workspace(dir.path(), &["1.jpg", name]);
        let err = Scene::open(dir.path(), &SceneOptions::default()).err().map(|e| e.to_string());
        let err = err.unwrap_or_else(|| panic!("{name:?} was accepted"));
        assert!(err.contains(&format!("{name:?}")) && err.contains("refusing the model"), "{name:?}: {err}");
    }
    // A link inside images/ that points outside is refused when the image is asked for.
    let dir = tempfile::tempdir().unwrap();
    write_workspace(dir.path(), &["1.jpg", "2.jpg"]);
    std::fs::create_dir_all(dir.path().join("images")).unwrap();
    std::fs::write(dir.path().join("images/1.jpg"), b"jpeg").unwrap();
    std::fs::write(dir.path().join("secret.txt"), b"secret").unwrap();
    std::os::unix::fs::symlink(dir.path().join("secret.txt"), dir.path().join("images/2.jpg")).unwrap();
    let scene = Scene::open(dir.path(), &SceneOptions::default()).unwrap();
    assert!(scene.image_path(0).unwrap().is_file());
    let err = scene.image_path(1).unwrap_err().to_string();
    assert!(err.contains("outside the workspace's image folder"), "{err}");
}

#[test]
fn dense_maps_larger_than_their_image_are_refused_before_reading() {
    let dir = tempfile::tempdir().unwrap();
    write_workspace(dir.path(), &["1.jpg"]);
    let maps = dir.path().join("stereo/depth_maps");
    std::fs::create_dir_all(&maps).unwrap();
    // A header claiming 100000×100000 over a (sparse) body of the matching size: the file size
    // agrees, the 8×6 camera does not.
    let path = maps.join("1.jpg.geometric.bin");
    let header = b"100000&100000&1&";
    std::fs::write(&path, header).unwrap();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&path)
        .unwrap()
        .set_len(header.len() as u64 + 4 * 100_000 * 100_000)
        .unwrap();
    let scene = Scene::open(dir.path(), &SceneOptions::default()).unwrap();
    let err = scene.depth(0).unwrap_err().to_string();
    assert!(err.contains("100000×100000") && err.contains("8×6"), "{err}");
}

#[test]
fn timestamp_files_reorder_frames() {
    let dir = tempfile::tempdir().unwrap();
    write_workspace(dir.path(), &["1.jpg", "2.jpg", "3.jpg"]);
    let order = |file: &str, text: &str| -> Result<Vec<String>, String> {
        let path = dir.path().join(file);
        std::fs::write(&path, text).unwrap();
        let opts = SceneOptions { timestamps: Some(path), ..SceneOptions::default() };
        Scene::open(dir.path(), &opts)
            .map(|s| s.frames.iter().map(|f| f.name.clone()).collect())
            .map_err(|e| e.to_string())
    };
    // Text: name timestamp, any order of lines, comments allowed; stems are accepted as names.
    assert_eq!(order("t.txt", "# name time\n3.jpg 0.5\n1.jpg 2.0\n\n2 1.0\n").unwrap(), ["3.jpg", "2.jpg", "1.jpg"]);
    // JSON list aligned with names in natural order (numeric stems 1..3 do not all index a 3-list).
    assert_eq!(order("t.json", "[3.0, 2.0, 1.0]").unwrap(), ["3.jpg", "2.jpg", "1.jpg"]);
    // JSON list indexed by numeric stem.
    assert_eq!(order("t.json", "[0, 9, 7, 8]").unwrap(), ["2.jpg", "3.jpg", "1.jpg"]);
    // JSON object keyed by name.
    assert_eq!(order("t.json", r#"{"1.jpg": 5, "2.jpg": 4, "3.jpg": 6}"#).unwrap(), ["2.jpg", "1.jpg", "3.jpg"]);
    // Equal timestamps keep the natural order.
    assert_eq!(order("t.json", "[1, 1, 1]").unwrap(), ["1.jpg", "2.jpg", "3.jpg"]);

    let e = order("t.txt", "1.jpg 1\n2.jpg one\n3.jpg 3\n").unwrap_err();
    assert!(e.contains("t.txt") && e.contains("line 2"), "{e}");
    let e = order("t.txt", "1.jpg 1\n3.jpg 3\n").unwrap_err();
    assert!(e.contains("t.txt") && e.contains("2.jpg"), "{e}");
    let e = order("t.txt", "1.jpg 1\n1.jpg 2\n2.jpg 2\n3.jpg 3\n").unwrap_err();
    assert!(e.contains("line 2") && e.contains("line 1"), "{e}");
    let e = order("t.json", "[1, 2]").unwrap_err();
    assert!(e.contains("t.json") && e.contains("2 timestamps"), "{e}");
    let e = order("t.json", "[1, 2,").unwrap_err();
    assert!(e.contains("t.json") && e.contains("line 1"), "{e}");
    let e = order("t.json", r#"[1, "x", 3]"#).unwrap_err();
    assert!(e.contains("entry 1"), "{e}");
}

#[test]
fn dense_maps_are_read_lazily_with_fallback() {
    let dir = tempfile::tempdir().unwrap();
    write_workspace(dir.path(), &["1.jpg", "2.jpg", "3.jpg", "4.jpg"]);
    let depth_dir = dir.path().join("stereo/depth_maps");
    let normal_dir = dir.path().join("stereo/normal_maps");
    std::fs::create_dir_all(&depth_dir).unwrap();
    std::fs::create_dir_all(&normal_dir).unwrap();
    // Half-resolution maps (4×3 for the 8×6 camera).
    let geo = DepthMap::new(4, 3, (0..12).map(|v| v as f32).collect());
    let photo = DepthMap::new(4, 3, vec![2.0; 12]);
    geo.0.write(&depth_dir.join("1.jpg.geometric.bin")).unwrap();
    photo.0.write(&depth_dir.join("1.jpg.photometric.bin")).unwrap();
    photo.0.write(&depth_dir.join("2.jpg.photometric.bin")).unwrap();
    std::fs::write(depth_dir.join("3.jpg.geometric.bin"), b"4&3&1&\x00\x00").unwrap();
    let mut n = vec![0.0f32; 36];
    n[24..36].iter_mut().for_each(|z| *z = -1.0);
    let normals = NormalMap(planeforge_colmap::DenseMap { width: 4, height: 3, channels: 3, data: n });
    normals.0.write(&normal_dir.join("2.jpg.photometric.bin")).unwrap();

    let scene = Scene::open(dir.path(), &SceneOptions::default()).unwrap();
    assert_eq!(scene.depth(0).unwrap(), Some(geo.clone()));
    assert_eq!(scene.depth_of_kind(0, MapKind::Photometric).unwrap(), Some(photo.clone()));
    assert_eq!(scene.depth(1).unwrap(), Some(photo.clone()), "falls back to photometric");
    assert_eq!(scene.depth_of_kind(1, MapKind::Geometric).unwrap(), None);
    assert_eq!(scene.normals(1).unwrap(), Some(normals));
    assert_eq!(scene.normals(0).unwrap(), None);
    assert_eq!(scene.depth(3).unwrap(), None);
    let e = scene.depth(2).unwrap_err().to_string();
    assert!(e.contains("3.jpg.geometric.bin"), "{e}");
    assert_eq!(depth_coverage(&geo), 11.0 / 12.0);

    let cam = scene.camera_for_map(0, 4, 3);
    assert_eq!((cam.width, cam.height), (4, 3));
    let opts = SceneOptions { depth_kind: Some(MapKind::Photometric), ..SceneOptions::default() };
    let scene = Scene::open(dir.path(), &opts).unwrap();
    assert_eq!(scene.depth(0).unwrap(), Some(photo));

    // The corrupt map makes the summary fail with its name rather than report a wrong coverage.
    let e = scene.dense_summary(10).unwrap_err().to_string();
    assert!(e.contains("3.jpg.geometric.bin"), "{e}");
}

#[test]
fn bad_scale_and_missing_workspace_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    write_workspace(dir.path(), &["1.jpg"]);
    let opts = SceneOptions { scale: Some(-1.0), ..SceneOptions::default() };
    assert!(Scene::open(dir.path(), &opts).is_err());
    let opts = SceneOptions { scale: Some(0.25), ..SceneOptions::default() };
    assert_eq!(Scene::open(dir.path(), &opts).unwrap().scale, 0.25);
    let e = Scene::open(&dir.path().join("nope"), &SceneOptions::default()).err().unwrap().to_string();
    assert!(e.contains("nope"), "{e}");
}
