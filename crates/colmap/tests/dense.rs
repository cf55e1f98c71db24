//! Dense `.bin` maps: the exact header rules, channel-planar layout, round trips, bad input.
use planeforge_colmap::{DenseMap, DepthMap, Error, NormalMap};
use std::fs;
use std::path::Path;

fn le(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

#[test]
fn worked_example_depth() {
    // A 3×2 depth map with values 1..6 row-major.
    let mut bytes = b"3&2&1&".to_vec();
    bytes.extend(le(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]));
    let m = DenseMap::from_bytes(&bytes, Path::new("d.bin")).unwrap();
    assert_eq!((m.width, m.height, m.channels), (3, 2, 1));
    assert_eq!(m.get(1, 0, 0), 4.0);
    assert_eq!(m.get(0, 2, 0), 3.0);
    assert_eq!(m.to_bytes(), bytes);
    let d = DepthMap(m);
    assert_eq!(d.depth(1, 2), 6.0);
}

#[test]
fn normal_maps_are_channel_planar() {
    // All six x components, then all y, then all z.
    let x = [0.1f32, 0.2, 0.3, 0.4, 0.5, 0.6];
    let y = [-0.1f32, -0.2, -0.3, -0.4, -0.5, -0.6];
    let z = [-1.0f32, -0.9, -0.8, -0.7, -0.6, -0.5];
    let mut bytes = b"3&2&3&".to_vec();
    bytes.extend(le(&x));
    bytes.extend(le(&y));
    bytes.extend(le(&z));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("n.geometric.bin");
    fs::write(&path, &bytes).unwrap();
    let n = NormalMap::read(&path).unwrap();
    assert_eq!((n.width(), n.height()), (3, 2));
    assert_eq!(n.normal(1, 1), [0.5, -0.5, -0.6]);
    assert_eq!(n.normal(0, 2), [0.3, -0.3, -0.8]);
    // A normal map is not a depth map.
    let e = DepthMap::read(&path).unwrap_err().to_string();
    assert!(e.contains("n.geometric.bin") && e.contains("expected a map with 1 channel"), "{e}");
}

#[test]
fn write_read_round_trip_full_size() {
    let (w, h) = (1920, 1080);
    let data: Vec<f32> = (0..w * h).map(|i| if i % 7 == 0 { 0.0 } else { i as f32 * 0.001 }).collect();
    let map = DepthMap::new(w, h, data);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("50.jpg.geometric.bin");
    map.0.write(&path).unwrap();
    assert_eq!(fs::metadata(&path).unwrap().len(), "1920&1080&1&".len() as u64 + 4 * (w * h) as u64);
    assert_eq!(DepthMap::read(&path).unwrap(), map);
    assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 1, "no temporary file left");
    // Special values survive bit for bit.
    let odd =
        DenseMap { width: 2, height: 1, channels: 2, data: vec![f32::NAN, -0.0, f32::INFINITY, f32::MIN_POSITIVE] };
    let back = DenseMap::from_bytes(&odd.to_bytes(), Path::new("x")).unwrap();
    let bits = |m: &DenseMap| m.data.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&back), bits(&odd));
}

#[test]
fn inconsistent_maps_are_not_written() {
    let dir = tempfile::tempdir().unwrap();
    let m = DenseMap { width: 3, height: 2, channels: 1, data: vec![0.0; 5] };
    assert!(m.write(&dir.path().join("m.bin")).is_err());
    let m = DenseMap { width: 0, height: 2, channels: 1, data: vec![] };
    assert!(m.write(&dir.path().join("m.bin")).is_err());
    assert_eq!(fs::read_dir(dir.path()).unwrap().count(), 0);
}

fn header_error(bytes: &[u8]) -> (u64, String) {
    match DenseMap::from_bytes(bytes, Path::new("stereo/depth_maps/a.bin")) {
        Err(Error::Binary { path, offset, msg }) => {
            assert_eq!(path, Path::new("stereo/depth_maps/a.bin"));
            (offset, msg)
        }
        Err(other) => panic!("{other}"),
        Ok(_) => panic!("{:?} parsed", String::from_utf8_lossy(bytes)),
    }
}

#[test]
fn bad_headers_and_sizes() {
    let four = le(&[1.0; 4]);
    let with = |h: &str| [h.as_bytes(), &four].concat();
    let cases: Vec<(Vec<u8>, u64, &str)> = vec![
        (vec![], 0, "expected width"),
        (with("2&2&"), 4, "expected channels"),
        (with("2&2&1"), 5, "expected `&` after channels"),
        (with("a&2&1&"), 0, "expected width"),
        (with(" 2&2&1&"), 0, "expected width"),
        (with("+2&2&1&"), 0, "expected width"),
        (with("-2&2&1&"), 0, "expected width"),
        (with("2&&1&"), 2, "expected height"),
        (with("0&2&1&"), 0, "positive"),
        (with("2&2&0&"), 4, "positive"),
        (with("2,2,1,"), 1, "expected `&` after width"),
        (with("1234567890123&1&1&"), 0, "expected width"),
        (with("999999999999&999999999999&4&"), 0, "too large"),
        (with("2&2&2&"), 6, "truncated"),
        (with("1&2&1&"), 6, "trailing data"),
        (with("2&2&1&")[..15].to_vec(), 6, "truncated"),
    ];
    let dir = tempfile::tempdir().unwrap();
    for (bytes, offset, want) in cases {
        let (got, msg) = header_error(&bytes);
        // Reading the file (streamed) reports exactly what parsing the bytes does.
        let file = dir.path().join("a.bin");
        fs::write(&file, &bytes).unwrap();
        match DenseMap::read(&file) {
            Err(Error::Binary { offset: o, msg: m, .. }) => assert_eq!((o, m), (got, msg.clone())),
            other => panic!("{:?}: {other:?}", String::from_utf8_lossy(&bytes)),
        }
        assert!(msg.contains(want), "{:?}: `{msg}` lacks `{want}`", String::from_utf8_lossy(&bytes));
        assert_eq!(got, offset, "{:?}: {msg}", String::from_utf8_lossy(&bytes));
    }
}

#[test]
fn missing_file_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("none.bin");
    match DepthMap::read(&p).unwrap_err() {
        Error::Io { path, .. } => assert_eq!(path, p),
        other => panic!("{other}"),
    }
}

#[test]
fn streamed_read_matches_parsing_for_any_header_length() {
    // Header lengths 6..=15 bytes put the first value at every alignment of the read buffer.
    let dir = tempfile::tempdir().unwrap();
    for (w, h, c) in [(1, 1, 1), (7, 3, 1), (13, 11, 3), (123, 45, 1), (1001, 17, 3), (4097, 1, 1), (16385, 2, 1)] {
        let data: Vec<f32> = (0..w * h * c).map(|i| i as f32 * 0.5 - 3.0).collect();
        let m = DenseMap { width: w, height: h, channels: c, data };
        let path = dir.path().join(format!("{w}x{h}x{c}.bin"));
        m.write(&path).unwrap();
        assert_eq!(DenseMap::read(&path).unwrap(), m);
        assert_eq!(DenseMap::from_bytes(&fs::read(&path).unwrap(), &path).unwrap(), m);
    }
}
