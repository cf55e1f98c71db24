//! A small synthetic model with consistent tracks, for round-trip and interoperability tests.
#![allow(dead_code)]
use nalgebra::{Vector2, Vector3};
use planeforge_colmap::{Camera, CameraModel, Image, Point2D, Point3D, Pose, Reconstruction, TrackElement};
use std::path::PathBuf;

pub fn data() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/pandaset-002-front")
}

/// Deterministic values in [-1, 1) without a random-number crate (a 64-bit LCG).
pub struct Lcg(pub u64);
impl Lcg {
    pub fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// One camera per model id in `models`, three images per camera, points seen by 2-3 images.
/// Awkward values on purpose: names with `/`, an image without keypoints, keypoints without a
/// 3-D point, large and tiny doubles.
pub fn synthetic(models: std::ops::RangeInclusive<i32>) -> Reconstruction {
    let mut g = Lcg(7);
    let mut rec = Reconstruction::default();
    for id in models {
        let model = CameraModel::from_id(id).unwrap();
        let params = (0..model.num_params()).map(|k| if k < 2 { 500.0 + g.next() } else { g.next() * 1e-3 }).collect();
        let cam_id = 10 + id as u32;
        rec.cameras.insert(cam_id, Camera { id: cam_id, model, width: 640 + id as u64, height: 480, params });
    }
    let cam_ids: Vec<u32> = rec.cameras.keys().copied().collect();
    let mut image_id = 1u32;
    for &c in &cam_ids {
        for k in 0..3 {
            let q = [1.0 + g.next(), g.next(), g.next(), g.next()];
            let pose = Pose::from_qt(q, [g.next() * 10.0, g.next() * 1e-7, g.next() * 1e5]);
            let name = if k == 1 { format!("seq/cam{c}/{image_id}.jpg") } else { format!("{image_id}.png") };
            rec.images
                .insert(image_id, Image { id: image_id, cam_from_world: pose, camera_id: c, name, points2d: vec![] });
            image_id += 1;
        }
    }
    // The last image keeps no keypoints at all.
    let ids: Vec<u32> = rec.images.keys().copied().collect();
    let usable = &ids[..ids.len() - 1];
    let mut point_id = 1000u64;
    for (k, pair) in usable.windows(2).enumerate() {
        let mut track = Vec::new();
        for &im in pair.iter().chain(usable.get(k + 2)) {
            let image = rec.images.get_mut(&im).unwrap();
            track.push(TrackElement { image_id: im, point2d_idx: image.points2d.len() as u32 });
            image.points2d.push(Point2D {
                xy: Vector2::new(320.0 + 300.0 * g.next(), 240.0 + 1e-9 * g.next()),
                point3d_id: Some(point_id),
            });
            image.points2d.push(Point2D { xy: Vector2::new(0.5, 479.5), point3d_id: None });
        }
        let xyz = Vector3::new(g.next() * 100.0, g.next(), 1e-300 * g.next());
        let rgb = [(k * 37 % 256) as u8, 255, 0];
        rec.points3d.insert(point_id, Point3D { id: point_id, xyz, rgb, error: g.next().abs(), track });
        point_id += 3;
    }
    rec
}

/// The first difference between two models, described briefly (None when equal).
///
/// `quat_tol` allows a difference per quaternion component: COLMAP normalises quaternions when
/// it reads, which can move an already-unit quaternion by an ulp.
pub fn first_difference(a: &Reconstruction, b: &Reconstruction, quat_tol: f64) -> Option<String> {
    if a.cameras.keys().ne(b.cameras.keys()) {
        return Some(format!(
            "camera ids {:?} vs {:?}",
            a.cameras.keys().collect::<Vec<_>>(),
            b.cameras.keys().collect::<Vec<_>>()
        ));
    }
    for (x, y) in a.cameras.values().zip(b.cameras.values()) {
        if x != y {
            return Some(format!("camera {}: {x:?} vs {y:?}", x.id));
        }
    }
    if a.images.keys().ne(b.images.keys()) {
        return Some("image ids differ".into());
    }
    for (x, y) in a.images.values().zip(b.images.values()) {
        let (qa, qb) = (x.cam_from_world.qvec(), y.cam_from_world.qvec());
        let q_close = qa.iter().zip(&qb).all(|(u, v)| (u - v).abs() <= quat_tol);
        if !q_close || x.cam_from_world.translation != y.cam_from_world.translation {
            return Some(format!(
                "image {} pose: {:?} {:?} vs {:?} {:?}",
                x.id,
                x.cam_from_world.qvec(),
                x.cam_from_world.translation,
                y.cam_from_world.qvec(),
                y.cam_from_world.translation
            ));
        }
        if (x.camera_id, &x.name, x.points2d.len()) != (y.camera_id, &y.name, y.points2d.len()) {
            return Some(format!(
                "image {}: camera/name/count {:?} vs {:?}",
                x.id,
                (x.camera_id, &x.name, x.points2d.len()),
                (y.camera_id, &y.name, y.points2d.len())
            ));
        }
        for (k, (p, q)) in x.points2d.iter().zip(&y.points2d).enumerate() {
            if p != q {
                return Some(format!("image {} keypoint {k}: {p:?} vs {q:?}", x.id));
            }
        }
    }
    if a.points3d.keys().ne(b.points3d.keys()) {
        return Some("point ids differ".into());
    }
    for (x, y) in a.points3d.values().zip(b.points3d.values()) {
        if x != y {
            return Some(format!("point {}: {x:?} vs {y:?}", x.id));
        }
    }
    None
}
