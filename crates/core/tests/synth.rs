//! The synthetic street against its own promises: ground truth consistent with the planes,
//! files consistent with the renderer, sparse model and dense maps consistent with the noise,
//! labels consistent with the segmentation, determinism, and a ready project.
use nalgebra::{Point3, Vector2, Vector3};
use planeforge_colmap::{DenseMap, Reconstruction};
use planeforge_core::labels::raster::{labelled_planes, rasterise};
use planeforge_core::labels::LabelFile;
use planeforge_core::project::{Overrides, Project};
use planeforge_core::records::{GtPlanes, ScaleRecord};
use planeforge_core::synth::{self, Lens, NoisePreset, Progress, Synth, SynthConfig};
use planeforge_core::Plane;
use std::path::Path;

fn small(seed: u64) -> SynthConfig {
    SynthConfig {
        seed,
        frames: 6,
        width: 320,
        height: 180,
        keyframe_every: 5,
        lens: Lens::SimpleRadial { k: -0.08 },
        ..SynthConfig::default()
    }
}

fn generate(cfg: &SynthConfig, dir: &Path) -> synth::Summary {
    let mut frames_seen = 0;
    let mut finished = false;
    let s = synth::generate(cfg, dir, &mut |p| match p {
        Progress::Frame { done, total } => {
            assert_eq!(total, cfg.frames);
            assert_eq!(done, frames_seen + 1, "frames are reported in order");
            frames_seen = done;
        }
        Progress::Finished => finished = true,
        Progress::Started { .. } => {}
    })
    .expect("generation succeeds");
    assert_eq!(frames_seen, cfg.frames);
    assert!(finished);
    s
}

fn seg(path: &Path) -> (Vec<u16>, usize, usize) {
    let img = image::open(path).unwrap().to_luma16();
    (img.as_raw().clone(), img.width() as usize, img.height() as usize)
}

fn stem(i: usize) -> String {
    format!("{i:06}")
}

#[test]
fn ground_truth_depth_and_normals_are_induced_by_the_planes() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = small(11);
    generate(&cfg, dir.path());
    let s = dir.path();
    let planes: GtPlanes = planeforge_core::atomic::read_json(&s.join("gt/planes.json")).unwrap();
    let truth = Reconstruction::read(&s.join("gt/sparse/0")).unwrap();
    assert_eq!(truth.images.len(), cfg.frames);
    let camera = truth.cameras.values().next().unwrap();
    assert_eq!(camera.model.name(), "SIMPLE_RADIAL");
    let (mut planar, mut clutter, mut sky) = (0usize, 0usize, 0usize);
    let mut classes = std::collections::BTreeSet::new();
    for img in truth.images.values() {
        let i: usize = img.name.trim_end_matches(".png").parse().unwrap();
        let (plane_map, w, h) = seg(&s.join(format!("gt/segmentation/{}.png", stem(i))));
        let depth = DenseMap::read(&s.join(format!("gt/depth/{}.bin", img.name))).unwrap();
        let normal = DenseMap::read(&s.join(format!("gt/normal/{}.bin", img.name))).unwrap();
        assert_eq!((depth.width, depth.height, normal.channels), (w, h, 3));
        for r in 0..h {
            for c in 0..w {
                let z = depth.get(r, c, 0) as f64;
                let n = Vector3::new(normal.get(r, c, 0), normal.get(r, c, 1), normal.get(r, c, 2)).cast::<f64>();
                let id = plane_map[r * w + c];
                if z <= 0.0 {
                    assert_eq!(id, 0, "sky pixel ({c}, {r}) of {} has a plane", img.name);
                    assert_eq!(n.norm(), 0.0);
                    sky += 1;
                    continue;
                }
                let ray = camera.unproject(&Vector2::new(c as f64 + 0.5, r as f64 + 0.5)).unwrap();
                assert!((n.norm() - 1.0).abs() < 1e-5);
                assert!(n.dot(&ray) <= 1e-6, "normal at ({c}, {r}) faces away from the camera");
                if id == 0 {
                    clutter += 1;
                    continue;
                }
                let p = &planes.planes[id as usize - 1];
                assert_eq!(p.id, id as u32 - 1);
                classes.insert(p.class.clone());
                let world = Plane::new(Vector3::from(p.n), p.d).unwrap();
                let cam = world.to_cam(&img.cam_from_world);
                let induced = cam.ray_depth(&ray).expect("plane in front of the camera");
                assert!(
                    ((induced - z) / z).abs() <= 1e-4,
                    "{} ({c}, {r}): plane {} ({}) gives {induced}, map {z}",
                    img.name,
                    p.id,
                    p.class
                );
                assert!(n.dot(&cam.n).abs() > 1.0 - 1e-5, "normal differs from plane {}", p.id);
                planar += 1;
            }
        }
    }
    let total = (cfg.frames * 320 * 180) as f64;
    assert!(planar as f64 > 0.45 * total, "planar {planar}");
    assert!(clutter as f64 > 0.01 * total, "non-planar {clutter}");
    assert!(sky as f64 > 0.02 * total, "sky {sky}");
    for class in ["road", "sidewalk", "kerb", "facade", "window"] {
        assert!(classes.contains(class), "no {class} in view: {classes:?}");
    }
}

