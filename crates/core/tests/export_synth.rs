//! Export of a synthetic street whose out/ files are made from its exact ground truth: exported
//! depth equals the true depth after scale, labels agree with the propagated ones after resizing,
//! and `_cam.txt` reprojects true 3-D points into the right pixels.
use image::DynamicImage;
use nalgebra::{Point3, Vector2};
use planeforge_core::colmap::{DepthMap, Reconstruction};
use planeforge_core::export::{self, split::SplitRule, ExportOptions, Format, NoProgress};
use planeforge_core::project::{Overrides, Project};
use planeforge_core::records::{FramePlanes, GtPlanes, LabelRecord, Quality};
use planeforge_core::sink::{FrameOutcome, FrameResult, RunOutcome, Sink};
use planeforge_core::synth::{self, NoisePreset, SynthConfig};
use planeforge_core::Plane;
use std::collections::BTreeMap;
use std::path::Path;

const SW: usize = 320;
const SH: usize = 180;

/// Writes out/ from gt/ through the project's `OutDir`, as one run of every frame (test-only
/// stand-in for propagation).
fn gt_to_out(street: &Path) {
    let gt: GtPlanes = planeforge_core::atomic::read_json(&street.join("gt/planes.json")).unwrap();
    let by_id: BTreeMap<u32, _> = gt.planes.iter().map(|p| (p.id, p)).collect();
    let truth = Reconstruction::read(&street.join("gt/sparse/0")).unwrap();
    let project = Project::open(street, &Overrides::none()).unwrap();
    let run = project.run_writer().unwrap();
    let mut frames = Vec::new();
    for img in truth.images.values() {
        let stem = planeforge_core::scene::stem_of(&img.name);
        let seg = image::open(street.join("gt/segmentation").join(format!("{stem}.png"))).unwrap().to_luma16();
        // out/ holds at most 255 labels a frame: keep the largest planes (windows are many small ones).
        let mut area: BTreeMap<u32, usize> = BTreeMap::new();
        for &v in seg.as_raw().iter().filter(|&&v| v > 0) {
            *area.entry(v as u32 - 1).or_default() += 1;
        }
        let mut ids: Vec<(u32, usize)> = area.into_iter().collect();
        ids.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        ids.truncate(255);
        let mut ids: Vec<u32> = ids.into_iter().map(|x| x.0).collect();
        ids.sort_unstable();
        let label: BTreeMap<u32, u8> = ids.iter().enumerate().map(|(i, id)| (*id, i as u8 + 1)).collect();
        let labels = image::GrayImage::from_raw(
            seg.width(),
            seg.height(),
            seg.as_raw()
                .iter()
                .map(|&v| if v == 0 { 0 } else { label.get(&(v as u32 - 1)).copied().unwrap_or(0) })
                .collect(),
        )
        .unwrap();
        let pose = img.cam_from_world;
        let records = ids
            .iter()
            .map(|id| {
                let g = by_id[id];
                let w = Plane::new(g.n.into(), g.d).unwrap();
                let c = w.to_cam(&pose);
                LabelRecord {
                    label: label[id] as u32,
                    plane_id: *id,
                    class: Some(g.class.clone()),
                    n_world: g.n,
                    d_world: g.d,
                    n_cam: [c.n.x, c.n.y, c.n.z],
                    d_cam: c.d,
                    pixels: labels.as_raw().iter().filter(|&&v| v == label[id]).count() as u64,
                    inlier_ratio: 1.0,
                    rms_m: 0.0,
                }
            })
            .collect();
        let q = pose.qvec();
        let t = pose.translation;
        let fp = FramePlanes {
            image: img.name.clone(),
            width: seg.width(),
            height: seg.height(),
            cam_from_world: Some([q[0], q[1], q[2], q[3], t.x, t.y, t.z]),
            labels: records,
            quality: Quality::default(),
        };
        let index = project.scene.find(&stem).expect("frame of the scene");
        run.accept(&FrameResult { frame_index: index, stem: stem.clone(), labels, planes: fp }).unwrap();
        frames.push((index, stem, FrameOutcome::Written));
    }
    frames.sort_by_key(|f| f.0);
    run.finish(&RunOutcome { frames, partial: false }).unwrap();
}

