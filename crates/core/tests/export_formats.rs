//! Export of a small propagated project with known geometry, read back the way each consumer
//! reads it: PlaneRecover's loader rules, our LabelMe reader, a COCO schema check, NumPy headers,
//! a PLY parser.
mod export_common;
use export_common::*;
use image::DynamicImage;
use nalgebra::{Point3, Vector3};
use planeforge_core::export::{self, split::SplitRule, ExportOptions, Format, NoProgress};
use planeforge_core::labels::raster::{labelled_planes, rasterise};
use planeforge_core::labels::LabelFile;
use std::path::Path;

fn opts(format: Format) -> ExportOptions {
    let size = (format == Format::PlaneRecover).then(|| "24x32".parse().unwrap());
    ExportOptions { format, size, split: SplitRule::Every(2), ..ExportOptions::default() }
}

/// Export size of the fixture: 80×48 is cropped to 64×48 (x from 8) and halved.
const EH: usize = 24;
const EW: usize = 32;

fn source_pixel(c: usize, r: usize) -> (usize, usize) {
    // Centre (c + 0.5, r + 0.5) of the export pixel → source 8 + 2(c + 0.5), 2(r + 0.5) → floor.
    (8 + 2 * c + 1, 2 * r + 1)
}

fn cam_txt(path: &Path) -> [f64; 9] {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(!text.contains('\n'), "{} must be one line without a newline", path.display());
    let v: Vec<f64> = text.split(',').map(|s| s.parse().unwrap()).collect();
    assert_eq!(v.len(), 9);
    v.try_into().unwrap()
}

