//! Reading and validating a PlaneRecover export; augmentation keeps depth and intrinsics consistent.
mod common;
use common::{write_export, Fixture};
use planeforge_net::data::{make_batch, parse_cam, parse_list, resize_area, Augment, Export, Split};
use rand::SeedableRng;
use std::path::Path;

fn fixture(dir: &Path, frames: usize) {
    write_export(dir, &Fixture { width: 96, height: 64, frames });
}

#[test]
fn reads_an_export_as_planerecover_does() {
    let dir = tempfile::tempdir().unwrap();
    fixture(dir.path(), 3);
    let export = Export::open(dir.path(), Split::Train).unwrap();
    assert_eq!(export.len(), 3);
    assert_eq!((export.width, export.height), (96, 64));
    let s = export.load(1).unwrap();
    assert_eq!(s.k, common::K);
    // Depth is read in centimetres from channel 0 and returned in metres: the road at the
    // bottom row centre is 1.5 / ry metres away.
    let (x, y) = (48usize, 63usize);
    let ry = (y as f32 - 32.0) / 48.0;
    let z = s.depth[y * 96 + x];
    assert!((z - 1.5 / ry).abs() < 0.006, "{z}");
    assert!(s.label.iter().all(|&l| l <= 1) && s.label.contains(&0) && s.label.contains(&1));
    let test = Export::open(dir.path(), Split::Test).unwrap();
    assert_eq!(test.samples[0].stem(), "00_000000");
}

#[test]
fn a_missing_file_is_named_with_its_sample_before_training() {
    let dir = tempfile::tempdir().unwrap();
    fixture(dir.path(), 3);
    std::fs::remove_file(dir.path().join("00/000002_label.png")).unwrap();
    let err = Export::open(dir.path(), Split::Train).unwrap_err().to_string();
    assert!(err.contains("sample `00 000002`") && err.contains("000002_label.png"), "{err}");
    assert!(!err.contains("000001"), "{err}");
}

#[test]
fn a_wrong_size_or_format_is_named_with_its_sample() {
    let dir = tempfile::tempdir().unwrap();
    fixture(dir.path(), 3);
    // A depth map of the wrong size.
    image::ImageBuffer::<image::Rgb<u16>, Vec<u16>>::new(64, 64).save(dir.path().join("00/000001_depth.png")).unwrap();
    // An 8-bit depth map.
    image::GrayImage::new(96, 64).save(dir.path().join("00/000002_depth.png")).unwrap();
    let err = Export::open(dir.path(), Split::Train).unwrap_err().to_string();
    assert!(err.contains("sample `00 000001`") && err.contains("64×64"), "{err}");
    assert!(err.contains("sample `00 000002`") && err.contains("16-bit"), "{err}");
    assert!(err.contains("2 bad sample"), "{err}");

    // An image of another size than the first sample.
    let dir = tempfile::tempdir().unwrap();
    fixture(dir.path(), 2);
    image::RgbImage::new(128, 64).save(dir.path().join("00/000001.jpg")).unwrap();
    let err = Export::open(dir.path(), Split::Train).unwrap_err().to_string();
    assert!(err.contains("sample `00 000001`") && err.contains("128×64"), "{err}");
}

#[test]
fn labels_other_than_0_1_are_refused_with_the_pixel() {
    let dir = tempfile::tempdir().unwrap();
    fixture(dir.path(), 1);
    let mut l = image::GrayImage::new(96, 64);
    l.put_pixel(5, 7, image::Luma([255]));
    l.save(dir.path().join("00/000000_label.png")).unwrap();
    // Refused when the export is opened, before any training step.
    let err = Export::open(dir.path(), Split::Train).unwrap_err().to_string();
    assert!(err.contains("sample `00 000000`") && err.contains("000000_label.png"), "{err}");
    assert!(err.contains("col 5, row 7") && err.contains("255"), "{err}");
}

#[test]
fn list_and_camera_rules() {
    let p = Path::new("train_2.txt");
    let ok = parse_list(p, "29 000608\n01 000001\n").unwrap();
    assert_eq!(ok.len(), 2);
    assert_eq!((ok[0].folder.as_str(), ok[0].frame.as_str()), ("29", "000608"));
    let e = parse_list(p, "29 000608\n01 000001").unwrap_err().to_string();
    assert!(e.contains("final newline"), "{e}");
    let e = parse_list(p, "29 000608\r\n").unwrap_err().to_string();
    assert!(e.contains("line 1") && e.contains("CRLF"), "{e}");
    let e = parse_list(p, "29 000608\n01  000001\n").unwrap_err().to_string();
    assert!(e.contains("line 2"), "{e}");

    let c = Path::new("x_cam.txt");
    let k = parse_cam(c, "133.185088,0.,160.000000,0.,134.587036,96.000000,0.,0.,1.").unwrap();
    assert_eq!(k, [133.185088, 134.587036, 160.0, 96.0]);
    assert!(parse_cam(c, "1,0,2,0,1,2,0,0").unwrap_err().to_string().contains("9"));
    assert!(parse_cam(c, "1,0,2,0,1,2,0,0,1\n1,0,2,0,1,2,0,0,1").is_err());
    assert!(parse_cam(c, "1,0,2,0,x,2,0,0,1").unwrap_err().to_string().contains("field 5"));
}

