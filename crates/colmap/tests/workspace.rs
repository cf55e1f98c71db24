//! Workspace discovery: mapper output (`sparse/<n>`), undistorted dense workspaces (`sparse/`),
//! and model directories given directly.
mod common;
use common::synthetic;
use planeforge_colmap::{MapKind, Reconstruction, Workspace};
use std::fs;

fn model_with_images(n: usize) -> Reconstruction {
    let mut rec = synthetic(0..=4);
    let keep: Vec<u32> = rec.images.keys().copied().take(n).collect();
    rec.images.retain(|id, _| keep.contains(id));
    rec.points3d.retain(|_, p| p.track.iter().all(|t| keep.contains(&t.image_id)));
    let used: std::collections::HashSet<u64> = rec.points3d.keys().copied().collect();
    for im in rec.images.values_mut() {
        for p in &mut im.points2d {
            p.point3d_id = p.point3d_id.filter(|id| used.contains(id));
        }
    }
    rec
}

#[test]
fn mapper_output_picks_the_model_with_most_images() {
    let ws = tempfile::tempdir().unwrap();
    let root = ws.path();
    model_with_images(4).write_binary(&root.join("sparse/0")).unwrap();
    model_with_images(9).write_binary(&root.join("sparse/1")).unwrap();
    model_with_images(12).write_text(&root.join("sparse/2")).unwrap();
    model_with_images(7).write_binary(&root.join("sparse/10")).unwrap();
    // Not a numbered model folder: ignored even though it is larger.
    model_with_images(15).write_binary(&root.join("sparse/backup")).unwrap();
    // A numbered folder without a complete model: ignored.
    fs::create_dir_all(root.join("sparse/3")).unwrap();
    fs::write(root.join("sparse/3/cameras.bin"), b"").unwrap();
    fs::create_dir_all(root.join("images")).unwrap();
    let found = Workspace::discover(root, None).unwrap();
    assert_eq!(found.sparse_dir, root.join("sparse/2"));
    assert_eq!(found.root, root);
    assert_eq!(found.images_dir, root.join("images"));
    assert_eq!(found.stereo_dir, None);
    assert_eq!(found.num_registered_images().unwrap(), 12);
    // Named models win over size.
    assert_eq!(Workspace::discover(root, Some("0")).unwrap().sparse_dir, root.join("sparse/0"));
    assert_eq!(Workspace::discover(root, Some("10")).unwrap().num_registered_images().unwrap(), 7);
    let e = Workspace::discover(root, Some("3")).unwrap_err().to_string();
    assert!(e.contains("sparse/3") && e.contains("no COLMAP model `3`"), "{e}");
}

#[test]
fn ties_go_to_the_lowest_number() {
    let ws = tempfile::tempdir().unwrap();
    model_with_images(5).write_binary(&ws.path().join("sparse/1")).unwrap();
    model_with_images(5).write_binary(&ws.path().join("sparse/0")).unwrap();
    assert_eq!(Workspace::discover(ws.path(), None).unwrap().sparse_dir, ws.path().join("sparse/0"));
}

#[test]
fn undistorted_dense_workspace() {
    let ws = tempfile::tempdir().unwrap();
    let root = ws.path();
    model_with_images(6).write_binary(&root.join("sparse")).unwrap();
    fs::create_dir_all(root.join("images")).unwrap();
    fs::create_dir_all(root.join("stereo/depth_maps")).unwrap();
    let found = Workspace::discover(root, None).unwrap();
    assert_eq!(found.sparse_dir, root.join("sparse"));
    assert_eq!(found.stereo_dir, Some(root.join("stereo")));
    assert_eq!(
        found.depth_map_path("seq/a.jpg", MapKind::Geometric).unwrap(),
        root.join("stereo/depth_maps/seq/a.jpg.geometric.bin")
    );
    assert_eq!(
        found.normal_map_path("b.png", MapKind::Photometric).unwrap(),
        root.join("stereo/normal_maps/b.png.photometric.bin")
    );
    // The model directory itself gives the same workspace.
    let direct = Workspace::discover(&root.join("sparse"), None).unwrap();
    assert_eq!(direct.root, root);
    assert_eq!(direct.sparse_dir, root.join("sparse"));
    assert_eq!(direct.stereo_dir, Some(root.join("stereo")));
}

#[test]
fn nothing_to_find() {
    let ws = tempfile::tempdir().unwrap();
    fs::create_dir_all(ws.path().join("sparse/0")).unwrap();
    let e = Workspace::discover(ws.path(), None).unwrap_err().to_string();
    assert!(e.contains("no COLMAP model found"), "{e}");
    let e = Workspace::discover(&ws.path().join("missing"), None).unwrap_err().to_string();
    assert!(e.contains("missing") && e.contains("not found"), "{e}");
}
