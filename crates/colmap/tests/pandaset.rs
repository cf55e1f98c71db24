//! The real PandaSet fixture: COLMAP 3.8's binary model and its text conversion.
use planeforge_colmap::{CameraModel, Reconstruction, Workspace};
use std::path::PathBuf;

fn data() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/pandaset-002-front")
}

fn check_fixture(rec: &Reconstruction) {
    assert_eq!(rec.cameras.len(), 1);
    let cam = &rec.cameras[&1];
    assert_eq!(cam.model, CameraModel::Pinhole);
    assert_eq!((cam.width, cam.height), (1920, 1080));
    assert_eq!(cam.params, vec![1970.0131, 1970.0091, 970.0002, 483.2988]);
    assert_eq!(rec.images.len(), 30);
    assert_eq!(rec.points3d.len(), 4800);
    assert_eq!(rec.num_points2d(), 118_538);
    assert_eq!(rec.num_observations(), 41_366);
    let first = &rec.images[&1];
    assert_eq!(first.name, "50.jpg");
    assert_eq!(first.points2d.len(), 4268);
    assert!((rec.mean_reprojection_error() - 0.684).abs() < 0.001, "{}", rec.mean_reprojection_error());
    assert!((rec.mean_track_length() - 8.62).abs() < 0.005, "{}", rec.mean_track_length());
    // Tracks and keypoints agree in both directions.
    for p in rec.points3d.values() {
        for t in &p.track {
            assert_eq!(rec.images[&t.image_id].points2d[t.point2d_idx as usize].point3d_id, Some(p.id));
        }
    }
}

#[test]
fn reads_binary_model() {
    let rec = Reconstruction::read_binary(&data().join("colmap/sparse/0")).unwrap();
    check_fixture(&rec);
}

#[test]
fn reads_text_model() {
    let rec = Reconstruction::read_text(&data().join("colmap/sparse-txt/0")).unwrap();
    check_fixture(&rec);
}

#[test]
fn text_and_binary_are_identical() {
    let bin = Reconstruction::read(&data().join("colmap/sparse/0")).unwrap();
    let txt = Reconstruction::read(&data().join("colmap/sparse-txt/0")).unwrap();
    // COLMAP writes 17 significant digits, which reads back to the same doubles.
    assert_eq!(bin, txt);
}

#[test]
fn reprojection_of_fixture_points_matches_stored_error() {
    // COLMAP stores per point the mean reprojection error over its track; projecting with our
    // camera and poses must reproduce it.
    let rec = Reconstruction::read(&data().join("colmap/sparse/0")).unwrap();
    let mut worst = 0.0f64;
    for p in rec.points3d.values() {
        let mut sum = 0.0;
        for t in &p.track {
            let im = &rec.images[&t.image_id];
            let cam = &rec.cameras[&im.camera_id];
            let x = im.cam_from_world.transform(&nalgebra::Point3::from(p.xyz));
            let px = cam.project(&x.coords).unwrap();
            sum += (px - im.points2d[t.point2d_idx as usize].xy).norm();
        }
        worst = worst.max((sum / p.track.len() as f64 - p.error).abs());
    }
    assert!(worst < 1e-3, "largest difference from the stored error: {worst} px");
}

#[test]
fn discovers_gt_workspace() {
    let ws = Workspace::discover(&data().join("gt"), None).unwrap();
    assert_eq!(ws.sparse_dir, data().join("gt/sparse/0"));
    assert_eq!(ws.images_dir, data().join("gt/images"));
    assert_eq!(ws.stereo_dir, Some(data().join("gt/stereo")));
    let rec = Reconstruction::read(&ws.sparse_dir).unwrap();
    assert_eq!(rec.images.len(), 30);
    assert_eq!(rec.points3d.len(), 4000);
    assert_eq!(rec.num_observations(), 55_151);
    let cam = &rec.cameras[&1];
    assert_eq!((cam.width, cam.height), (960, 540));
    let depth = ws.depth_map_path("50.jpg", planeforge_colmap::MapKind::Geometric).unwrap();
    let map = planeforge_colmap::DepthMap::read(&depth).unwrap();
    assert_eq!((map.width(), map.height()), (960, 540));
    let valid = map.0.data.iter().filter(|&&d| d > 0.0).count() as f64 / map.0.data.len() as f64;
    assert!(valid > 0.5 && valid < 0.7, "valid fraction {valid}");
}

#[test]
fn discovers_model_dir_and_mapper_layout() {
    let ws = Workspace::discover(&data().join("colmap/sparse/0"), None).unwrap();
    assert_eq!(ws.root, data().join("colmap"));
    assert_eq!(ws.images_dir, data().join("images"));
    assert_eq!(ws.stereo_dir, None);
    let ws = Workspace::discover(&data().join("colmap"), None).unwrap();
    assert_eq!(ws.sparse_dir, data().join("colmap/sparse/0"));
    assert_eq!(ws.num_registered_images().unwrap(), 30);
}