#[test]
fn files_agree_with_the_renderer_pixel_by_pixel() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = SynthConfig { frames: 3, width: 200, height: 120, ..small(5) };
    generate(&cfg, dir.path());
    let synth = Synth::new(&cfg).unwrap();
    for i in 0..cfg.frames {
        let name = format!("{}.png", stem(i));
        let rgb = image::open(dir.path().join("colmap/images").join(&name)).unwrap().to_rgb8();
        let (plane_map, w, _) = seg(&dir.path().join(format!("gt/segmentation/{}.png", stem(i))));
        let depth = DenseMap::read(&dir.path().join(format!("gt/depth/{name}.bin"))).unwrap();
        let normal = DenseMap::read(&dir.path().join(format!("gt/normal/{name}.bin"))).unwrap();
        for k in 0..400 {
            let (c, r) = ((k * 37) % cfg.width, (k * 53) % cfg.height);
            let s = synth.sample(i, c, r);
            assert_eq!(rgb.get_pixel(c as u32, r as u32).0, s.rgb);
            assert_eq!(plane_map[r * w + c], s.plane);
            assert_eq!(depth.get(r, c, 0), s.depth);
            assert_eq!([normal.get(r, c, 0), normal.get(r, c, 1), normal.get(r, c, 2)], s.normal);
        }
        // The sky is bright and bluish, the ground below the horizon is not sky.
        let (sky_px, sky_blue): (Vec<_>, Vec<_>) = (0..cfg.width * cfg.height)
            .filter(|&p| depth.data[p] == 0.0)
            .map(|p| {
                let px = rgb.get_pixel((p % cfg.width) as u32, (p / cfg.width) as u32).0;
                (px, px[2] as i32 >= px[0] as i32)
            })
            .unzip();
        if !sky_px.is_empty() {
            let blue = sky_blue.iter().filter(|&&b| b).count() as f64 / sky_blue.len() as f64;
            assert!(blue > 0.95, "sky pixels not blue-ish: {blue}");
        }
        assert_eq!(depth.data[(cfg.height - 1) * cfg.width + cfg.width / 2] > 0.0, true, "bottom row sees the road");
    }
}

fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.strip_prefix(dir).unwrap().display().to_string(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn same_seed_writes_identical_bytes_and_another_seed_another_street() {
    let cfg = SynthConfig { frames: 3, width: 128, height: 72, keyframe_every: 2, ..small(21) };
    let (a, b, c) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    generate(&cfg, a.path());
    generate(&cfg, b.path());
    generate(&SynthConfig { seed: 22, ..cfg.clone() }, c.path());
    let (fa, fb, fc) = (files(a.path()), files(b.path()), files(c.path()));
    assert!(fa.len() > 30, "{} files", fa.len());
    assert_eq!(fa.len(), fb.len());
    for ((na, ba), (nb, bb)) in fa.iter().zip(&fb) {
        assert_eq!(na, nb);
        assert!(ba == bb, "{na} differs between two runs with the same seed");
    }
    let names: Vec<&String> = fa.iter().map(|(n, _)| n).collect();
    assert_eq!(names, fc.iter().map(|(n, _)| n).collect::<Vec<_>>());
    let differing = fa.iter().zip(&fc).filter(|((_, x), (_, y))| x != y).count();
    assert!(differing as f64 > 0.8 * fa.len() as f64, "only {differing} of {} files differ", fa.len());
    let pa: GtPlanes = planeforge_core::atomic::read_json(&a.path().join("gt/planes.json")).unwrap();
    let pc: GtPlanes = planeforge_core::atomic::read_json(&c.path().join("gt/planes.json")).unwrap();
    assert_ne!(pa, pc);
}

#[test]
fn sparse_model_and_dense_maps_behave_like_colmap_output() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = SynthConfig { frames: 8, lens: Lens::Pinhole, noise: NoisePreset::Colmap, ..small(3) };
    let summary = generate(&cfg, dir.path());
    let s = dir.path();
    let scale: ScaleRecord = planeforge_core::atomic::read_json(&s.join("gt/scale.json")).unwrap();
    assert_eq!(scale.metres_per_unit, summary.metres_per_unit);
    let model = Reconstruction::read_binary(&s.join("colmap/sparse/0")).unwrap();
    let text = Reconstruction::read_text(&s.join("colmap/sparse/0")).unwrap();
    assert_eq!(model.images.len(), text.images.len());
    assert_eq!(model.points3d.len(), text.points3d.len());
    let truth = Reconstruction::read(&s.join("gt/sparse/0")).unwrap();
    let camera = model.cameras.values().next().unwrap();
    assert_eq!(camera.model.name(), "PINHOLE");
    assert!(model.points3d.len() > 200, "{} points", model.points3d.len());
    // Poses: the model is the metric world divided by the scale, with small noise.
    for (id, img) in &model.images {
        let t = &truth.images[id];
        assert_eq!(img.name, t.name);
        let c_model = img.cam_from_world.center().coords * scale.metres_per_unit;
        let err = (c_model - t.cam_from_world.center().coords).norm();
        assert!(err < 0.1, "{}: camera centre off by {err} m", img.name);
        assert!(err > 0.0, "colmap noise moves the poses");
    }
    // Points: reprojection errors as stored, consistent with ~0.5 px keypoint noise, and every
    // observation of the true point is unoccluded in the exact depth map.
    let mut errs = Vec::new();
    for p in model.points3d.values() {
        assert!(p.track.len() >= 2);
        let mut sum = 0.0;
        for t in &p.track {
            let img = &model.images[&t.image_id];
            let kp = &img.points2d[t.point2d_idx as usize];
            assert_eq!(kp.point3d_id, Some(p.id));
            let x = img.cam_from_world.transform(&Point3::from(p.xyz));
            sum += (camera.project(&x.coords).unwrap() - kp.xy).norm();
        }
        let mean = sum / p.track.len() as f64;
        assert!((mean - p.error).abs() < 1e-6 * (1.0 + p.error), "stored error {} vs {mean}", p.error);
        errs.push(p.error);
        let gt = &truth.points3d[&p.id];
        for t in &gt.track {
            let img = &truth.images[&t.image_id];
            let kp = &img.points2d[t.point2d_idx as usize];
            let x = img.cam_from_world.transform(&Point3::from(gt.xyz));
            assert!((camera.project(&x.coords).unwrap() - kp.xy).norm() < 1e-6);
            let depth = DenseMap::read(&s.join(format!("gt/depth/{}.bin", img.name))).unwrap();
            // A pixel next to the projection sees the point's surface (points on edges and
            // corners may fall just beside the ray through the pixel centre).
            let (c, r) = (kp.xy.x as usize, kp.xy.y as usize);
            let mut best = f64::INFINITY;
            for rr in r.saturating_sub(1)..=(r + 1).min(depth.height - 1) {
                for cc in c.saturating_sub(1)..=(c + 1).min(depth.width - 1) {
                    let z = depth.get(rr, cc, 0) as f64;
                    if z > 0.0 {
                        best = best.min((z - x.z).abs() / x.z);
                    }
                }
            }
            assert!(best < 0.05, "point {} hidden in {}: depth {} off by {best}", p.id, img.name, x.z);
        }
    }
    errs.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let median = errs[errs.len() / 2];
    assert!(median > 0.1 && median < 1.5, "median reprojection error {median} px");
    // Dense maps: geometric accurate but with holes, photometric denser and noisier.
    let (mut geo_err, mut photo_err) = (Vec::new(), Vec::new());
    let (mut geo_valid, mut photo_valid, mut gt_valid) = (0, 0, 0);
    for img in model.images.values() {
        let gt = DenseMap::read(&s.join(format!("gt/depth/{}.bin", img.name))).unwrap();
        let geo = DenseMap::read(&s.join(format!("colmap/stereo/depth_maps/{}.geometric.bin", img.name))).unwrap();
        let photo = DenseMap::read(&s.join(format!("colmap/stereo/depth_maps/{}.photometric.bin", img.name))).unwrap();
        let normal = DenseMap::read(&s.join(format!("colmap/stereo/normal_maps/{}.geometric.bin", img.name))).unwrap();
        for i in 0..gt.data.len() {
            let z = gt.data[i] as f64;
            if z > 0.0 {
                gt_valid += 1;
            }
            let g = geo.data[i] as f64 * scale.metres_per_unit;
            let p = photo.data[i] as f64 * scale.metres_per_unit;
            if g > 0.0 {
                geo_valid += 1;
                let n =
                    Vector3::new(normal.data[i], normal.data[i + gt.data.len()], normal.data[i + 2 * gt.data.len()]);
                assert!((n.norm() - 1.0).abs() < 1e-4);
                if z > 0.0 {
                    geo_err.push(((g - z) / z).abs());
                }
            }
            if p > 0.0 {
                photo_valid += 1;
                if z > 0.0 {
                    photo_err.push(((p - z) / z).abs());
                }
            }
        }
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(|a, b| a.partial_cmp(b).unwrap());
        v[v.len() / 2]
    };
    let (mg, mp) = (med(&mut geo_err), med(&mut photo_err));
    assert!(mg > 1e-4 && mg < 0.02, "geometric median relative error {mg}");
    assert!(mp > mg, "photometric ({mp}) must be noisier than geometric ({mg})");
    let coverage = geo_valid as f64 / gt_valid as f64;
    assert!(coverage > 0.4 && coverage < 0.97, "geometric coverage {coverage}");
    assert!(photo_valid > geo_valid, "photometric maps are denser");
}

