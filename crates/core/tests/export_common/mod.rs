//! A tiny propagated project with known geometry, written the way the pipeline writes one:
//! COLMAP text model (model units), images, geometric depth maps, planeforge.toml with a scale
//! factor, and out/ (segmentation, planes, run record) from the true planes, written through the
//! project's `OutDir`.
#![allow(dead_code)]
use image::{GrayImage, Rgb, RgbImage};
use nalgebra::{Point3, Vector3};
use planeforge_core::colmap::{Camera, CameraModel, DepthMap, Image, Pose, Reconstruction};
use planeforge_core::project::{Overrides, Project};
use planeforge_core::records::{FramePlanes, LabelRecord, Quality};
use planeforge_core::settings::Settings;
use planeforge_core::sink::{FrameOutcome, FrameResult, RunOutcome, Sink};
use planeforge_core::Plane;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub const W: usize = 80;
pub const H: usize = 48;
pub const F: f64 = 40.0;
pub const CX: f64 = 40.0;
pub const CY: f64 = 24.0;
/// Metres per model unit.
pub const SCALE: f64 = 2.5;
pub const FRAMES: usize = 6;

/// (plane id, class, world plane)
pub fn planes() -> Vec<(u32, &'static str, Plane)> {
    vec![
        (7, "road", Plane::new(Vector3::new(0.0, 1.0, 0.0), -1.5).unwrap()),
        (3, "facade", Plane::new(Vector3::new(1.0, 0.0, 0.0), -4.0).unwrap()),
        (12, "facade", Plane::new(Vector3::new(0.0, 0.0, 1.0), -30.0).unwrap()),
        (20, "window", Plane::new(Vector3::new(1.0, 0.0, 0.0), -4.3).unwrap()),
    ]
}

pub struct Truth {
    pub name: String,
    pub stem: String,
    /// Metric cam_from_world.
    pub pose: Pose,
    /// Metres per pixel, 0 = sky.
    pub depth: Vec<f32>,
    /// Plane id per pixel (None = non-planar).
    pub plane: Vec<Option<u32>>,
}

pub struct Fixture {
    pub _tmp: tempfile::TempDir,
    pub root: PathBuf,
    pub project: PathBuf,
    pub truth: Vec<Truth>,
}

pub fn camera() -> Camera {
    Camera { id: 1, model: CameraModel::Pinhole, width: W as u64, height: H as u64, params: vec![F, F, CX, CY] }
}

pub fn ray(c: f64, r: f64) -> Vector3<f64> {
    Vector3::new((c - CX) / F, (r - CY) / F, 1.0)
}

/// Which plane (and depth) a pixel centre sees in frame k.
fn see(pose: &Pose, c: usize, r: usize) -> (f32, Option<u32>) {
    if (10..13).contains(&c) && r > 20 {
        return (5.0, None); // a pole: non-planar
    }
    let ray = ray(c as f64 + 0.5, r as f64 + 0.5);
    let mut best: Option<(f64, u32)> = None;
    for (id, _, p) in planes() {
        if id == 20 {
            continue;
        }
        if let Some(z) = p.to_cam(pose).ray_depth(&ray) {
            // Finite facades: the building is 5.5 m tall, the back wall 4.5 m; above them is sky.
            let x = pose.inverse().transform(&Point3::from(ray * z));
            let inside = match id {
                3 => x.y > -4.0,
                12 => x.y > -3.0 && x.x < 4.0,
                _ => true,
            };
            if inside && best.is_none_or(|b| z < b.0) {
                best = Some((z, id));
            }
        }
    }
    match best {
        Some((z, id)) if z < 60.0 => {
            if id == 3 {
                // A window recessed into the facade: its own plane, a hole in the facade.
                let x = pose.inverse().transform(&Point3::from(ray * z));
                if (-0.8..0.2).contains(&x.y) && (9.0..13.0).contains(&x.z) {
                    let w = planes()[3].2.to_cam(pose);
                    return (w.ray_depth(&ray).unwrap_or(z) as f32, Some(20));
                }
            }
            (z as f32, Some(id))
        }
        _ => (0.0, None),
    }
}

pub fn key_of(k: usize) -> usize {
    if k < 3 {
        1
    } else {
        4
    }
}

pub fn build() -> Fixture {
    build_with(|_| {})
}