#[test]
fn planerecover_samples_load_with_the_loader_rules() {
    let fx = build();
    let out = fx.root.join("pr");
    let r = export::export(&[fx.project.clone()], &out, &opts(Format::PlaneRecover), &NoProgress).unwrap();
    assert_eq!((r.frames, r.train, r.test), (6, 3, 3));
    // List files: names from the counts, "SS FFFFFF\n" lines, LF only, final newline.
    let train = std::fs::read_to_string(out.join("train_3.txt")).unwrap();
    let test = std::fs::read_to_string(out.join("tst_3.txt")).unwrap();
    assert_eq!(train, "00 000000\n00 000001\n00 000002\n");
    assert_eq!(test, "00 000003\n00 000004\n00 000005\n", "the second key-frame window is the test window");
    let mut sky = 0;
    for line in train.lines().chain(test.lines()) {
        // PlaneRecover: folder = split(' ')[0], frame = split(' ')[1][:-1] on the raw line.
        let raw = format!("{line}\n");
        let parts: Vec<&str> = raw.split(' ').collect();
        assert_eq!(parts.len(), 2);
        let (folder, frame) = (parts[0], &parts[1][..parts[1].len() - 1]);
        let k: usize = frame.parse().unwrap();
        let t = &fx.truth[k];
        let base = out.join(folder).join(frame);
        let img = image::open(format!("{}.jpg", base.display())).unwrap();
        assert!(matches!(img, DynamicImage::ImageRgb8(_)), "JPEG must be 3-channel 8-bit");
        assert_eq!((img.width(), img.height()), (EW as u32, EH as u32));
        let depth = match image::open(format!("{}_depth.png", base.display())).unwrap() {
            DynamicImage::ImageRgb16(d) => d,
            other => panic!("depth must be 16-bit RGB, got {:?}", other.color()),
        };
        let label = match image::open(format!("{}_label.png", base.display())).unwrap() {
            DynamicImage::ImageLuma8(l) => l,
            other => panic!("label must be 8-bit grey, got {:?}", other.color()),
        };
        assert_eq!((label.width(), label.height(), depth.width(), depth.height()), (32, 24, 32, 24));
        for rr in 0..EH {
            for c in 0..EW {
                let (sc, sr) = source_pixel(c, rr);
                let px = depth.get_pixel(c as u32, rr as u32).0;
                assert!(px[0] == px[1] && px[1] == px[2], "depth channels differ");
                let want = t.depth[sr * W + sc] as f64 * 100.0;
                assert!((px[0] as f64 - want).abs() <= 0.51, "depth at ({c},{rr}): {} cm vs {want}", px[0]);
                sky += (px[0] == 0) as usize;
                let l = label.get_pixel(c as u32, rr as u32).0[0];
                assert!(l <= 1, "label values must be 0/1");
                assert_eq!(l == 1, t.plane[sr * W + sc].is_some(), "label at ({c},{rr})");
            }
        }
        // cam.txt reprojects 3-D points to the export pixel holding them, PlaneRecover's grid.
        let k9 = cam_txt(Path::new(&format!("{}_cam.txt", base.display())));
        assert_eq!([k9[1], k9[3], k9[6], k9[7], k9[8]], [0.0, 0.0, 0.0, 0.0, 1.0]);
        let (kfx, kcx, kfy, kcy) = (k9[0], k9[2], k9[4], k9[5]);
        let mut checked = 0;
        for sr in 0..H {
            for sc in 8..72 {
                let z = t.depth[sr * W + sc] as f64;
                if z <= 0.0 {
                    continue;
                }
                let world = t.pose.inverse().transform(&Point3::from(ray(sc as f64 + 0.5, sr as f64 + 0.5) * z));
                let x = t.pose.transform(&world);
                let (u, v) = (kfx * x.x / x.z + kcx, kfy * x.y / x.z + kcy);
                let (ec, er) = (((sc - 8) / 2) as f64, (sr / 2) as f64);
                assert!(
                    (u - ec).abs() <= 0.5 + 1e-9 && (v - er).abs() <= 0.5 + 1e-9,
                    "({sc},{sr}) → ({u},{v}) not in ({ec},{er})"
                );
                checked += 1;
            }
        }
        assert!(checked > 1000);
    }
    assert!(sky > 0, "the sky must export as depth 0");
    assert_eq!(r.depth.invalid as usize, sky);

    // Evaluation files for the test frames, readable as an out/ folder at 24×32.
    let eval = out.join("eval");
    let cams: serde_json::Value = serde_json::from_slice(&std::fs::read(eval.join("cameras.json")).unwrap()).unwrap();
    for k in 3..6 {
        let stem = format!("00_{k:06}");
        let (labels, planes) = planeforge_core::out::read_frame(&eval, &stem).unwrap();
        assert_eq!((labels.width(), labels.height(), planes.width, planes.height), (32, 24, 32, 24));
        let mut seen = std::collections::BTreeSet::new();
        for rr in 0..EH {
            for c in 0..EW {
                let v = labels.get_pixel(c as u32, rr as u32).0[0];
                let (sc, sr) = source_pixel(c, rr);
                let id = planes.labels.iter().find(|l| l.label == v as u32).map(|l| l.plane_id);
                assert_eq!(id, fx.truth[k].plane[sr * W + sc], "eval label at ({c},{rr}) of frame {k}");
                seen.insert(v);
            }
        }
        let values: Vec<u32> = planes.labels.iter().map(|l| l.label).collect();
        assert_eq!(values, (1..=values.len() as u32).collect::<Vec<_>>(), "labels are contiguous");
        for l in &planes.labels {
            assert_eq!(l.pixels, labels.as_raw().iter().filter(|&&v| v as u32 == l.label).count() as u64);
        }
        assert_eq!(cams[&stem]["width"], 32);
        assert!((cams[&stem]["fx"].as_f64().unwrap() - 20.0).abs() < 1e-9);
    }
    assert!(!eval.join("planes/00_000000.json").exists(), "training frames get no evaluation files");
}