#[test]
fn clean_noise_gives_exact_maps_in_model_units() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = SynthConfig {
        frames: 2,
        width: 160,
        height: 90,
        noise: NoisePreset::Clean,
        metres_per_unit: Some(2.5),
        ..small(9)
    };
    generate(&cfg, dir.path());
    let name = "000001.png";
    let gt = DenseMap::read(&dir.path().join(format!("gt/depth/{name}.bin"))).unwrap();
    let geo = DenseMap::read(&dir.path().join(format!("colmap/stereo/depth_maps/{name}.geometric.bin"))).unwrap();
    for (g, m) in gt.data.iter().zip(&geo.data) {
        assert!((*g as f64 - *m as f64 * 2.5).abs() <= 1e-6 * *g as f64 + 1e-9);
    }
    let model = Reconstruction::read(&dir.path().join("colmap/sparse/0")).unwrap();
    assert!(model.mean_reprojection_error() < 1e-6);
}

#[test]
fn key_frame_labels_trace_the_segmentation() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = SynthConfig { frames: 6, keyframe_every: 5, ..small(4) };
    generate(&cfg, dir.path());
    let planes: GtPlanes = planeforge_core::atomic::read_json(&dir.path().join("gt/planes.json")).unwrap();
    let mut checked = 0;
    let mut holes = 0;
    for i in [0usize, 5] {
        let file = LabelFile::read(&dir.path().join(format!("labels/{}.json", stem(i)))).unwrap();
        assert!(dir.path().join("labels").join(&file.image_path).exists(), "imagePath {}", file.image_path);
        let (plane_map, w, h) = seg(&dir.path().join(format!("gt/segmentation/{}.png", stem(i))));
        holes += file.shapes.iter().filter(|s| s.is_hole()).count();
        for lp in labelled_planes(&file) {
            assert_eq!(lp.class, planes.planes[lp.plane_id as usize].class);
            let mask = rasterise(&lp, file.image_width, file.image_height, w, h);
            let value = lp.plane_id as u16 + 1;
            let truth = plane_map.iter().filter(|&&v| v == value).count();
            let inter = (0..w * h).filter(|&p| mask.data[p] && plane_map[p] == value).count();
            let union = truth + mask.count() - inter;
            let iou = inter as f64 / union as f64;
            if truth >= 1500 {
                assert!(iou > 0.9, "frame {i} plane {} ({}): IoU {iou}", lp.plane_id, lp.class);
                checked += 1;
            }
        }
        // No plane with a large visible area is left unlabelled.
        let mut area = std::collections::BTreeMap::new();
        for &v in &plane_map {
            *area.entry(v).or_insert(0usize) += 1;
        }
        for (v, a) in area {
            if v > 0 && a >= 2000 {
                assert!(file.shapes.iter().any(|s| s.plane_id == Some(v as u32 - 1)), "plane {} unlabelled", v - 1);
            }
        }
    }
    assert!(checked >= 6, "{checked} planes checked");
    assert!(holes > 0, "facades with windows need holes");
}