#[test]
fn area_resize_preserves_the_mean_and_constant_images() {
    let (h, w) = (8, 12);
    let src: Vec<f32> = (0..h * w).map(|i| (i % 7) as f32).collect();
    let out = resize_area(&src, 1, h, w, 9, 13);
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    // Exact for integer factors, close otherwise.
    let down = resize_area(&src, 1, h, w, 4, 6);
    assert!((mean(&down) - mean(&src)).abs() < 1e-5);
    assert!((down[0] - (src[0] + src[1] + src[12] + src[13]) / 4.0).abs() < 1e-6);
    assert!((mean(&out) - mean(&src)).abs() < 0.05);
    let c = resize_area(&vec![3.0; h * w * 3], 3, h, w, 10, 14);
    assert!(c.iter().all(|v| (v - 3.0).abs() < 1e-5));
}

#[test]
fn augmented_batches_keep_depth_and_intrinsics_consistent() {
    // After scale + crop, the depth at a road pixel must still be the road plane's depth
    // through the new intrinsics: the two must move together.
    let dir = tempfile::tempdir().unwrap();
    fixture(dir.path(), 2);
    let export = Export::open(dir.path(), Split::Train).unwrap();
    let data = vec![export.load(0).unwrap(), export.load(1).unwrap()];
    let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
    for _ in 0..5 {
        let b = make_batch(&data, 64, 96, Some(Augment { max_scale: 1.15, ..Default::default() }), &mut rng);
        assert_eq!(b.image.len(), 2 * 3 * 64 * 96);
        let k = b.intrinsics[0];
        let mut checked = 0;
        for y in 50..63 {
            for x in 30..60 {
                let label = b.label[y * 96 + x];
                if label < 1.0 {
                    continue;
                }
                let ry = (y as f32 - k[3]) / k[1];
                let rx = (x as f32 - k[2]) / k[0];
                // Road (y = 1.5) unless the facade is nearer.
                let z_road = 1.5 / ry;
                let z_facade = if rx > 0.0 { 4.0 / rx } else { f32::INFINITY };
                let z = z_road.min(z_facade);
                let got = b.depth[y * 96 + x];
                if z_road < z_facade * 0.8 {
                    assert!((got - z).abs() / z < 0.03, "({x},{y}) {got} vs {z}");
                    checked += 1;
                }
            }
        }
        assert!(checked > 50);
        assert!(b.image.iter().all(|v| (-1.0..=1.0).contains(v)));
    }
}

#[test]
fn flipped_batches_mirror_image_depth_label_and_intrinsics() {
    let dir = tempfile::tempdir().unwrap();
    fixture(dir.path(), 1);
    let export = Export::open(dir.path(), Split::Train).unwrap();
    let data = vec![export.load(0).unwrap()];
    let plain = make_batch(&data, 64, 96, None, &mut rand_pcg::Pcg64::seed_from_u64(1));
    let mirrored = |v: &[f32], c: usize| -> Vec<f32> {
        let mut out = v.to_vec();
        for (ch, plane) in out.chunks_mut(64 * 96).enumerate().take(c) {
            for (y, row) in plane.chunks_mut(96).enumerate() {
                for (x, e) in row.iter_mut().enumerate() {
                    *e = v[ch * 64 * 96 + y * 96 + 95 - x];
                }
            }
        }
        out
    };
    let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
    let (mut flipped, mut kept) = (0, 0);
    for _ in 0..12 {
        let b = make_batch(&data, 64, 96, Some(Augment { max_scale: 1.0, flip: true }), &mut rng);
        if b.image == plain.image {
            kept += 1;
            assert_eq!(b.intrinsics, plain.intrinsics);
            continue;
        }
        flipped += 1;
        assert_eq!(b.image, mirrored(&plain.image, 3));
        assert_eq!(b.depth, mirrored(&plain.depth, 1));
        assert_eq!(b.label, mirrored(&plain.label, 1));
        let (k, k0) = (b.intrinsics[0], plain.intrinsics[0]);
        assert_eq!([k[0], k[1], k[3]], [k0[0], k0[1], k0[3]]);
        assert!((k[2] - (95.0 - k0[2])).abs() < 1e-4);
        // The mirrored world: the facade x = 4 m is now x = −4 m, seen through the new cx.
        let mut checked = 0;
        for y in 20..40 {
            for x in 0..30 {
                let (rx, ry) = ((x as f32 - k[2]) / k[0], (y as f32 - k[3]) / k[1]);
                let z_facade = if rx < 0.0 { -4.0 / rx } else { f32::INFINITY };
                let z_road = if ry > 0.0 { 1.5 / ry } else { f32::INFINITY };
                let got = b.depth[y * 96 + x];
                if z_facade < 0.8 * z_road && z_facade < 40.0 {
                    assert!((got - z_facade).abs() / z_facade < 0.02, "({x},{y}) {got} vs {z_facade}");
                    checked += 1;
                }
            }
        }
        assert!(checked > 20, "{checked} facade pixels checked");
    }
    assert!(flipped > 0 && kept > 0, "{flipped} flipped, {kept} kept");
}