#[test]
fn rerun_with_overwrite_is_byte_identical_and_needed() {
    let fx = build();
    let out = fx.root.join("pr");
    let mut o = opts(Format::PlaneRecover);
    export::export(&[fx.project.clone()], &out, &o, &NoProgress).unwrap();
    let first = tree(&out);
    let err = export::export(&[fx.project.clone()], &out, &o, &NoProgress).unwrap_err().to_string();
    assert!(err.contains("not empty") && err.contains("--overwrite"), "{err}");
    o.overwrite = true;
    export::export(&[fx.project.clone()], &out, &o, &NoProgress).unwrap();
    let second = tree(&out);
    let names = |t: &[(String, Vec<u8>)]| t.iter().map(|f| f.0.clone()).collect::<Vec<_>>();
    assert_eq!(names(&second), names(&first));
    let differ: Vec<&String> = first.iter().zip(&second).filter(|(a, b)| a.1 != b.1).map(|(a, _)| &a.0).collect();
    assert!(differ.is_empty(), "a second run writes the same bytes; differ: {differ:?}");
    // A different split removes the evaluation files of frames that are no longer test frames.
    o.split = SplitRule::None;
    export::export(&[fx.project.clone()], &out, &o, &NoProgress).unwrap();
    assert!(!out.join("eval/planes/00_000003.json").exists());
    assert!(out.join("train_6.txt").exists() && !out.join("train_3.txt").exists());
}

#[test]
fn two_sequences_and_per_frame_split() {
    let (a, b) = (build(), build());
    let out = a.root.join("two");
    let o = ExportOptions { split: SplitRule::Every(3), split_per_frame: true, ..opts(Format::PlaneRecover) };
    let r = export::export(&[a.project.clone(), b.project.clone()], &out, &o, &NoProgress).unwrap();
    assert_eq!((r.sequences, r.frames, r.test), (2, 12, 4));
    let test = std::fs::read_to_string(out.join("tst_4.txt")).unwrap();
    assert_eq!(test, "00 000002\n00 000005\n01 000002\n01 000005\n");
    assert!(out.join("01/000005_cam.txt").is_file());
}

#[test]
fn labelme_export_round_trips_through_our_reader() {
    let fx = build();
    let out = fx.root.join("lm");
    export::export(&[fx.project.clone()], &out, &opts(Format::LabelMe), &NoProgress).unwrap();
    let mut holes = 0;
    for t in &fx.truth {
        let json = out.join("00").join(format!("{}.json", t.stem));
        let file = LabelFile::read(&json).unwrap();
        assert_eq!((file.image_width, file.image_height), (W as u32, H as u32));
        assert!(out.join("00").join(&file.image_path).is_file(), "imagePath is relative to the JSON");
        assert!(file.image_data.is_none());
        holes += file.shapes.iter().filter(|s| s.is_hole()).count();
        let planes = labelled_planes(&file);
        let ids: std::collections::BTreeSet<u32> = t.plane.iter().flatten().copied().collect();
        assert_eq!(planes.iter().map(|p| p.plane_id).collect::<std::collections::BTreeSet<_>>(), ids);
        for p in &planes {
            let m = rasterise(p, file.image_width, file.image_height, W, H);
            for i in 0..W * H {
                assert_eq!(m.data[i], t.plane[i] == Some(p.plane_id), "{} plane {} pixel {i}", t.stem, p.plane_id);
            }
        }
        let raw: serde_json::Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
        assert_eq!(raw["planeforge"]["schema"], 1);
        let s0 = &raw["shapes"][0];
        assert_eq!(s0["shape_type"], "polygon");
        assert_eq!(s0["plane_frame"], "world");
        assert!(s0["plane"].as_array().unwrap().len() == 4);
        for s in raw["shapes"].as_array().unwrap() {
            let pts = s["points"].as_array().unwrap();
            assert!(pts.len() >= 3 && pts.first() != pts.last(), "polygons are implicitly closed");
        }
    }
    assert!(holes > 0, "the window cuts a hole into the facade");
}

