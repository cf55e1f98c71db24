//! What COLMAP does to depth and normal maps and poses, imitated: depth noise growing with
//! depth (relative plus quadratic, spatially correlated at patch scale, with a smooth warp),
//! foreground fattening over depth edges, outliers, holes in the sky, in texture-less areas, at
//! grazing angles and far away; the photometric pass noisier and less filtered than the
//! geometric one; small pose noise (and drift for `hard`).
use super::hash::{gauss3, stream, Field, PixelRng};
use super::render::Frame;
use nalgebra::{UnitQuaternion, Vector3};
use planeforge_colmap::Pose;
use rayon::prelude::*;

/// Noise presets of `planeforge synth --noise`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NoisePreset {
    /// Exact maps (model units) and poses; holes only where the sky is.
    Clean,
    /// Typical COLMAP output on a well-textured street.
    Colmap,
    /// A difficult sequence: more noise, fatter edges, more outliers and holes, pose drift.
    Hard,
}

impl NoisePreset {
    pub fn as_str(self) -> &'static str {
        match self {
            NoisePreset::Clean => "clean",
            NoisePreset::Colmap => "colmap",
            NoisePreset::Hard => "hard",
        }
    }
    pub fn parse(s: &str) -> Option<NoisePreset> {
        match s {
            "clean" => Some(NoisePreset::Clean),
            "colmap" => Some(NoisePreset::Colmap),
            "hard" => Some(NoisePreset::Hard),
            _ => None,
        }
    }
}

/// Degradation of one kind of dense map.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapNoise {
    /// Depth σ relative to depth.
    pub rel: f64,
    /// Depth σ per metre of depth squared (grows like depth²/baseline).
    pub quad: f64,
    /// Amplitude of a smooth relative warp over the image.
    pub warp: f64,
    /// Fraction of pixels with a wrong depth.
    pub outliers: f64,
    /// Foreground bleeding over depth edges, pixels.
    pub fatten: usize,
    /// Mean local gradient (8-bit levels) below which a pixel is texture-less; 0 = never.
    pub textureless: f64,
    /// Texture-less, grazing and far pixels keep a (very noisy) value instead of a hole.
    pub fill: bool,
    /// Holes where |cos(normal, ray)| is below this.
    pub grazing_cos: f64,
    /// Metres beyond which depth is missing (0 = no limit).
    pub max_depth: f64,
    /// Normal noise σ, degrees.
    pub normal_deg: f64,
    /// Random holes, fraction of pixels.
    pub dropout: f64,
}

/// A full noise model: both map kinds, poses, keypoints.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseModel {
    pub geometric: MapNoise,
    pub photometric: MapNoise,
    /// Per-frame pose jitter σ: rotation (degrees) and translation (metres).
    pub rot_deg: f64,
    pub trans_m: f64,
    /// σ of the per-frame change of the world drift's rate: degrees and metres.
    pub drift_deg: f64,
    pub drift_m: f64,
    /// Keypoint localisation σ, pixels.
    pub pixel: f64,
}

const EXACT: MapNoise = MapNoise {
    rel: 0.0,
    quad: 0.0,
    warp: 0.0,
    outliers: 0.0,
    fatten: 0,
    textureless: 0.0,
    fill: false,
    grazing_cos: 0.0,
    max_depth: 0.0,
    normal_deg: 0.0,
    dropout: 0.0,
};

impl NoiseModel {
    pub fn preset(p: NoisePreset) -> NoiseModel {
        match p {
            NoisePreset::Clean => NoiseModel {
                geometric: EXACT,
                photometric: EXACT,
                rot_deg: 0.0,
                trans_m: 0.0,
                drift_deg: 0.0,
                drift_m: 0.0,
                pixel: 0.0,
            },
            NoisePreset::Colmap => NoiseModel {
                geometric: MapNoise {
                    rel: 0.004,
                    quad: 0.0003,
                    warp: 0.004,
                    outliers: 0.002,
                    fatten: 2,
                    textureless: 1.2,
                    fill: false,
                    grazing_cos: 0.12,
                    max_depth: 90.0,
                    normal_deg: 4.0,
                    dropout: 0.01,
                },
                photometric: MapNoise {
                    rel: 0.01,
                    quad: 0.0008,
                    warp: 0.008,
                    outliers: 0.03,
                    fatten: 3,
                    textureless: 1.2,
                    fill: true,
                    grazing_cos: 0.06,
                    max_depth: 160.0,
                    normal_deg: 10.0,
                    dropout: 0.002,
                },
                rot_deg: 0.01,
                trans_m: 0.002,
                drift_deg: 0.0002,
                drift_m: 0.0001,
                pixel: 0.5,
            },
            NoisePreset::Hard => NoiseModel {
                geometric: MapNoise {
                    rel: 0.012,
                    quad: 0.001,
                    warp: 0.012,
                    outliers: 0.01,
                    fatten: 4,
                    textureless: 2.0,
                    fill: false,
                    grazing_cos: 0.2,
                    max_depth: 60.0,
                    normal_deg: 8.0,
                    dropout: 0.05,
                },
                photometric: MapNoise {
                    rel: 0.03,
                    quad: 0.0025,
                    warp: 0.02,
                    outliers: 0.08,
                    fatten: 6,
                    textureless: 2.0,
                    fill: true,
                    grazing_cos: 0.1,
                    max_depth: 120.0,
                    normal_deg: 18.0,
                    dropout: 0.01,
                },
                rot_deg: 0.02,
                trans_m: 0.003,
                drift_deg: 0.0006,
                drift_m: 0.0004,
                pixel: 0.9,
            },
        }
    }
}

