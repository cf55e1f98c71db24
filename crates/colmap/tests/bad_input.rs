//! Corrupt, truncated and malformed model files give an error naming the file and the line or
//! byte offset, never a panic.
mod common;
use common::{synthetic, Lcg};
use planeforge_colmap::binary::{parse_cameras_binary, parse_images_binary, parse_points3d_binary};
use planeforge_colmap::text::{parse_cameras_text, parse_images_text, parse_points3d_text};
use planeforge_colmap::{Error, Reconstruction};
use std::fs;
use std::path::Path;

fn binary_files() -> Vec<(&'static str, Vec<u8>)> {
    let dir = tempfile::tempdir().unwrap();
    synthetic(0..=17).write_binary(dir.path()).unwrap();
    ["cameras.bin", "images.bin", "points3D.bin"]
        .into_iter()
        .map(|n| (n, fs::read(dir.path().join(n)).unwrap()))
        .collect()
}

fn parse_binary(name: &str, bytes: &[u8]) -> planeforge_colmap::Result<usize> {
    let path = Path::new(name);
    match name {
        "cameras.bin" => parse_cameras_binary(bytes, path).map(|m| m.len()),
        "images.bin" => parse_images_binary(bytes, path).map(|m| m.len()),
        _ => parse_points3d_binary(bytes, path).map(|m| m.len()),
    }
}

fn binary_offset(e: &Error) -> u64 {
    match e {
        Error::Binary { offset, .. } => *offset,
        other => panic!("expected a binary error, got {other}"),
    }
}

#[test]
fn every_truncation_of_a_binary_file_is_an_error_with_offset() {
    for (name, bytes) in binary_files() {
        assert!(parse_binary(name, &bytes).is_ok());
        for n in 0..bytes.len() {
            let e = parse_binary(name, &bytes[..n]).unwrap_err();
            let msg = e.to_string();
            assert!(msg.starts_with(&format!("{name}: at byte ")), "{msg}");
            assert!(binary_offset(&e) <= n as u64, "{msg}");
        }
    }
}

#[test]
fn trailing_bytes_and_wrong_counts_are_errors() {
    for (name, bytes) in binary_files() {
        let mut longer = bytes.clone();
        longer.push(0);
        let msg = parse_binary(name, &longer).unwrap_err().to_string();
        assert!(msg.contains("unexpected bytes after the last"), "{msg}");
        let n = u64::from_le_bytes(bytes[..8].try_into().unwrap());
        for wrong in [n - 1, n + 1, u64::MAX, 1 << 40] {
            let mut b = bytes.clone();
            b[..8].copy_from_slice(&wrong.to_le_bytes());
            let e = parse_binary(name, &b).unwrap_err();
            assert!(e.to_string().starts_with(name), "{e}");
        }
    }
}

#[test]
fn unknown_model_id_is_named() {
    let mut b = binary_files().remove(0).1;
    // First camera: count (8) + camera_id (4), then the model id.
    b[12..16].copy_from_slice(&42i32.to_le_bytes());
    let e = parse_cameras_binary(&b, Path::new("sparse/cameras.bin")).unwrap_err();
    assert_eq!(binary_offset(&e), 12);
    assert!(e.to_string().contains("unknown camera model id 42"), "{e}");
    b[12..16].copy_from_slice(&(-1i32).to_le_bytes());
    assert!(parse_cameras_binary(&b, Path::new("c.bin")).unwrap_err().to_string().contains("id -1"));
}

#[test]
fn non_finite_binary_values_are_rejected_at_their_offset() {
    let files = binary_files();
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        // cameras.bin: the first parameter of the first camera.
        let mut c = files[0].1.clone();
        c[32..40].copy_from_slice(&bad.to_le_bytes());
        let e = parse_cameras_binary(&c, Path::new("cameras.bin")).unwrap_err();
        assert_eq!(binary_offset(&e), 32, "{e}");
        assert!(e.to_string().contains("must be finite"));
        // images.bin: tx of the first image.
        let mut i = files[1].1.clone();
        i[44..52].copy_from_slice(&bad.to_le_bytes());
        assert_eq!(binary_offset(&parse_images_binary(&i, Path::new("images.bin")).unwrap_err()), 44);
        // points3D.bin: y of the first point.
        let mut p = files[2].1.clone();
        p[24..32].copy_from_slice(&bad.to_le_bytes());
        assert_eq!(binary_offset(&parse_points3d_binary(&p, Path::new("points3D.bin")).unwrap_err()), 24);
    }
}