#[test]
fn synthetic_street_exports_true_depth_labels_and_intrinsics() {
    let tmp = tempfile::tempdir().unwrap();
    let street = tmp.path().join("street");
    let config = SynthConfig {
        frames: 4,
        width: SW,
        height: SH,
        noise: NoisePreset::Clean,
        shadows: false,
        keyframe_every: 2,
        ..SynthConfig::default()
    };
    synth::generate(&config, &street, &mut |_| {}).unwrap();
    gt_to_out(&street);
    let out = tmp.path().join("pr");
    let opts = ExportOptions {
        format: Format::PlaneRecover,
        size: Some("96x160".parse().unwrap()),
        split: SplitRule::Every(2),
        split_per_frame: true,
        ..ExportOptions::default()
    };
    let report = export::export(&[street.clone()], &out, &opts, &NoProgress).unwrap();
    assert_eq!(report.frames, 4);
    let truth = Reconstruction::read(&street.join("gt/sparse/0")).unwrap();
    let camera = truth.cameras.values().next().unwrap().clone();
    // 320×180 cropped to 300×180 from x = 10, scaled by 160/300.
    let (x0, s) = (10.0, 160.0 / 300.0);
    let (mut close, mut valid, mut label_agree, mut labels_total, mut reproj) =
        (0usize, 0usize, 0usize, 0usize, 0usize);
    for (k, img) in truth.images.values().enumerate() {
        let stem = planeforge_core::scene::stem_of(&img.name);
        let base = out.join("00").join(format!("{k:06}"));
        let depth = match image::open(format!("{}_depth.png", base.display())).unwrap() {
            DynamicImage::ImageRgb16(d) => d,
            o => panic!("{:?}", o.color()),
        };
        let label = image::open(format!("{}_label.png", base.display())).unwrap().to_luma8();
        let gt_depth = DepthMap::read(&street.join("gt/depth").join(format!("{}.bin", img.name))).unwrap();
        let prop = image::open(street.join("out/segmentation").join(format!("{stem}.png"))).unwrap().to_luma8();
        for r in 0..96u32 {
            for c in 0..160u32 {
                let sx = (x0 + (c as f64 + 0.5) / s).floor() as usize;
                let sy = ((r as f64 + 0.5) / s).floor() as usize;
                let g = gt_depth.depth(sy, sx) as f64;
                let e = depth.get_pixel(c, r).0[0] as f64 / 100.0;
                if g > 0.0 && g < 655.0 {
                    valid += 1;
                    close += ((e - g).abs() <= 0.01) as usize;
                }
                labels_total += 1;
                label_agree +=
                    ((label.get_pixel(c, r).0[0] == 1) == (prop.get_pixel(sx as u32, sy as u32).0[0] > 0)) as usize;
            }
        }
        // True 3-D points seen by this camera land in the export pixel holding their projection.
        let text = std::fs::read_to_string(format!("{}_cam.txt", base.display())).unwrap();
        let k9: Vec<f64> = text.split(',').map(|v| v.parse().unwrap()).collect();
        for p in truth.points3d.values().take(3000) {
            let x = img.cam_from_world.transform(&Point3::from(p.xyz));
            if x.z <= 0.1 {
                continue;
            }
            let Ok(px) = camera.project(&x.coords) else { continue };
            let (ex, ey) = ((px.x - x0) * s, px.y * s);
            if !(0.0..160.0).contains(&ex) || !(0.0..96.0).contains(&ey) {
                continue;
            }
            let (u, v) = (k9[0] * x.x / x.z + k9[2], k9[4] * x.y / x.z + k9[5]);
            let cell = Vector2::new(ex.floor(), ey.floor());
            assert!(
                (u - cell.x).abs() <= 0.5 + 1e-6 && (v - cell.y).abs() <= 0.5 + 1e-6,
                "({u},{v}) vs pixel {cell:?}"
            );
            reproj += 1;
        }
    }
    let share = close as f64 / valid as f64;
    println!("depth within 1 cm: {close}/{valid} = {share:.5}; labels agree {label_agree}/{labels_total}; {reproj} points reprojected");
    assert!(valid > 4 * 96 * 160 / 2, "most pixels have true depth");
    assert!(share >= 0.99, "exported depth within 1 cm of the truth at {share:.4} of valid pixels");
    assert_eq!(label_agree, labels_total, "labels are the propagated ones, nearest-resized");
    assert!(reproj > 100);
    // Evaluation maps of the test frames hold the propagated plane ids.
    let (labels, planes) = planeforge_core::out::read_frame(&out.join("eval"), "00_000001").unwrap();
    let stem1 = planeforge_core::scene::stem_of(&truth.images.values().nth(1).unwrap().name);
    let (prop, prop_planes) = planeforge_core::out::read_frame(&street.join("out"), &stem1).unwrap();
    let id_of = |p: &FramePlanes, v: u8| p.labels.iter().find(|l| l.label == v as u32).map(|l| l.plane_id);
    let mut agree = 0;
    for r in 0..96u32 {
        for c in 0..160u32 {
            let sx = (x0 + (c as f64 + 0.5) / s).floor() as u32;
            let sy = ((r as f64 + 0.5) / s).floor() as u32;
            let a = id_of(&planes, labels.get_pixel(c, r).0[0]);
            agree += (a == id_of(&prop_planes, prop.get_pixel(sx, sy).0[0])) as usize;
        }
    }
    assert_eq!(agree, 96 * 160);
}