/// Mean absolute luminance gradient over a 7×7 window of a 3×3-smoothed image (8-bit levels):
/// where it is low, PatchMatch has nothing to match.
pub fn texture_measure(rgb: &[u8], w: usize, h: usize) -> Vec<f32> {
    let lum: Vec<f32> = rgb.chunks_exact(3).map(|p| (p[0] as f32 + 2.0 * p[1] as f32 + p[2] as f32) * 0.25).collect();
    let smooth = box_filter(&lum, w, h, 1);
    let mut grad = vec![0f32; w * h];
    grad.par_chunks_mut(w).enumerate().for_each(|(r, row)| {
        let up = r.saturating_sub(1);
        let down = (r + 1).min(h - 1);
        for c in 0..w {
            let l = c.saturating_sub(1);
            let rr = (c + 1).min(w - 1);
            row[c] = (smooth[r * w + rr] - smooth[r * w + l]).abs() + (smooth[down * w + c] - smooth[up * w + c]).abs();
        }
    });
    box_filter(&grad, w, h, 3)
}

/// Mean over a (2r+1)² window, clamped at the borders.
fn box_filter(src: &[f32], w: usize, h: usize, r: usize) -> Vec<f32> {
    let mut tmp = vec![0f32; w * h];
    tmp.par_chunks_mut(w).enumerate().for_each(|(row, out)| {
        let line = &src[row * w..(row + 1) * w];
        for (c, o) in out.iter_mut().enumerate() {
            let (a, b) = (c.saturating_sub(r), (c + r).min(w - 1));
            *o = line[a..=b].iter().sum::<f32>() / (b - a + 1) as f32;
        }
    });
    let mut out = vec![0f32; w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(row, o)| {
        let (a, b) = (row.saturating_sub(r), (row + r).min(h - 1));
        for (c, v) in o.iter_mut().enumerate() {
            let mut s = 0.0;
            for rr in a..=b {
                s += tmp[rr * w + c];
            }
            *v = s / (b - a + 1) as f32;
        }
    });
    out
}

/// For every pixel the nearest depth in a (2r+1)² window and the pixel it came from (sky = ∞).
fn min_filter(depth: &[f32], w: usize, h: usize, r: usize) -> Vec<(f32, u32)> {
    let val = |d: f32| if d > 0.0 { d } else { f32::INFINITY };
    let mut tmp = vec![(0f32, 0u32); w * h];
    tmp.par_chunks_mut(w).enumerate().for_each(|(row, out)| {
        for (c, o) in out.iter_mut().enumerate() {
            let (a, b) = (c.saturating_sub(r), (c + r).min(w - 1));
            let mut best = (f32::INFINITY, (row * w + c) as u32);
            for cc in a..=b {
                let v = val(depth[row * w + cc]);
                if v < best.0 {
                    best = (v, (row * w + cc) as u32);
                }
            }
            *o = best;
        }
    });
    let mut out = vec![(0f32, 0u32); w * h];
    out.par_chunks_mut(w).enumerate().for_each(|(row, o)| {
        let (a, b) = (row.saturating_sub(r), (row + r).min(h - 1));
        for (c, v) in o.iter_mut().enumerate() {
            let mut best = tmp[row * w + c];
            for rr in a..=b {
                let t = tmp[rr * w + c];
                if t.0 < best.0 {
                    best = t;
                }
            }
            *v = best;
        }
    });
    out
}