#[test]
fn coco_output_passes_a_schema_check() {
    use planeforge_core::export::coco::{rle_decode_string, rle_to_mask};
    let fx = build();
    let out = fx.root.join("coco");
    export::export(&[fx.project.clone()], &out, &opts(Format::Coco), &NoProgress).unwrap();
    let doc: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("annotations.json")).unwrap()).unwrap();
    let images = doc["images"].as_array().unwrap();
    let anns = doc["annotations"].as_array().unwrap();
    let cats = doc["categories"].as_array().unwrap();
    assert_eq!(images.len(), FRAMES);
    let cat_names: std::collections::BTreeMap<i64, &str> =
        cats.iter().map(|c| (c["id"].as_i64().unwrap(), c["name"].as_str().unwrap())).collect();
    assert_eq!(cat_names.len(), cats.len(), "category ids unique");
    assert!(cats.iter().all(|c| c["supercategory"].is_string()));
    let mut image_ids = std::collections::BTreeMap::new();
    for im in images {
        let id = im["id"].as_i64().unwrap();
        assert_eq!((im["width"].as_u64(), im["height"].as_u64()), (Some(W as u64), Some(H as u64)));
        assert!(out.join(im["file_name"].as_str().unwrap()).is_file());
        assert!(image_ids.insert(id, im["file_name"].as_str().unwrap()).is_none(), "image ids unique");
    }
    let mut ann_ids = std::collections::BTreeSet::new();
    for a in anns {
        assert!(ann_ids.insert(a["id"].as_i64().unwrap()));
        let file = image_ids[&a["image_id"].as_i64().unwrap()];
        let k: usize = file[4..7].parse().unwrap();
        let class = cat_names[&a["category_id"].as_i64().unwrap()];
        assert_eq!(a["iscrowd"], 0);
        let seg = &a["segmentation"];
        assert_eq!(seg["size"], serde_json::json!([H, W]));
        let counts = rle_decode_string(seg["counts"].as_str().unwrap()).unwrap();
        let m = rle_to_mask(&counts, H, W).unwrap();
        let id = a["plane_id"].as_u64().unwrap() as u32;
        let class_of = planes().into_iter().find(|p| p.0 == id).unwrap().1;
        assert_eq!(class, class_of);
        for i in 0..W * H {
            assert_eq!(m.data[i], fx.truth[k].plane[i] == Some(id));
        }
        assert_eq!(a["area"].as_u64().unwrap(), m.count() as u64);
        let bb: Vec<u64> = a["bbox"].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
        let (cols, rows): (Vec<usize>, Vec<usize>) = (0..W * H).filter(|&i| m.data[i]).map(|i| (i % W, i / W)).unzip();
        let (x0, y0) = (*cols.iter().min().unwrap() as u64, *rows.iter().min().unwrap() as u64);
        assert_eq!(
            bb,
            [x0, y0, *cols.iter().max().unwrap() as u64 + 1 - x0, *rows.iter().max().unwrap() as u64 + 1 - y0]
        );
    }
    let total: usize =
        fx.truth.iter().map(|t| t.plane.iter().flatten().collect::<std::collections::BTreeSet<_>>().len()).sum();
    assert_eq!(anns.len(), total, "one annotation per plane per frame");
}

fn npy_header(bytes: &[u8]) -> (String, usize) {
    assert_eq!(&bytes[..6], b"\x93NUMPY");
    let len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    (String::from_utf8(bytes[10..10 + len].to_vec()).unwrap(), 10 + len)
}

