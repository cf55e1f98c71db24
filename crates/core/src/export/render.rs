//! A small z-buffer rasteriser for looking at the plane mesh without a 3-D viewer: flat-shaded
//! triangles seen through a pinhole camera placed behind and above the sequence's first camera.
use super::ply::Mesh;
use image::{Rgb, RgbImage};
use nalgebra::{Matrix3, Vector3};

#[derive(Clone, Debug)]
pub struct View {
    pub eye: Vector3<f64>,
    pub target: Vector3<f64>,
    pub up: Vector3<f64>,
    pub fov_y_deg: f64,
    pub width: u32,
    pub height: u32,
}

impl View {
    /// Looks along `forward` at the plane patches' centroid from `back` metres behind and `above`
    /// metres over it (`up` is the world's up direction, e.g. minus a camera's y axis).
    pub fn behind(mesh: &Mesh, forward: Vector3<f64>, up: Vector3<f64>, width: u32, height: u32) -> Option<View> {
        let pts: Vec<Vector3<f64>> = mesh
            .faces
            .iter()
            .filter(|f| f.plane_id >= 0)
            .flat_map(|f| f.v)
            .map(|i| Vector3::from(mesh.vertices[i as usize].map(|x| x as f64)))
            .collect();
        if pts.is_empty() {
            return None;
        }
        let c = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
        let r = pts.iter().map(|p| (p - c).norm()).fold(0.0, f64::max).max(1.0);
        let up = up.normalize();
        let fwd = (forward - up * forward.dot(&up)).normalize();
        Some(View { eye: c - fwd * 1.1 * r + up * 0.9 * r, target: c, up, fov_y_deg: 50.0, width, height })
    }
}

/// Renders the mesh; faces facing either way are drawn, shaded by the angle to the view ray.
pub fn render(mesh: &Mesh, view: &View) -> RgbImage {
    let (w, h) = (view.width as usize, view.height as usize);
    let mut img = RgbImage::from_pixel(view.width, view.height, Rgb([245, 245, 245]));
    let mut zbuf = vec![f64::INFINITY; w * h];
    let fwd = (view.target - view.eye).normalize();
    let right = fwd.cross(&view.up).normalize();
    let down = fwd.cross(&right);
    let rot = Matrix3::from_rows(&[right.transpose(), down.transpose(), fwd.transpose()]);
    let f = 0.5 * h as f64 / (0.5 * view.fov_y_deg.to_radians()).tan();
    let to_cam = |p: [f32; 3]| rot * (Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) - view.eye);
    for face in &mesh.faces {
        let v = face.v.map(|i| to_cam(mesh.vertices[i as usize]));
        if v.iter().any(|p| p.z < 0.05) {
            continue;
        }
        let n = (v[1] - v[0]).cross(&(v[2] - v[0]));
        if n.norm() == 0.0 {
            continue;
        }
        let centre = (v[0] + v[1] + v[2]) / 3.0;
        let shade = 0.35 + 0.65 * (n.normalize().dot(&centre.normalize())).abs();
        let col = face.v.iter().fold([0f64; 3], |a, &i| {
            let c = mesh.colours[i as usize];
            [a[0] + c[0] as f64 / 3.0, a[1] + c[1] as f64 / 3.0, a[2] + c[2] as f64 / 3.0]
        });
        let px = col.map(|c| (c * shade).round().clamp(0.0, 255.0) as u8);
        let s = v.map(|p| (f * p.x / p.z + w as f64 / 2.0, f * p.y / p.z + h as f64 / 2.0, p.z));
        let (x0, x1) = (
            s.iter().map(|q| q.0).fold(f64::INFINITY, f64::min),
            s.iter().map(|q| q.0).fold(f64::NEG_INFINITY, f64::max),
        );
        let (y0, y1) = (
            s.iter().map(|q| q.1).fold(f64::INFINITY, f64::min),
            s.iter().map(|q| q.1).fold(f64::NEG_INFINITY, f64::max),
        );
        let (cx0, cx1) = ((x0.floor().max(0.0)) as usize, (x1.ceil().min(w as f64)) as usize);
        let (cy0, cy1) = ((y0.floor().max(0.0)) as usize, (y1.ceil().min(h as f64)) as usize);
        let area = (s[1].0 - s[0].0) * (s[2].1 - s[0].1) - (s[2].0 - s[0].0) * (s[1].1 - s[0].1);
        if area.abs() < 1e-12 {
            continue;
        }
        for y in cy0..cy1 {
            for x in cx0..cx1 {
                let (qx, qy) = (x as f64 + 0.5, y as f64 + 0.5);
                let e = |a: (f64, f64, f64), b: (f64, f64, f64)| (b.0 - a.0) * (qy - a.1) - (b.1 - a.1) * (qx - a.0);
                let (w0, w1, w2) = (e(s[1], s[2]) / area, e(s[2], s[0]) / area, e(s[0], s[1]) / area);
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                // Perspective-correct depth: interpolate 1/z.
                let inv_z = w0 / s[0].2 + w1 / s[1].2 + w2 / s[2].2;
                let z = 1.0 / inv_z;
                let k = y * w + x;
                if z < zbuf[k] {
                    zbuf[k] = z;
                    img.put_pixel(x as u32, y as u32, Rgb(px));
                }
            }
        }
    }
    img
}
