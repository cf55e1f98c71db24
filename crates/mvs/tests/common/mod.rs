//! A textured plane filmed by a reference camera and a few source cameras, written as a COLMAP
//! workspace (PNG images, text model with sparse points and tracks), with its exact depth.
#![allow(dead_code)]
use nalgebra::{Point3, Vector2, Vector3};
use planeforge_colmap::{Camera, CameraModel, Image, Point2D, Point3D, Pose, Reconstruction, TrackElement};
use std::path::Path;

pub const W: usize = 160;
pub const H: usize = 120;
pub const F: f64 = 200.0;

/// A plane n·X + d = 0 (world frame, unit n facing the reference camera).
#[derive(Clone, Copy)]
pub struct Plane {
    pub n: Vector3<f64>,
    pub d: f64,
}

impl Plane {
    /// The plane through (0, 0, depth) tilted by `deg` about the y axis.
    pub fn tilted(depth: f64, deg: f64) -> Plane {
        let a = deg.to_radians();
        let n = Vector3::new(a.sin(), 0.0, -a.cos());
        Plane { n, d: -n.dot(&Vector3::new(0.0, 0.0, depth)) }
    }
}

fn hash(i: i64, j: i64) -> f64 {
    let mut h = (i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ (j as u64).wrapping_mul(0xc2b2_ae3d_27d4_eb4f);
    h ^= h >> 29;
    h = h.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    h ^= h >> 32;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

fn value_noise(u: f64, v: f64) -> f64 {
    let (i, j) = (u.floor(), v.floor());
    let (fu, fv) = (u - i, v - j);
    let (su, sv) = (fu * fu * (3.0 - 2.0 * fu), fv * fv * (3.0 - 2.0 * fv));
    let (i, j) = (i as i64, j as i64);
    let a = hash(i, j) + su * (hash(i + 1, j) - hash(i, j));
    let b = hash(i, j + 1) + su * (hash(i + 1, j + 1) - hash(i, j + 1));
    a + sv * (b - a)
}

/// Texture on the plane at in-plane coordinates (metres): three octaves of value noise.
fn texture(u: f64, v: f64) -> f64 {
    0.5 * value_noise(u / 0.08, v / 0.08)
        + 0.3 * value_noise(u / 0.04 + 17.0, v / 0.04)
        + 0.2 * value_noise(u / 0.2, v / 0.2 + 5.0)
}

pub fn camera() -> Camera {
    Camera {
        id: 1,
        model: CameraModel::Pinhole,
        width: W as u64,
        height: H as u64,
        params: vec![F, F, W as f64 / 2.0, H as f64 / 2.0],
    }
}

/// Camera centres: the reference at the origin, sources around it.
pub fn centres() -> Vec<Vector3<f64>> {
    vec![
        Vector3::zeros(),
        Vector3::new(0.4, 0.0, 0.0),
        Vector3::new(-0.4, 0.0, 0.0),
        Vector3::new(0.0, 0.3, 0.0),
        Vector3::new(0.0, -0.3, 0.05),
    ]
}

fn axes(p: &Plane) -> (Vector3<f64>, Vector3<f64>) {
    let a = p.n.cross(&Vector3::y()).normalize();
    (a, p.n.cross(&a))
}

/// Renders what camera `c` (identity rotation) sees, with 3×3 supersampling.
fn render(p: &Plane, c: &Vector3<f64>) -> image::GrayImage {
    let (a, b) = axes(p);
    let mut img = image::GrayImage::new(W as u32, H as u32);
    for r in 0..H {
        for col in 0..W {
            let mut acc = 0.0;
            for sy in 0..3 {
                for sx in 0..3 {
                    let x = col as f64 + (sx as f64 + 0.5) / 3.0;
                    let y = r as f64 + (sy as f64 + 0.5) / 3.0;
                    let dir = Vector3::new((x - W as f64 / 2.0) / F, (y - H as f64 / 2.0) / F, 1.0);
                    let t = -(p.n.dot(c) + p.d) / p.n.dot(&dir);
                    let xw = c + t * dir;
                    acc += texture(xw.dot(&a), xw.dot(&b));
                }
            }
            img.put_pixel(col as u32, r as u32, image::Luma([(acc / 9.0 * 255.0).round().clamp(0.0, 255.0) as u8]));
        }
    }
    img
}

/// Exact z-depth of reference pixel (col, row).
pub fn true_depth(p: &Plane, col: usize, row: usize) -> f64 {
    let dir = Vector3::new((col as f64 + 0.5 - W as f64 / 2.0) / F, (row as f64 + 0.5 - H as f64 / 2.0) / F, 1.0);
    -p.d / p.n.dot(&dir)
}

/// Writes `dir/images/*.png` and `dir/sparse/` for the plane.
pub fn write_workspace(dir: &Path, p: &Plane) {
    let images = dir.join("images");
    std::fs::create_dir_all(&images).unwrap();
    let mut rec = Reconstruction::default();
    rec.cameras.insert(1, camera());
    let cs = centres();
    for (k, c) in cs.iter().enumerate() {
        let name = format!("{k}.png");
        render(p, c).save(images.join(&name)).unwrap();
        let pose = Pose::from_qt([1.0, 0.0, 0.0, 0.0], [-c.x, -c.y, -c.z]);
        rec.images.insert(
            k as u32 + 1,
            Image { id: k as u32 + 1, cam_from_world: pose, camera_id: 1, name, points2d: vec![] },
        );
    }
    // Sparse points on the plane seen by every camera.
    let (a, b) = axes(p);
    let centre = Vector3::new(0.0, 0.0, -p.d / p.n.z);
    let mut id = 1u64;
    for i in -4..=4 {
        for j in -3..=3 {
            let x = centre + a * (i as f64 * 0.25) + b * (j as f64 * 0.25);
            let mut track = Vec::new();
            let mut obs = Vec::new();
            for (k, c) in cs.iter().enumerate() {
                let xc = x - c;
                let (u, v) = (F * xc.x / xc.z + W as f64 / 2.0, F * xc.y / xc.z + H as f64 / 2.0);
                if u > 1.0 && v > 1.0 && u < W as f64 - 1.0 && v < H as f64 - 1.0 {
                    obs.push((k as u32 + 1, Vector2::new(u, v)));
                }
            }
            if obs.len() < 2 {
                continue;
            }
            for (img_id, xy) in obs {
                let im = rec.images.get_mut(&img_id).unwrap();
                track.push(TrackElement { image_id: img_id, point2d_idx: im.points2d.len() as u32 });
                im.points2d.push(Point2D { xy, point3d_id: Some(id) });
            }
            let p3 = Point3::from(x);
            rec.points3d.insert(id, Point3D { id, xyz: p3.coords, rgb: [128; 3], error: 0.5, track });
            id += 1;
        }
    }
    rec.write_text(&dir.join("sparse")).unwrap();
}