#[test]
fn planercnn_and_planeae_layouts() {
    let fx = build();
    let out = fx.root.join("rcnn");
    let o = ExportOptions { size: Some("24x32".parse().unwrap()), ..opts(Format::PlaneRcnn) };
    export::export(&[fx.project.clone()], &out, &o, &NoProgress).unwrap();
    let scene = out.join("scans/scene0000_00");
    let meta = std::fs::read_to_string(scene.join("scene0000_00.txt")).unwrap();
    assert!(
        meta.contains("fx_depth = 20.000000")
            && meta.contains("mx_depth = 15.500000")
            && meta.contains("numDepthFrames = 6")
    );
    let planes_npy = std::fs::read(scene.join("annotation/planes.npy")).unwrap();
    let (h, off) = npy_header(&planes_npy);
    assert!(h.contains("'descr': '<f8'") && h.contains("'shape': (4, 3)"), "{h}");
    let vals: Vec<f64> = planes_npy[off..].chunks_exact(8).map(|b| f64::from_le_bytes(b.try_into().unwrap())).collect();
    // Sorted ids 3, 7, 12, 20: the road (id 7) is index 1, n·d with n·X = d: (0, 1.5, 0).
    assert_eq!(&vals[3..6], &[0.0, 1.5, 0.0]);
    let (info_h, _) = npy_header(&std::fs::read(scene.join("annotation/plane_info.npy")).unwrap());
    assert!(info_h.contains("'|O'") && info_h.contains("(4,)"));
    let seg = image::open(scene.join("annotation/segmentation/4.png")).unwrap().to_rgb8();
    let depth = match image::open(scene.join("frames/depth/4.png")).unwrap() {
        DynamicImage::ImageLuma16(d) => d,
        other => panic!("PlaneRCNN depth must be 16-bit grey, got {:?}", other.color()),
    };
    let ids = [3u32, 7, 12, 20];
    for rr in 0..EH {
        for c in 0..EW {
            let (sc, sr) = source_pixel(c, rr);
            let p = seg.get_pixel(c as u32, rr as u32).0;
            let idx = (p[0] as i64 * 65536 + p[1] as i64 * 256 + p[2] as i64) / 100 - 1;
            let want =
                fx.truth[4].plane[sr * W + sc].map_or(-1, |id| ids.iter().position(|&x| x == id).unwrap() as i64);
            assert_eq!(idx, want);
            let mm = depth.get_pixel(c as u32, rr as u32).0[0] as f64;
            assert!((mm - fx.truth[4].depth[sr * W + sc] as f64 * 1000.0).abs() <= 0.51);
        }
    }
    let pose = std::fs::read_to_string(scene.join("frames/pose/4.txt")).unwrap();
    let m: Vec<f64> = pose.split_whitespace().map(|v| v.parse().unwrap()).collect();
    let centre = fx.truth[4].pose.center();
    assert!((m[3] - centre.x).abs() < 1e-6 && (m[7] - centre.y).abs() < 1e-6 && (m[11] - centre.z).abs() < 1e-6);
    let invalid = std::fs::read_to_string(out.join("invalid_indices_train.txt")).unwrap();
    assert_eq!(invalid, "x 0 3\nx 0 4\nx 0 5\n", "test frames are hidden from the training split");

    let out = fx.root.join("ae");
    export::export(&[fx.project.clone()], &out, &opts(Format::PlaneAe), &NoProgress).unwrap();
    assert_eq!(std::fs::read_to_string(out.join("val.txt")).unwrap(), "00_000003.npz\n00_000004.npz\n00_000005.npz\n");
    let f = std::fs::File::open(out.join("val/00_000004.npz")).unwrap();
    let mut zip = zip::ZipArchive::new(f).unwrap();
    let mut read = |name: &str| {
        let mut v = Vec::new();
        std::io::Read::read_to_end(&mut zip.by_name(name).unwrap(), &mut v).unwrap();
        v
    };
    let seg = read("segmentation.npy");
    let (h, off) = npy_header(&seg);
    assert!(h.contains("'|u1'") && h.contains("(192, 256)"), "{h}");
    let seg = &seg[off..];
    assert!(seg.iter().all(|&v| v < 4 || v == 20), "planes 0..K-1, 20 = non-planar");
    let np = read("num_planes.npy");
    let (_, o2) = npy_header(&np);
    let k = i64::from_le_bytes(np[o2..o2 + 8].try_into().unwrap()) as usize;
    let plane = read("plane.npy");
    let (h, o3) = npy_header(&plane);
    assert!(h.contains("(20, 3)"));
    let pv: Vec<f32> = plane[o3..].chunks_exact(4).map(|b| f32::from_le_bytes(b.try_into().unwrap())).collect();
    // Largest plane first; every row is n·d in PlaneNet axes (x, z, −y) and rows past K are zero.
    assert!(pv[k * 3..].iter().all(|&v| v == 0.0));
    let road = fx.truth[4].pose.rotation * Vector3::new(0.0, 1.0, 0.0);
    let road_cam = planes()[0].2.to_cam(&fx.truth[4].pose);
    let want = [-road_cam.d * road.x, -road_cam.d * road.z, road_cam.d * road.y];
    assert!(
        (0..k).any(|i| (0..3).all(|c| (pv[i * 3 + c] as f64 - want[c]).abs() < 1e-4)),
        "road plane row {want:?} in {pv:?}"
    );
}

