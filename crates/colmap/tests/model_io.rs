//! Sparse model write → read round trips, format choice, and tolerance of COLMAP ≥ 3.12 files.
mod common;
use common::{data, synthetic};
use planeforge_colmap::{model_format, Format, Reconstruction};
use std::fs;

#[test]
fn pandaset_round_trips_exactly_in_both_formats() {
    let rec = Reconstruction::read(&data().join("colmap/sparse/0")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    rec.write_binary(&dir.path().join("bin")).unwrap();
    rec.write_text(&dir.path().join("txt")).unwrap();
    assert_eq!(Reconstruction::read_binary(&dir.path().join("bin")).unwrap(), rec);
    assert_eq!(Reconstruction::read_text(&dir.path().join("txt")).unwrap(), rec);
    // COLMAP's own binary files come back byte for byte, except that COLMAP writes points in
    // hash-map order and planeforge in id order.
    for name in ["cameras.bin", "images.bin", "points3D.bin"] {
        let ours = fs::read(dir.path().join("bin").join(name)).unwrap();
        let theirs = fs::read(data().join("colmap/sparse/0").join(name)).unwrap();
        if name == "points3D.bin" {
            assert_eq!(ours.len(), theirs.len());
        } else {
            assert!(ours == theirs, "{name} differs");
        }
    }
    assert_eq!(fs::metadata(dir.path().join("bin/cameras.bin")).unwrap().len(), 64);
}

#[test]
fn synthetic_model_with_every_camera_model_round_trips() {
    let rec = synthetic(0..=17);
    assert_eq!(rec.cameras.len(), 18);
    let dir = tempfile::tempdir().unwrap();
    for (sub, text) in [("b", false), ("t", true)] {
        let d = dir.path().join(sub).join("nested");
        if text {
            rec.write_text(&d).unwrap();
        } else {
            rec.write_binary(&d).unwrap();
        }
        let back = Reconstruction::read(&d).unwrap();
        assert_eq!(back, rec, "{sub}");
        // Bit-exact, not merely equal: -0.0 == 0.0 would hide a sign loss.
        for (a, b) in back.cameras.values().zip(rec.cameras.values()) {
            for (x, y) in a.params.iter().zip(&b.params) {
                assert_eq!(x.to_bits(), y.to_bits());
            }
        }
        // Written again, the files are identical: the writers are deterministic.
        let again = dir.path().join(sub).join("again");
        if text {
            back.write_text(&again).unwrap();
        } else {
            back.write_binary(&again).unwrap();
        }
        for name in fs::read_dir(&d).unwrap() {
            let name = name.unwrap().file_name();
            assert_eq!(fs::read(d.join(&name)).unwrap(), fs::read(again.join(&name)).unwrap());
        }
    }
}

#[test]
fn writes_leave_no_temporary_files() {
    let dir = tempfile::tempdir().unwrap();
    let rec = synthetic(0..=2);
    rec.write_binary(dir.path()).unwrap();
    rec.write_binary(dir.path()).unwrap();
    rec.write_text(dir.path()).unwrap();
    let mut names: Vec<String> =
        fs::read_dir(dir.path()).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    names.sort();
    assert_eq!(names, ["cameras.bin", "cameras.txt", "images.bin", "images.txt", "points3D.bin", "points3D.txt"]);
}

#[test]
fn binary_is_preferred_only_when_complete() {
    let dir = tempfile::tempdir().unwrap();
    let a = synthetic(0..=1);
    let b = synthetic(0..=3);
    a.write_text(dir.path()).unwrap();
    assert_eq!(model_format(dir.path()), Some(Format::Text));
    b.write_binary(dir.path()).unwrap();
    assert_eq!(model_format(dir.path()), Some(Format::Binary));
    assert_eq!(Reconstruction::read(dir.path()).unwrap(), b);
    fs::remove_file(dir.path().join("points3D.bin")).unwrap();
    assert_eq!(Reconstruction::read(dir.path()).unwrap(), a);
}

#[test]
fn rigs_and_frames_files_are_ignored() {
    let dir = tempfile::tempdir().unwrap();
    let rec = synthetic(0..=1);
    rec.write_binary(dir.path()).unwrap();
    rec.write_text(dir.path()).unwrap();
    // As written by COLMAP 3.12 for single-camera data.
    fs::write(dir.path().join("rigs.txt"), "# Rig calib list\n1 1 CAMERA 10\n").unwrap();
    fs::write(dir.path().join("frames.txt"), "1 1 1 0 0 0 0 0 0 1 CAMERA 10 1\n").unwrap();
    fs::write(dir.path().join("rigs.bin"), [1u8, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0, 10, 0, 0, 0])
        .unwrap();
    fs::write(dir.path().join("frames.bin"), [0u8; 3]).unwrap();
    assert_eq!(Reconstruction::read_binary(dir.path()).unwrap(), rec);
    assert_eq!(Reconstruction::read_text(dir.path()).unwrap(), rec);
}

#[test]
fn text_with_empty_keypoint_lines_and_missing_points() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join("cameras.txt"), "# c\n\n1 SIMPLE_PINHOLE 100 80 90 50 40\n").unwrap();
    // Image 1 has an empty keypoint line; image 2 is the last line of a file without a final newline.
    fs::write(
        dir.path().join("images.txt"),
        "# Image list\n#   IMAGE_ID ...\n1 1 0 0 0 0 0 0 1 a.jpg\n\n\n2 1 0 0 0 1 2 3 1 b.jpg\r\n1.5 2.5 -1 3 4 7\r\n3 1 0 0 0 0 0 1 1 c.jpg",
    )
    .unwrap();
    fs::write(dir.path().join("points3D.txt"), "7 1 2 3 255 0 10 0.5 2 1\n").unwrap();
    let rec = Reconstruction::read(dir.path()).unwrap();
    assert_eq!(rec.images.len(), 3);
    assert!(rec.images[&1].points2d.is_empty());
    assert!(rec.images[&3].points2d.is_empty());
    let p = &rec.images[&2].points2d;
    assert_eq!((p[0].xy.x, p[0].xy.y, p[0].point3d_id), (1.5, 2.5, None));
    assert_eq!(p[1].point3d_id, Some(7));
    assert_eq!(rec.images[&2].cam_from_world.translation, nalgebra::Vector3::new(1.0, 2.0, 3.0));
    assert_eq!(rec.points3d[&7].rgb, [255, 0, 10]);
    // -1 in text is u64::MAX in binary.
    rec.write_binary(dir.path()).unwrap();
    let bytes = fs::read(dir.path().join("images.bin")).unwrap();
    assert!(bytes.windows(8).any(|w| w == u64::MAX.to_le_bytes()));
    assert_eq!(Reconstruction::read_binary(dir.path()).unwrap(), rec);
}

#[test]
fn names_with_spaces_cannot_go_to_text() {
    let mut rec = synthetic(0..=0);
    rec.images.get_mut(&1).unwrap().name = "with space.jpg".into();
    let dir = tempfile::tempdir().unwrap();
    let err = rec.write_text(dir.path()).unwrap_err().to_string();
    assert!(err.contains("whitespace"), "{err}");
    // Nothing was written.
    assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 0);
    rec.write_binary(dir.path()).unwrap();
    assert_eq!(Reconstruction::read_binary(dir.path()).unwrap(), rec);
}

#[test]
fn non_finite_values_are_not_written() {
    let mut rec = synthetic(0..=0);
    rec.points3d.values_mut().next().unwrap().xyz.x = f64::NAN;
    let dir = tempfile::tempdir().unwrap();
    assert!(rec.write_binary(dir.path()).is_err());
    assert!(rec.write_text(dir.path()).is_err());
}
