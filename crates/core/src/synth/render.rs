//! Ray casting: for every pixel the nearest surface gives colour (albedo × sun and sky light,
//! hard shadows, sky reflections in glass, distance haze), exact z-depth, the camera-frame
//! normal and the ground-truth plane id. Rows render in parallel; every random value is a hash
//! of (frame, pixel), so output is identical whatever the thread count.
use super::grid::Grid;
use super::hash::{fbm2, hash3, stream, tri3};
use super::layout::Street;
use super::prim::{Hit, NO_PLANE};
use super::rig::Rig;
use super::texture::{albedo, Material};
use nalgebra::{Matrix3, Point3, Vector3};
use planeforge_colmap::Pose;
use rayon::prelude::*;

/// Rays that travel this far (metres) without a hit see the sky.
pub const FAR: f64 = 600.0;

/// A street ready to render.
pub struct World {
    pub street: Street,
    pub grid: Grid,
    pub shadows: bool,
    seed: u64,
    srgb: Vec<u8>,
}

/// Everything rendered for one frame, row-major; `normal` is channel-planar like COLMAP maps.
#[derive(Clone, Debug)]
pub struct Frame {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<u8>,
    /// z-depth in metres, 0 where the pixel sees the sky.
    pub depth: Vec<f32>,
    /// Camera-frame unit normals towards the camera (3 planes of width·height).
    pub normal: Vec<f32>,
    /// Ground-truth plane id + 1, 0 = non-planar or sky.
    pub plane: Vec<u16>,
}

/// One rendered pixel.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub rgb: [u8; 3],
    pub depth: f32,
    pub normal: [f32; 3],
    pub plane: u16,
}

const SENSOR: u64 = 0x5e45;
const EXPOSURE: f64 = 1.0;

impl World {
    pub fn new(street: Street, seed: u64, shadows: bool) -> World {
        let grid = Grid::new(&street);
        let srgb = (0..4096)
            .map(|i| {
                let x = i as f64 / 4095.0;
                let s = if x <= 0.003_130_8 { 12.92 * x } else { 1.055 * x.powf(1.0 / 2.4) - 0.055 };
                (s * 255.0).round().clamp(0.0, 255.0) as u8
            })
            .collect();
        World { street, grid, shadows, seed, srgb }
    }

    /// Nearest surface along a world ray.
    pub fn trace(&self, o: &Point3<f64>, dir: &Vector3<f64>) -> Option<Hit> {
        self.grid.trace(&self.street, o, dir, FAR)
    }

    fn sky(&self, d: &Vector3<f64>) -> [f64; 3] {
        let sun = self.street.sun;
        let e = d.z.max(0.0);
        let h = e.sqrt();
        let horizon = [0.62, 0.70, 0.80];
        let zenith = [0.12, 0.26, 0.62];
        let mut c = [0.0; 3];
        for i in 0..3 {
            c[i] = horizon[i] + (zenith[i] - horizon[i]) * h;
        }
        if d.z > 0.01 {
            let k = 1.0 / d.z;
            let n = fbm2(self.seed ^ 0xc10d, d.x * k * 1.5, d.y * k * 1.5);
            let cover = ((n - 0.52) / 0.2).clamp(0.0, 1.0) * (1.0 - (-d.z * 12.0).exp());
            for v in &mut c {
                *v += (0.85 - *v) * cover;
            }
        }
        let cs = d.dot(&sun).max(0.0);
        let glow = cs.powi(64) * 0.8 + cs.powi(6) * 0.12;
        for v in &mut c {
            *v += glow;
        }
        c
    }

    /// Linear radiance of a surface hit seen along `dir` (not unit) from `o`.
    fn shade(&self, o: &Point3<f64>, dir: &Vector3<f64>, hit: &Hit, focal: f64) -> [f64; 3] {
        let p = o + dir * hit.t;
        let dlen = dir.norm();
        let dist = hit.t * dlen;
        let cos = (hit.normal.dot(dir) / dlen).abs();
        let footprint = dist / (focal * cos.max(0.12));
        let road =
            if hit.material == Material::Asphalt { Some(self.grid.road_coords(&self.street, p.x, p.y)) } else { None };
        let (uv, object) = if hit.material == Material::Asphalt { ([p.x, p.y], 0) } else { (hit.uv, hit.object) };
        let a = albedo(hit.material, uv, object, footprint, road.as_ref());
        let sun = self.street.sun;
        let n = hit.normal;
        let mut direct = n.dot(&sun).max(0.0);
        if direct > 0.0 && self.shadows && self.grid.occluded(&self.street, &(p + n * 1e-4), &sun, 300.0) {
            direct = 0.0;
        }
        let ambient = 0.22 * (0.65 + 0.35 * n.z);
        let sun_c = [1.25, 1.17, 1.05];
        let amb_c = [0.85, 0.95, 1.15];
        let mut c = [0.0; 3];
        for i in 0..3 {
            c[i] = a[i] * (amb_c[i] * ambient + sun_c[i] * direct);
        }
        let refl = hit.material.reflectance();
        if refl > 0.0 {
            let d = dir / dlen;
            let r = d - n * (2.0 * d.dot(&n));
            let f = refl * (0.4 + 0.6 * (1.0 - cos).powi(3));
            let s = self.sky(&r);
            for i in 0..3 {
                c[i] = c[i] * (1.0 - f) + s[i] * f;
            }
        }
        let haze = 1.0 - (-dist / 600.0).exp();
        let horizon = [0.62, 0.70, 0.80];
        for i in 0..3 {
            c[i] += (horizon[i] - c[i]) * haze;
        }
        c
    }