#[test]
fn mesh_has_one_patch_per_plane_and_a_frustum_per_camera() {
    use ply_rs_bw::ply::Property;
    let fx = build();
    let p =
        export::project::Propagated::open(&fx.project, &planeforge_core::project::Overrides::none(), false).unwrap();
    let (mesh, report) = export::mesh::build(
        &p,
        &export::mesh::MeshOptions { cell_m: 0.2, stride: 1, ..Default::default() },
        &NoProgress,
    )
    .unwrap();
    assert_eq!(report.planes.len(), 4);
    let bytes = mesh.to_ply("test");
    let parser = ply_rs_bw::parser::Parser::<ply_rs_bw::ply::DefaultElement>::new();
    let ply = parser.read_ply(&mut std::io::Cursor::new(&bytes)).unwrap();
    let verts = &ply.payload["vertex"];
    let faces = &ply.payload["face"];
    let get_i = |e: &ply_rs_bw::ply::DefaultElement, k: &str| match e[k] {
        Property::Int(v) => v,
        ref other => panic!("{k}: {other:?}"),
    };
    let xyz = |i: i32| {
        let v = &verts[i as usize];
        let f = |k: &str| match v[k] {
            Property::Float(x) => x as f64,
            ref o => panic!("{o:?}"),
        };
        Vector3::new(f("x"), f("y"), f("z"))
    };
    let mut patch_ids = std::collections::BTreeSet::new();
    let mut frusta = 0;
    for f in faces {
        let id = get_i(f, "plane_id");
        let Property::ListInt(ref idx) = f["vertex_indices"] else { panic!("vertex_indices") };
        assert_eq!(idx.len(), 3);
        if id < 0 {
            frusta += 1;
            continue;
        }
        patch_ids.insert(id as u32);
        let plane = planes().into_iter().find(|p| p.0 == id as u32).unwrap().2;
        for &i in idx {
            let x = xyz(i);
            assert!((plane.n.dot(&x) + plane.d).abs() < 1e-3, "vertex of plane {id} off its plane");
        }
    }
    assert_eq!(patch_ids, [3, 7, 12, 20].into_iter().collect());
    assert_eq!(frusta, 4 * FRAMES);
    // The road patch spans the lifted road: x within ±4 m (facade at 4), forward up to the wall.
    let road = report.planes.iter().find(|pl| pl.plane_id == 7).unwrap();
    assert!(road.area_m2 > 20.0, "{road:?}");
    if let Ok(dir) = std::env::var("PLANEFORGE_LOOK") {
        let r = p.pose_metres(&p.frames[0]).rotation_matrix();
        let view = export::render::View::behind(&mesh, r.row(2).transpose(), -r.row(1).transpose(), 600, 400).unwrap();
        export::render::render(&mesh, &view).save(Path::new(&dir).join("fixture_mesh.png")).unwrap();
    }
}