#[test]
fn jitter_moves_vertices_by_at_most_its_amplitude() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let cfg = SynthConfig { frames: 2, keyframe_every: 1, ..small(8) };
    generate(&cfg, a.path());
    generate(&SynthConfig { jitter: 3.0, ..cfg.clone() }, b.path());
    let fa = LabelFile::read(&a.path().join("labels/000001.json")).unwrap();
    let fb = LabelFile::read(&b.path().join("labels/000001.json")).unwrap();
    assert_eq!(fa.shapes.len(), fb.shapes.len());
    let mut moved = 0;
    for (sa, sb) in fa.shapes.iter().zip(&fb.shapes) {
        assert_eq!(sa.points.len(), sb.points.len());
        for (p, q) in sa.points.iter().zip(&sb.points) {
            let d = ((p[0] - q[0]).abs()).max((p[1] - q[1]).abs());
            assert!(d <= 3.0 + 1e-9);
            if d > 0.5 {
                moved += 1;
            }
        }
    }
    assert!(moved > 10);
}

#[test]
fn a_street_is_a_ready_project() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = SynthConfig { frames: 3, width: 160, height: 90, ..small(6) };
    let summary = generate(&cfg, dir.path());
    let project = Project::open(dir.path(), &Overrides::none()).unwrap();
    let (settings, scene) = (&project.settings, &project.scene);
    assert_eq!(settings.workspace.path, Path::new("colmap"));
    assert_eq!(settings.scale.factor, Some(summary.metres_per_unit));
    assert!(!project.keys.is_empty() && project.metric().is_ok());
    assert_eq!(scene.len(), 3);
    assert_eq!(scene.frames[1].name, "000001.png");
    assert!((scene.scale - summary.metres_per_unit).abs() < 1e-12);
    assert!(scene.depth(0).unwrap().is_some());
    assert!(scene.normals(2).unwrap().is_some());
}

#[test]
fn bad_configuration_is_refused_with_a_reason() {
    let dir = tempfile::tempdir().unwrap();
    for (cfg, word) in [
        (SynthConfig { frames: 1, ..small(1) }, "--frames"),
        (SynthConfig { keyframe_every: 0, ..small(1) }, "--keyframe-every"),
        (SynthConfig { metres_per_unit: Some(-1.0), ..small(1) }, "--scale"),
        (SynthConfig { width: 2, ..small(1) }, "image size"),
    ] {
        let err = synth::generate(&cfg, dir.path(), &mut |_| {}).unwrap_err().to_string();
        assert!(err.contains(word), "{err}");
    }
}