    #[inline]
    fn to_srgb(&self, v: f64) -> u8 {
        // Linear up to 0.8, then a soft shoulder: keeps contrast in the mid-tones.
        let x = v * EXPOSURE;
        let t = if x < 0.8 { x } else { 0.8 + 0.2 * (1.0 - (-(x - 0.8) / 0.2).exp()) };
        self.srgb[((t * 4095.0) as usize).min(4095)]
    }
}

/// Rotation rows and centre of a pose, reused for every pixel.
pub struct View {
    world_from_cam: Matrix3<f64>,
    cam_from_world: Matrix3<f64>,
    centre: Point3<f64>,
    key: u64,
}

impl View {
    pub fn new(pose: &Pose, frame: usize, seed: u64) -> View {
        let r = pose.rotation_matrix();
        View {
            world_from_cam: r.transpose(),
            cam_from_world: r,
            centre: pose.center(),
            key: stream(seed, SENSOR, frame as u64),
        }
    }
}

/// Renders pixel (col, row) of a frame.
pub fn sample(world: &World, rig: &Rig, view: &View, col: usize, row: usize) -> Sample {
    let ray = rig.rays[row * rig.width + col];
    let dir = view.world_from_cam * ray;
    let o = view.centre;
    let (lin, depth, normal, plane) = match world.trace(&o, &dir) {
        Some(hit) => {
            let c = world.shade(&o, &dir, &hit, rig.focal);
            let n = view.cam_from_world * hit.normal;
            let plane = if hit.plane == NO_PLANE { 0 } else { (hit.plane + 1).min(u16::MAX as u32) as u16 };
            (c, hit.t as f32, [n.x as f32, n.y as f32, n.z as f32], plane)
        }
        None => (world.sky(&dir.normalize()), 0.0, [0.0; 3], 0),
    };
    // Vignetting and sensor noise.
    let (x, y) = (ray.x, ray.y);
    let vig = 1.0 - 0.22 * (x * x + y * y) / (0.64f64.powi(2) + 0.36f64.powi(2));
    let noise = tri3(hash3(view.key, col as i64, row as i64, 0));
    let mut rgb = [0u8; 3];
    for (i, v) in rgb.iter_mut().enumerate() {
        *v = world.to_srgb((lin[i] * vig + 0.006 * noise[i]).max(0.0));
    }
    Sample { rgb, depth, normal, plane }
}

/// Renders a whole frame.
pub fn render(world: &World, rig: &Rig, pose: &Pose, frame: usize, seed: u64) -> Frame {
    let (w, h) = (rig.width, rig.height);
    let view = View::new(pose, frame, seed);
    let mut out = Frame {
        width: w,
        height: h,
        rgb: vec![0; 3 * w * h],
        depth: vec![0.0; w * h],
        normal: vec![0.0; 3 * w * h],
        plane: vec![0; w * h],
    };
    let (nx, rest) = out.normal.split_at_mut(w * h);
    let (ny, nz) = rest.split_at_mut(w * h);
    out.rgb
        .par_chunks_mut(3 * w)
        .zip(out.depth.par_chunks_mut(w))
        .zip(out.plane.par_chunks_mut(w))
        .zip(nx.par_chunks_mut(w))
        .zip(ny.par_chunks_mut(w))
        .zip(nz.par_chunks_mut(w))
        .enumerate()
        .for_each(|(row, (((((rgb, depth), plane), nx), ny), nz))| {
            for col in 0..w {
                let s = sample(world, rig, &view, col, row);
                rgb[3 * col..3 * col + 3].copy_from_slice(&s.rgb);
                depth[col] = s.depth;
                plane[col] = s.plane;
                nx[col] = s.normal[0];
                ny[col] = s.normal[1];
                nz[col] = s.normal[2];
            }
        });
    out
}