#[test]
fn preview_writes_panels_sheet_and_report() {
    let fx = build();
    let out = fx.root.join("pv");
    let o = export::preview::PreviewOptions { panel_width: 80, ..Default::default() };
    let r = export::preview::preview(&fx.project, &out, &o, &NoProgress).unwrap();
    assert_eq!((r.frames, r.flagged), (6, 1));
    let img = image::open(out.join("frames/f002.png")).unwrap().to_rgb8();
    assert_eq!((img.width(), img.height()), (3 * 80 + 8, 48));
    // The plane panel shows the road (id 7) in its colour mixed 70 % into the image.
    let road = planeforge_core::export::colour::plane_colour(7);
    let px = img.get_pixel(80 + 4 + 40, 44).0;
    assert!((0..3).all(|c| (px[c] as i32 - road[c] as i32).abs() < 90), "{px:?} vs {road:?}");
    // Sky has no depth: black in the depth panel.
    assert_eq!(img.get_pixel(2 * 84 + 40, 0).0, [0, 0, 0]);
    assert!(image::open(out.join("contact_sheet.png")).is_ok());
    let html = std::fs::read_to_string(out.join("index.html")).unwrap();
    assert_eq!(html.matches("<tr").count(), 1 + 6);
    assert!(html.contains("<svg") && html.contains("test flag") && html.contains("frames/f005.png"));
    if let Ok(dir) = std::env::var("PLANEFORGE_LOOK") {
        std::fs::copy(out.join("frames/f002.png"), Path::new(&dir).join("fixture_preview.png")).unwrap();
    }
}

#[test]
fn bad_input_fails_before_writing() {
    // No scale in the project.
    let fx = build_with(|s| s.scale.factor = None);
    let out = fx.root.join("x");
    let err =
        export::export(&[fx.project.clone()], &out, &opts(Format::PlaneRecover), &NoProgress).unwrap_err().to_string();
    assert!(err.contains("planeforge.toml") && err.contains("scale"), "{err}");
    assert!(!out.exists(), "nothing written");

    // A frame without propagated output.
    let fx = build();
    std::fs::remove_file(fx.project.join("out/planes/f003.json")).unwrap();
    let out = fx.root.join("x");
    let err =
        export::export(&[fx.project.clone()], &out, &opts(Format::PlaneRecover), &NoProgress).unwrap_err().to_string();
    assert!(err.contains("f003.json") && err.contains("--skip-missing"), "{err}");
    assert!(!out.exists());
    let o = ExportOptions { skip_missing: true, ..opts(Format::PlaneRecover) };
    let r = export::export(&[fx.project.clone()], &out, &o, &NoProgress).unwrap();
    assert_eq!((r.frames, r.skipped_missing), (5, 1));

    // A label value the planes record does not list.
    let fx = build();
    let seg = fx.project.join("out/segmentation/f002.png");
    let mut img = image::open(&seg).unwrap().to_luma8();
    img.put_pixel(3, 4, image::Luma([99]));
    img.save(&seg).unwrap();
    let err = export::export(&[fx.project.clone()], &fx.root.join("y"), &opts(Format::PlaneRecover), &NoProgress)
        .unwrap_err()
        .to_string();
    assert!(err.contains("f002.png") && err.contains("col 3, row 4") && err.contains("99"), "{err}");

    // A planes record of the wrong size.
    let fx = build();
    let pj = fx.project.join("out/planes/f001.json");
    let text = std::fs::read_to_string(&pj).unwrap().replace("\"width\": 80", "\"width\": 81");
    std::fs::write(&pj, text).unwrap();
    let err = export::export(&[fx.project.clone()], &fx.root.join("z"), &opts(Format::PlaneRecover), &NoProgress)
        .unwrap_err()
        .to_string();
    assert!(err.contains("f001.json") && err.contains("81"), "{err}");
}