/// COLMAP-like depth (model units) and normal maps from exact ones. `rays` are the camera-frame
/// pixel rays, `texture` the output of [`texture_measure`], `key` a per-frame, per-kind stream.
pub fn degrade(
    frame: &Frame,
    rays: &[Vector3<f64>],
    texture: &[f32],
    m: &MapNoise,
    key: u64,
    metres_per_unit: f64,
) -> (Vec<f32>, Vec<f32>) {
    let (w, h) = (frame.width, frame.height);
    let n = w * h;
    let fat = if m.fatten > 0 { Some(min_filter(&frame.depth, w, h, m.fatten)) } else { None };
    let mut depth = vec![0f32; n];
    let mut normal = vec![0f32; 3 * n];
    let sigma_n = m.normal_deg.to_radians();
    let inv_scale = 1.0 / metres_per_unit;
    let patch_field = Field::new(key ^ 0x9a7c, w, h, 6.0);
    let warp_field = Field::new(key ^ 0x3a7f, w, h, 48.0);
    let (nx, rest) = normal.split_at_mut(n);
    let (ny, nz) = rest.split_at_mut(n);
    depth
        .par_chunks_mut(w)
        .zip(nx.par_chunks_mut(w))
        .zip(ny.par_chunks_mut(w))
        .zip(nz.par_chunks_mut(w))
        .enumerate()
        .for_each(|(row, (((d_out, nx), ny), nz))| {
            for col in 0..w {
                let i = row * w + col;
                let mut rng = PixelRng::new(key, i as u64);
                let mut src = i;
                let mut z = frame.depth[i] as f64;
                let u_fat = rng.unit();
                if let Some(f) = &fat {
                    let (fz, fi) = f[i];
                    let own = if z > 0.0 { z as f32 } else { f32::INFINITY };
                    if fz.is_finite() && fz < own * 0.95 && u_fat < 0.85 {
                        z = fz as f64;
                        src = fi as usize;
                    }
                }
                if !(z > 0.0) || rng.unit() < m.dropout {
                    continue;
                }
                let ray = rays[i];
                let mut nv = Vector3::new(
                    frame.normal[src] as f64,
                    frame.normal[n + src] as f64,
                    frame.normal[2 * n + src] as f64,
                );
                let cos = (nv.dot(&ray) / ray.norm()).abs();
                let mut spoil = 1.0;
                let mut bad = false;
                if m.textureless > 0.0 && (texture[i] as f64) < m.textureless {
                    bad = true;
                }
                if cos < m.grazing_cos || (m.max_depth > 0.0 && z > m.max_depth) {
                    bad = true;
                }
                if bad {
                    if !m.fill {
                        continue;
                    }
                    spoil = 4.0;
                }
                if m.rel == 0.0 && m.quad == 0.0 && m.warp == 0.0 && m.outliers == 0.0 && sigma_n == 0.0 {
                    d_out[col] = (z * inv_scale) as f32;
                    nx[col] = nv.x as f32;
                    ny[col] = nv.y as f32;
                    nz[col] = nv.z as f32;
                    continue;
                }
                let white = rng.gauss();
                let patch = (patch_field.at(col, row) - 0.5) * 3.0;
                let warp = (warp_field.at(col, row) - 0.5) * 2.0;
                let quad = rng.gauss();
                let mut zn = z * (1.0 + m.warp * warp + spoil * m.rel * (0.6 * white + 0.8 * patch))
                    + spoil * m.quad * z * z * quad;
                let outlier = rng.unit() < m.outliers * if bad { 5.0 } else { 1.0 };
                let g = Vector3::new(rng.gauss(), rng.gauss(), rng.gauss());
                if outlier {
                    zn = z * (0.3 + 1.5 * rng.unit());
                    nv = g;
                } else if sigma_n > 0.0 {
                    nv += g * (sigma_n * spoil.sqrt());
                }
                if !(zn > 0.0) || nv.norm() < 1e-9 {
                    continue;
                }
                let mut nv = nv.normalize();
                if nv.dot(&ray) > 0.0 {
                    nv = -nv;
                }
                d_out[col] = (zn * inv_scale) as f32;
                nx[col] = nv.x as f32;
                ny[col] = nv.y as f32;
                nz[col] = nv.z as f32;
            }
        });
    (depth, normal)
}

/// A pose with noise. `drift` is the frame's world drift W (rotation vector, translation in
/// metres): the model sees the world moved by W, so the pose becomes `pose ∘ W⁻¹` (points seen
/// around this frame move with it and stay consistent, as after bundle adjustment); on top
/// comes a small independent jitter.
pub fn perturb_pose(
    pose: &Pose,
    m: &NoiseModel,
    seed: u64,
    frame: usize,
    drift: &(Vector3<f64>, Vector3<f64>),
) -> Pose {
    let key = stream(seed, 0x9053, frame as u64);
    let g = |i: i64| gauss3(key, i, 0, 0);
    let w_rot = UnitQuaternion::from_scaled_axis(drift.0);
    let w_inv = Pose { rotation: w_rot.inverse(), translation: -(w_rot.inverse() * drift.1) };
    let drifted = pose.compose(&w_inv);
    let rot = Vector3::new(g(0), g(1), g(2)) * m.rot_deg.to_radians();
    let tr = Vector3::new(g(3), g(4), g(5)) * m.trans_m;
    Pose { rotation: UnitQuaternion::from_scaled_axis(rot) * drifted.rotation, translation: drifted.translation + tr }
}

/// Smooth world drift per frame: a random walk of its rate of change (zero without drift).
pub fn drift(m: &NoiseModel, seed: u64, frames: usize) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    let mut out = Vec::with_capacity(frames);
    let (mut r, mut t) = (Vector3::zeros(), Vector3::zeros());
    let (mut vr, mut vt) = (Vector3::zeros(), Vector3::zeros());
    for f in 0..frames {
        out.push((r, t));
        let key = stream(seed, 0xd71f, f as u64);
        let g = |i: i64| gauss3(key, i, 0, 0);
        vr = vr * 0.9 + Vector3::new(g(0), g(1), g(2)) * m.drift_deg.to_radians();
        vt = vt * 0.9 + Vector3::new(g(3), g(4), g(5)) * m.drift_m;
        r += vr;
        t += vt;
    }
    out
}