/// For looking at the views by eye: a propagated synthetic street (real propagation, `colmap`
/// noise), its preview, mesh render and PlaneRecover export, written to `$PLANEFORGE_LOOK`.
/// `PLANEFORGE_LOOK=/tmp/look cargo test -p planeforge-core --test export_synth -- --ignored --nocapture`
#[test]
#[ignore]
fn look_at_a_propagated_street() {
    use planeforge_core::export::{mesh, preview, render};
    let Ok(look) = std::env::var("PLANEFORGE_LOOK") else { return };
    let look = std::path::PathBuf::from(look);
    let street = look.join("street");
    let config = SynthConfig { frames: 30, width: 640, height: 360, shadows: false, ..SynthConfig::default() };
    synth::generate(&config, &street, &mut |_| {}).unwrap();
    Project::open(&street, &Overrides::none()).unwrap().propagate(None, &|_| {}).unwrap();
    let o = preview::PreviewOptions { panel_width: 320, overwrite: true, ..Default::default() };
    let r = preview::preview(&street, &look.join("preview"), &o, &NoProgress).unwrap();
    println!("preview: {r:?}");
    let p = export::project::Propagated::open(&street, &Overrides::none(), true).unwrap();
    let (m, report) = mesh::build(&p, &mesh::MeshOptions::default(), &NoProgress).unwrap();
    std::fs::write(look.join("planes.ply"), m.to_ply("look")).unwrap();
    for pl in &report.planes {
        println!(
            "plane {} {:?} frames {} area {:.1} m² triangles {}",
            pl.plane_id, pl.class, pl.frames, pl.area_m2, pl.triangles
        );
    }
    let rot = p.pose_metres(&p.frames[0]).rotation_matrix();
    let view = render::View::behind(&m, rot.row(2).transpose(), -rot.row(1).transpose(), 1200, 800).unwrap();
    render::render(&m, &view).save(look.join("mesh.png")).unwrap();
    let opts = ExportOptions { format: Format::PlaneRecover, overwrite: true, ..ExportOptions::default() };
    let e = export::export(&[street.clone()], &look.join("planerecover"), &opts, &NoProgress).unwrap();
    println!("export: {e:?}");
}