#[test]
fn broken_image_records() {
    let i = binary_files().remove(1).1;
    // A zero quaternion is no rotation.
    let mut b = i.clone();
    b[12..44].fill(0);
    let e = parse_images_binary(&b, Path::new("images.bin")).unwrap_err();
    assert_eq!(binary_offset(&e), 12);
    assert!(e.to_string().contains("not a rotation"), "{e}");
    // The last image has no keypoints: its name's NUL and its keypoint count end the file.
    // Without them the name runs to the end of the file.
    let mut b = i.clone();
    let n = b.len();
    b[n - 9..].fill(b'x');
    let e = parse_images_binary(&b, Path::new("images.bin")).unwrap_err();
    assert!(e.to_string().contains("no terminating NUL"), "{e}");
    let name_at = 8 + 4 + 56 + 4;
    // Invalid UTF-8 in the name.
    let mut b = i.clone();
    b[name_at] = 0xff;
    let e = parse_images_binary(&b, Path::new("images.bin")).unwrap_err();
    assert_eq!(binary_offset(&e), name_at as u64);
    assert!(e.to_string().contains("not valid UTF-8"));
    // Two records with the same id.
    let one = synthetic(0..=0);
    let mut two = one.images.clone();
    let mut im = two[&2].clone();
    im.id = 1;
    two.insert(2, im);
    let bytes = planeforge_colmap::binary::images_to_binary(&two).unwrap();
    let e = parse_images_binary(&bytes, Path::new("images.bin")).unwrap_err();
    assert!(e.to_string().contains("duplicate image id 1"), "{e}");
}

#[test]
fn random_corruption_never_panics() {
    let mut g = Lcg(99);
    for (name, bytes) in binary_files() {
        for _ in 0..2000 {
            let mut b = bytes.clone();
            for _ in 0..3 {
                let at = ((g.next() + 1.0) / 2.0 * b.len() as f64) as usize % b.len();
                b[at] = (g.next() * 255.0) as i64 as u8;
            }
            // Either parse is fine; reaching here without a panic is the point, and an error
            // must still name the file.
            if let Err(e) = parse_binary(name, &b) {
                assert!(e.to_string().starts_with(name));
            }
        }
    }
}

fn text_error(kind: &str, text: &str) -> (usize, String) {
    let path = Path::new(kind);
    let r = match kind {
        "cameras.txt" => parse_cameras_text(text, path).map(|_| ()),
        "images.txt" => parse_images_text(text, path).map(|_| ()),
        _ => parse_points3d_text(text, path).map(|_| ()),
    };
    match r {
        Err(Error::Text { path: p, line, msg }) => {
            assert_eq!(p, path);
            (line, msg)
        }
        Err(other) => panic!("{kind}: expected a text error, got {other}"),
        Ok(()) => panic!("{kind}: {text:?} parsed"),
    }
}

#[test]
fn malformed_text_lines_name_file_and_line() {
    let cam = "1 PINHOLE 1920 1080 1 2 3 4";
    let cases: &[(&str, String, usize, &str)] = &[
        ("cameras.txt", format!("# h\n{cam}\n2 PINHOLE 10 abc 1 2 3 4"), 3, "field 4: expected HEIGHT"),
        ("cameras.txt", "1 PINHOLE 10 10 1 2 3".into(), 1, "expected parameter 4 of PINHOLE"),
        ("cameras.txt", "1 PINHOLE 10 10 1 2 3 4 5".into(), 1, "unexpected `5`"),
        ("cameras.txt", "1 FISHEYE_X 10 10 1".into(), 1, "unknown camera model `FISHEYE_X`"),
        ("cameras.txt", "1 PINHOLE 10 10 nan 2 3 4".into(), 1, "must be finite"),
        ("cameras.txt", "1 PINHOLE 10 10 1 inf 3 4".into(), 1, "must be finite"),
        ("cameras.txt", "-1 PINHOLE 10 10 1 2 3 4".into(), 1, "expected CAMERA_ID"),
        ("cameras.txt", "1 PINHOLE -10 10 1 2 3 4".into(), 1, "expected WIDTH"),
        ("cameras.txt", format!("{cam}\n\n{cam}"), 3, "duplicate camera id 1"),
        ("images.txt", "1 1 0 0 0 0 0 0 1 a.jpg\n1 2 -1 3".into(), 2, "not a multiple of 3"),
        ("images.txt", "1 1 0 0 0 0 0 0 1 a.jpg\n1 2 -2".into(), 2, "expected POINT3D_ID"),
        ("images.txt", "1 1 0 0 0 0 0 0 1 a.jpg\n1 NaN 5".into(), 2, "must be finite"),
        ("images.txt", "# x\n1 1 0 0 0 0 0 0 1 my photo.jpg\n".into(), 2, "names with spaces"),
        ("images.txt", "1 1 0 0 0 0 0 0 1\n\n".into(), 1, "expected NAME"),
        ("images.txt", "1 0 0 0 0 0 0 0 1 a.jpg\n\n".into(), 1, "not a rotation"),
        ("images.txt", "1 1 0 0 0 0 0 0 1 a.jpg\n\n1 1 0 0 0 0 0 0 1 b.jpg\n".into(), 3, "duplicate image id 1"),
        ("images.txt", "1 1 0 0 0 0 0 0 x a.jpg\n\n".into(), 1, "expected CAMERA_ID"),
        ("points3D.txt", "1 0 0 0 1 2 3 0.5 1 2 3".into(), 1, "pairs"),
        ("points3D.txt", "1 0 0 0 1 2 300 0.5".into(), 1, "field 7: expected B (integer 0-255)"),
        ("points3D.txt", "\n\n1 0 0 0 1 2 3 0.5 1 x".into(), 3, "field 10: expected POINT2D_IDX"),
        ("points3D.txt", "1 0 0 -inf 1 2 3 0.5".into(), 1, "must be finite"),
        ("points3D.txt", "1 0 0 0 1 2 3".into(), 1, "expected ERROR"),
    ];
    for (kind, text, line, want) in cases {
        let (got_line, msg) = text_error(kind, text);
        assert_eq!(got_line, *line, "{kind} {text:?}: {msg}");
        assert!(msg.contains(want), "{kind} {text:?}: `{msg}` lacks `{want}`");
    }
}