pub fn build_with(edit: impl FnOnce(&mut Settings)) -> Fixture {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path().to_path_buf();
    let project = root.join("proj");
    let ws = project.join("colmap");
    std::fs::create_dir_all(ws.join("images")).unwrap();
    std::fs::create_dir_all(ws.join("stereo/depth_maps")).unwrap();
    let mut model = Reconstruction::default();
    model.cameras.insert(1, camera());
    let mut truth = Vec::new();
    for k in 0..FRAMES {
        let name = format!("f{k:03}.png");
        let stem = format!("f{k:03}");
        let pose = Pose {
            rotation: nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.02 * k as f64, 0.0),
            translation: Vector3::new(0.1 * k as f64, 0.0, -(k as f64)),
        };
        let mut depth = vec![0f32; W * H];
        let mut plane = vec![None; W * H];
        for r in 0..H {
            for c in 0..W {
                let (z, id) = see(&pose, c, r);
                depth[r * W + c] = z;
                plane[r * W + c] = id;
            }
        }
        let img = RgbImage::from_fn(W as u32, H as u32, |c, r| {
            let i = r as usize * W + c as usize;
            let base = match plane[i] {
                Some(id) => planeforge_core::export::colour::plane_colour(id),
                None => [40, 90, 200],
            };
            let t = ((c * 7 + r * 3 + k as u32) % 17) as u8;
            Rgb([base[0].saturating_add(t), base[1].saturating_sub(t), base[2]])
        });
        img.save(ws.join("images").join(&name)).unwrap();
        let model_depth: Vec<f32> = depth.iter().map(|&z| (z as f64 / SCALE) as f32).collect();
        DepthMap::new(W, H, model_depth)
            .0
            .write(&ws.join("stereo/depth_maps").join(format!("{name}.geometric.bin")))
            .unwrap();
        let model_pose = Pose { rotation: pose.rotation, translation: pose.translation / SCALE };
        model.images.insert(
            k as u32 + 1,
            Image { id: k as u32 + 1, cam_from_world: model_pose, camera_id: 1, name: name.clone(), points2d: vec![] },
        );
        truth.push(Truth { name, stem, pose, depth, plane });
    }
    model.write_text(&ws.join("sparse/0")).unwrap();
    let mut settings = Settings::for_project(&project);
    settings.scale.factor = Some(SCALE);
    edit(&mut settings);
    settings.save().unwrap();
    write_out(&project, &truth);
    Fixture { _tmp: tmp, root, project, truth }
}

/// out/ from the truth, written the way propagation writes it: one run through the project's
/// `OutDir`, every frame written.
pub fn write_out(project: &Path, truth: &[Truth]) {
    let p = Project::open(project, &Overrides::none()).unwrap();
    let run = p.run_writer().unwrap();
    for (k, t) in truth.iter().enumerate() {
        run.accept(&frame_result(t, k)).unwrap();
    }
    let frames = truth.iter().enumerate().map(|(k, t)| (k, t.stem.clone(), FrameOutcome::Written)).collect();
    run.finish(&RunOutcome { frames, partial: false }).unwrap();
}

/// A frame's answer from the truth: labels numbered against plane order (not equal to the ids).
pub fn frame_result(t: &Truth, k: usize) -> FrameResult {
    let present: Vec<(u32, &'static str, Plane)> =
        planes().into_iter().filter(|(id, _, _)| t.plane.iter().any(|p| *p == Some(*id))).collect();
    let label_of: BTreeMap<u32, u8> =
        present.iter().rev().enumerate().map(|(i, (id, _, _))| (*id, i as u8 + 1)).collect();
    let labels =
        GrayImage::from_raw(W as u32, H as u32, t.plane.iter().map(|p| p.map_or(0, |id| label_of[&id])).collect())
            .unwrap();
    let q = t.pose.qvec();
    let tr = t.pose.translation;
    let records = present
        .iter()
        .map(|(id, class, p)| {
            let c = p.to_cam(&t.pose);
            LabelRecord {
                label: label_of[id] as u32,
                plane_id: *id,
                class: Some(class.to_string()),
                n_world: [p.n.x, p.n.y, p.n.z],
                d_world: p.d,
                n_cam: [c.n.x, c.n.y, c.n.z],
                d_cam: c.d,
                pixels: t.plane.iter().filter(|x| **x == Some(*id)).count() as u64,
                inlier_ratio: 1.0,
                rms_m: 0.0,
            }
        })
        .collect();
    let key = format!("f{:03}", key_of(k));
    let fp = FramePlanes {
        image: t.name.clone(),
        width: W as u32,
        height: H as u32,
        cam_from_world: Some([q[0], q[1], q[2], q[3], tr.x, tr.y, tr.z]),
        labels: records,
        quality: Quality {
            source_key_frames: vec![key],
            key_distance: k as i64 - key_of(k) as i64,
            planar_fraction: t.plane.iter().filter(|p| p.is_some()).count() as f64 / (W * H) as f64,
            mean_abs_residual_m: 0.01 * k as f64,
            depth_consistent_fraction: 0.9,
            review: k == 5,
            review_reasons: if k == 5 { vec!["test flag".into()] } else { vec![] },
            ..Default::default()
        },
    };
    FrameResult { frame_index: k, stem: t.stem.clone(), labels, planes: fp }
}

/// All files under a folder with their bytes, relative paths sorted.
pub fn tree(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((
                    p.strip_prefix(dir).unwrap().to_string_lossy().replace('\\', "/"),
                    std::fs::read(&p).unwrap(),
                ));
            }
        }
    }
    out.sort();
    out
}