fn write_model(dir: &Path, cameras: &str, images: &str, points: &str) {
    fs::write(dir.join("cameras.txt"), cameras).unwrap();
    fs::write(dir.join("images.txt"), images).unwrap();
    fs::write(dir.join("points3D.txt"), points).unwrap();
}

#[test]
fn missing_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let e = Reconstruction::read(dir.path()).unwrap_err().to_string();
    assert!(e.contains(&dir.path().display().to_string()) && e.contains("no COLMAP model"), "{e}");
    write_model(dir.path(), "", "", "");
    fs::remove_file(dir.path().join("points3D.txt")).unwrap();
    match Reconstruction::read_text(dir.path()).unwrap_err() {
        Error::Io { path, .. } => assert_eq!(path, dir.path().join("points3D.txt")),
        other => panic!("{other}"),
    }
    match Reconstruction::read_binary(dir.path()).unwrap_err() {
        Error::Io { path, .. } => assert_eq!(path, dir.path().join("cameras.bin")),
        other => panic!("{other}"),
    }
}

#[test]
fn dangling_references_are_errors() {
    let dir = tempfile::tempdir().unwrap();
    let cams = "1 SIMPLE_PINHOLE 10 10 5 5 5\n";
    write_model(dir.path(), cams, "1 1 0 0 0 0 0 0 2 a.jpg\n\n", "");
    let e = Reconstruction::read(dir.path()).unwrap_err().to_string();
    assert!(e.contains("images.txt") && e.contains("refers to camera 2"), "{e}");
    write_model(dir.path(), cams, "1 1 0 0 0 0 0 0 1 a.jpg\n1 1 5\n", "5 0 0 1 0 0 0 0 1 0 1 1\n");
    let e = Reconstruction::read(dir.path()).unwrap_err().to_string();
    assert!(e.contains("points3D.txt") && e.contains("(image 1, keypoint 1)"), "{e}");
    write_model(dir.path(), cams, "1 1 0 0 0 0 0 0 1 a.jpg\n1 1 5\n", "5 0 0 1 0 0 0 0 7 0\n");
    assert!(Reconstruction::read(dir.path()).unwrap_err().to_string().contains("(image 7, keypoint 0)"));
    write_model(dir.path(), cams, "1 1 0 0 0 0 0 0 1 a.jpg\n1 1 5\n", "5 0 0 1 0 0 0 0 1 0\n");
    assert!(Reconstruction::read(dir.path()).is_ok());
}

#[test]
fn invalid_utf8_text_names_the_line() {
    let dir = tempfile::tempdir().unwrap();
    write_model(dir.path(), "1 SIMPLE_PINHOLE 10 10 5 5 5\n", "", "");
    fs::write(dir.path().join("images.txt"), b"# ok\n# ok\n1 1 0 0 0 0 0 0 1 \xff.jpg\n\n").unwrap();
    match Reconstruction::read_text(dir.path()).unwrap_err() {
        Error::Text { path, line, msg } => {
            assert_eq!(path, dir.path().join("images.txt"));
            assert_eq!(line, 3);
            assert!(msg.contains("UTF-8"));
        }
        other => panic!("{other}"),
    }
}
