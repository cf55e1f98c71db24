//! Fitting a labelled region's plane: back-project the region's depth, drop far pixels, RANSAC with
//! depth-scaled thresholds and normal agreement, least-squares refit; the 60 % rule.
//!
//! Pixel convention: a pixel (c, r) of a map is back-projected through its centre
//! (c + `pixel_offset`, r + `pixel_offset`) with `pixel_offset` = 0.5 by default, the project's
//! (and COLMAP's sparse model's) convention, so the synthetic ground truth and the sparse model
//! agree. COLMAP's own MVS fusion uses integer coordinates (offset 0, spec colmap.md §3.1); set
//! `pixel_offset = 0` to reproduce fused.ply exactly. The difference is a rotation of the rays by
//! 0.5/f rad (0.25 mrad at f = 2000 px), far below depth noise.
use crate::labels::raster::Mask;
use crate::plane::Plane;
use crate::ransac::{ransac_plane, RansacParams, Tolerance};
use crate::settings::InvalidKey;
use nalgebra::{Vector2, Vector3};
use planeforge_colmap::{Camera, CameraModel, DenseMap, DepthMap, NormalMap, Pose};
use serde::{Deserialize, Serialize};

/// Largest accepted `ransac_iterations`: beyond this a fit takes minutes and gains nothing.
pub const MAX_RANSAC_ITERATIONS: usize = 10_000_000;

/// Fitting settings (`[fit]` in planeforge.toml).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FitSettings {
    /// Pixels farther than this (metres) are removed from a plane. Default 50.
    pub max_depth_m: f64,
    /// A plane keeping less than this fraction of its labelled area is dropped. Default 0.6.
    pub min_kept_fraction: f64,
    /// Inlier threshold relative to depth (distance ≤ rel·depth + abs). Default 0.01.
    pub threshold_rel: f64,
    /// Absolute part of the inlier threshold, metres. Default 0.02.
    pub threshold_abs_m: f64,
    /// RANSAC iterations per plane. Default 1000.
    pub ransac_iterations: usize,
    /// Seed of the random generator (same seed, same planes). Default 0.
    pub seed: u64,
    /// Minimum |cos| between a pixel's normal and the plane for the pixel to be an inlier.
    /// Default 0.85 (≈ 32°: normals from MVS or from sparse LiDAR depth are noisy).
    pub normal_cos_min: f64,
    /// Sub-pixel position that is back-projected: 0.5 = pixel centre (default), 0 = COLMAP MVS.
    pub pixel_offset: f64,
    /// Without a normal map, estimate normals from the depth around each pixel. Default true.
    pub estimate_normals: bool,
    /// Count labelled pixels without depth as removed for the kept-fraction rule. Default false:
    /// only the pixels beyond `max_depth_m` are removed (the dissertation's rule), so sparse depth
    /// (LiDAR, MVS holes) does not by itself drop a plane.
    pub missing_depth_counts_as_removed: bool,
    /// Fewer kept pixels than this → `FitFailure::NoDepth`. Default 10.
    pub min_points: usize,
}

impl Default for FitSettings {
    fn default() -> Self {
        FitSettings {
            max_depth_m: 50.0,
            min_kept_fraction: 0.6,
            threshold_rel: 0.01,
            threshold_abs_m: 0.02,
            ransac_iterations: 1000,
            seed: 0,
            normal_cos_min: 0.85,
            pixel_offset: 0.5,
            estimate_normals: true,
            missing_depth_counts_as_removed: false,
            min_points: 10,
        }
    }
}

impl FitSettings {
    /// Rejects values that make fitting meaningless (NaN, negative, out of range), naming the key.
    pub fn validate(&self) -> Result<(), InvalidKey> {
        let bad = |key: &'static str, msg: String| Err(InvalidKey::new("fit", key, msg));
        if !(self.max_depth_m.is_finite() && self.max_depth_m > 0.0) {
            return bad("max_depth_m", format!("must be a positive number of metres, found {}", self.max_depth_m));
        }
        if !(0.0..=1.0).contains(&self.min_kept_fraction) {
            return bad("min_kept_fraction", format!("must be within [0, 1], found {}", self.min_kept_fraction));
        }
        for (key, v) in [("threshold_rel", self.threshold_rel), ("threshold_abs_m", self.threshold_abs_m)] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(key, format!("must be a finite number >= 0, found {v}"));
            }
        }
        if self.threshold_rel + self.threshold_abs_m <= 0.0 {
            return bad(
                "threshold_abs_m",
                "threshold_rel and threshold_abs_m are both 0: no point is an inlier".into(),
            );
        }
        if !(1..=MAX_RANSAC_ITERATIONS).contains(&self.ransac_iterations) {
            return bad(
                "ransac_iterations",
                format!("must be within 1..={MAX_RANSAC_ITERATIONS}, found {}", self.ransac_iterations),
            );
        }
        if !(0.0..=1.0).contains(&self.normal_cos_min) {
            return bad(
                "normal_cos_min",
                format!("is a cosine and must be within [0, 1], found {}", self.normal_cos_min),
            );
        }
        if !(0.0..=1.0).contains(&self.pixel_offset) {
            return bad(
                "pixel_offset",
                format!("must be within [0, 1] (0.5 = pixel centre), found {}", self.pixel_offset),
            );
        }
        if self.min_points < 3 {
            return bad(
                "min_points",
                format!("must be at least 3 (a plane needs three points), found {}", self.min_points),
            );
        }
        Ok(())
    }

    /// Inlier distance in model units for a point at z-depth `depth` (model units).
    #[inline]
    pub fn tolerance(&self, depth: f64, scale: f64) -> f64 {
        self.threshold_rel * depth + self.threshold_abs_m / scale
    }

    pub fn ransac_params(&self) -> RansacParams {
        RansacParams {
            max_iterations: self.ransac_iterations,
            normal_cos_min: self.normal_cos_min,
            seed: self.seed,
            ..RansacParams::default()
        }
    }
}

/// A fitted region, in the camera frame of the map it was fitted on (model units).
#[derive(Clone, Debug)]
pub struct RegionFit {
    pub plane_cam: Plane,
    pub inlier_ratio: f64,
    pub rms: f64,
    /// Labelled pixels, pixels with valid depth within max_depth, inliers.
    pub labelled: usize,
    pub kept: usize,
    pub inliers: usize,
    /// Labelled pixels with a valid depth (any distance).
    pub with_depth: usize,
    /// The fraction the kept-fraction rule was applied to.
    pub kept_fraction: f64,
    /// Inlier mask at map resolution.
    pub inlier_mask: Mask,
}

/// Why a region produced no plane.
#[derive(Clone, Debug, PartialEq)]
pub enum FitFailure {
    NoDepth,
    /// Kept fraction below `min_kept_fraction`.
    TooLittleKept(f64),
    Degenerate,
}

impl std::fmt::Display for FitFailure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            FitFailure::NoDepth => f.write_str("too few labelled pixels with valid depth"),
            FitFailure::TooLittleKept(k) => {
                write!(f, "only {:.0} % of the labelled area is within the depth limit", k * 100.0)
            }
            FitFailure::Degenerate => f.write_str("the region's points do not determine a plane"),
        }
    }
}

/// A region's back-projected points (camera frame, model units) with their inlier tolerances,
/// normals and pixel positions, plus the pixel counts of the kept-fraction rule.
#[derive(Clone, Debug, Default)]
pub struct RegionPoints {
    pub points: Vec<Vector3<f64>>,
    pub tolerances: Vec<f64>,
    /// Camera-frame normals (zero where unknown); empty when there are none.
    pub normals: Vec<Vector3<f64>>,
    /// (col, row) of each point.
    pub pixels: Vec<(u32, u32)>,
    pub labelled: usize,
    pub with_depth: usize,
    /// With valid depth but beyond `max_depth_m`.
    pub far: usize,
}

impl RegionPoints {
    /// The fraction of the labelled area that remains after the removals of the kept-fraction rule.
    pub fn kept_fraction(&self, settings: &FitSettings) -> f64 {
        if self.labelled == 0 {
            return 0.0;
        }
        let removed =
            if settings.missing_depth_counts_as_removed { self.labelled - self.points.len() } else { self.far };
        (self.labelled - removed) as f64 / self.labelled as f64
    }
}

/// The camera matching a map's resolution (dense maps may be smaller than the image).
pub fn camera_for_map(camera: &Camera, width: usize, height: usize) -> Camera {
    if camera.width == width as u64 && camera.height == height as u64 {
        camera.clone()
    } else {
        camera.scaled_to(width as u64, height as u64)
    }
}

/// Back-projects the labelled pixels with valid depth within `max_depth_m`. Mask pixels outside
/// the depth map count as labelled without depth. Normals come from `normals` when it has the
/// map's size, else (with `estimate_normals`) from the depth around each pixel.
pub fn region_points(
    mask: &Mask,
    depth: &DepthMap,
    normals: Option<&NormalMap>,
    camera: &Camera,
    scale: f64,
    settings: &FitSettings,
) -> RegionPoints {
    // A map whose buffer does not match its size is treated as having no depth.
    let (w, h) =
        if depth.0.data.len() >= depth.width() * depth.height() { (depth.width(), depth.height()) } else { (0, 0) };
    let cam = camera_for_map(camera, w, h);
    let normals =
        normals.filter(|n| n.width() == w && n.height() == h && n.0.channels == 3 && n.0.data.len() == 3 * w * h);
    let estimate = normals.is_none() && settings.estimate_normals;
    let mut out = RegionPoints { labelled: mask.count(), ..RegionPoints::default() };
    let scale = if scale > 0.0 && scale.is_finite() { scale } else { 1.0 };
    let max_depth = settings.max_depth_m / scale;
    let mut rays = RayCache::new(&cam, w, settings.pixel_offset);
    for row in 0..mask.height.min(h) {
        for col in 0..mask.width.min(w) {
            if !mask.get(row, col) {
                continue;
            }
            let z = depth.depth(row, col) as f64;
            if !(z > 0.0 && z.is_finite()) {
                continue;
            }
            out.with_depth += 1;
            if z > max_depth {
                out.far += 1;
                continue;
            }
            let Some(ray) = rays.get(row, col) else { continue };
            out.points.push(ray * z);
            out.tolerances.push(settings.tolerance(z, scale));
            out.pixels.push((col as u32, row as u32));
            if let Some(nm) = normals {
                let n = nm.normal(row, col);
                out.normals.push(Vector3::new(n[0] as f64, n[1] as f64, n[2] as f64));
            } else if estimate {
                let n = normal_at(depth, &mut rays, row, col).unwrap_or_else(Vector3::zeros);
                out.normals.push(n);
            }
        }
    }
    out
}

/// Fits the plane of `mask` (map resolution) on one frame's maps. `scale` is metres per model
/// unit, so metric settings apply to model-unit maps.
pub fn fit_region(
    mask: &Mask,
    depth: &DepthMap,
    normals: Option<&NormalMap>,
    camera: &Camera,
    scale: f64,
    settings: &FitSettings,
) -> Result<RegionFit, FitFailure> {
    let pts = region_points(mask, depth, normals, camera, scale, settings);
    if pts.with_depth == 0 {
        return Err(FitFailure::NoDepth);
    }
    let kept_fraction = pts.kept_fraction(settings);
    if kept_fraction < settings.min_kept_fraction {
        return Err(FitFailure::TooLittleKept(kept_fraction));
    }
    if pts.points.len() < settings.min_points.max(3) {
        return Err(FitFailure::NoDepth);
    }
    let normals = (!pts.normals.is_empty()).then_some(pts.normals.as_slice());
    let res = ransac_plane(&pts.points, Tolerance::PerPoint(&pts.tolerances), normals, &settings.ransac_params())
        .ok_or(FitFailure::Degenerate)?;
    let mut inlier_mask = Mask::new(depth.width(), depth.height());
    for &i in &res.inliers {
        let (c, r) = pts.pixels[i as usize];
        inlier_mask.set(r as usize, c as usize, true);
    }
    Ok(RegionFit {
        plane_cam: res.plane,
        inlier_ratio: res.inlier_ratio(pts.points.len()),
        rms: res.rms,
        labelled: pts.labelled,
        kept: pts.points.len(),
        inliers: res.inliers.len(),
        with_depth: pts.with_depth,
        kept_fraction,
        inlier_mask,
    })
}

/// One frame's view of a plane for [`fit_world_plane`]: its region points (camera frame) and pose.
pub struct FrameRegion<'a> {
    pub points: &'a RegionPoints,
    pub cam_from_world: &'a Pose,
}

/// A plane fitted over several frames that see it: every frame's region points are moved into the
/// world frame and fitted together (RANSAC with each point's own tolerance and normal, then
/// least squares on all inliers). Returns the world plane, the inlier ratio and the RMS (model
/// units). None with fewer than 3 points or no plane.
pub fn fit_world_plane(frames: &[FrameRegion<'_>], settings: &FitSettings) -> Option<(Plane, f64, f64)> {
    let total: usize = frames.iter().map(|f| f.points.points.len()).sum();
    let mut points = Vec::with_capacity(total);
    let mut tolerances = Vec::with_capacity(total);
    let with_normals = frames.iter().all(|f| f.points.normals.len() == f.points.points.len());
    let mut normals = Vec::with_capacity(if with_normals { total } else { 0 });
    for f in frames {
        let world_from_cam = f.cam_from_world.inverse();
        for (i, p) in f.points.points.iter().enumerate() {
            points.push(world_from_cam.rotation * p + world_from_cam.translation);
            tolerances.push(f.points.tolerances[i]);
            if with_normals {
                normals.push(world_from_cam.rotation * f.points.normals[i]);
            }
        }
    }
    let normals = with_normals.then_some(normals.as_slice());
    let res = ransac_plane(&points, Tolerance::PerPoint(&tolerances), normals, &settings.ransac_params())?;
    Some((res.plane, res.inlier_ratio(points.len()), res.rms))
}

/// Normals estimated from a depth map (camera frame, unit, facing the camera; zero where the depth
/// is invalid or the neighbourhood too sparse). At each pixel the farthest valid, depth-consistent
/// neighbour within 3 px is taken left, right, up and down (sparse LiDAR depth has holes and is
/// splatted in 2×2 blocks, so the nearest neighbour is often missing or the same sample); the
/// normal is the cross product of the horizontal and vertical differences of the back-projected
/// points (one-sided where one side is missing).
pub fn normals_from_depth(depth: &DepthMap, camera: &Camera) -> NormalMap {
    let (w, h) = (depth.width(), depth.height());
    if depth.0.data.len() < w * h {
        return NormalMap(DenseMap { width: w, height: h, channels: 3, data: vec![0.0; 3 * w * h] });
    }
    let cam = camera_for_map(camera, w, h);
    let mut rays = RayCache::new(&cam, w, 0.5);
    let plane = w * h;
    let mut data = vec![0f32; 3 * plane];
    for row in 0..h {
        for col in 0..w {
            if let Some(n) = normal_at(depth, &mut rays, row, col) {
                let i = row * w + col;
                data[i] = n.x as f32;
                data[plane + i] = n.y as f32;
                data[2 * plane + i] = n.z as f32;
            }
        }
    }
    NormalMap(DenseMap { width: w, height: h, channels: 3, data })
}

const NORMAL_RADIUS: usize = 3;

/// Depths are one surface when they differ by less than this fraction (per pixel of offset).
const NORMAL_DEPTH_JUMP: f64 = 0.05;

fn normal_at(depth: &DepthMap, rays: &mut RayCache<'_>, row: usize, col: usize) -> Option<Vector3<f64>> {
    let (w, h) = (depth.width(), depth.height());
    let z = depth.depth(row, col) as f64;
    if !(z > 0.0 && z.is_finite()) {
        return None;
    }
    let centre = rays.get(row, col)? * z;
    let side = |dr: isize, dc: isize, rays: &mut RayCache<'_>| -> Option<Vector3<f64>> {
        for k in (1..=NORMAL_RADIUS as isize).rev() {
            let (r, c) = (row as isize + dr * k, col as isize + dc * k);
            if r < 0 || c < 0 || r >= h as isize || c >= w as isize {
                continue;
            }
            let zn = depth.depth(r as usize, c as usize) as f64;
            if zn > 0.0 && zn.is_finite() && (zn - z).abs() <= NORMAL_DEPTH_JUMP * k as f64 * z {
                return rays.get(r as usize, c as usize).map(|ray| ray * zn);
            }
        }
        None
    };
    let right = side(0, 1, rays);
    let left = side(0, -1, rays);
    let down = side(1, 0, rays);
    let up = side(-1, 0, rays);
    let diff = |a: Option<Vector3<f64>>, b: Option<Vector3<f64>>| match (a, b) {
        (Some(a), Some(b)) => Some(a - b),
        (Some(a), None) => Some(a - centre),
        (None, Some(b)) => Some(centre - b),
        (None, None) => None,
    };
    let hx = diff(right, left)?;
    let vy = diff(down, up)?;
    let n = hx.cross(&vy);
    let norm = n.norm();
    if !(norm > 1e-12 * hx.norm() * vy.norm()) || !norm.is_finite() {
        return None;
    }
    let n = n / norm;
    // Towards the camera: n·X ≤ 0.
    Some(if n.dot(&centre) > 0.0 { -n } else { n })
}

/// Per-pixel rays of one map. Pinhole cameras get them in closed form; other models need an
/// iterative undistortion per pixel, so rows of rays are kept in a small ring: callers walk the
/// map row by row and look at most `NORMAL_RADIUS` rows up or down.
struct RayCache<'a> {
    camera: &'a Camera,
    width: usize,
    offset: f64,
    /// (fx, fy, cx, cy) for models without distortion.
    linear: Option<(f64, f64, f64, f64)>,
    ring: Vec<(usize, Vec<Option<Vector3<f64>>>)>,
}

impl<'a> RayCache<'a> {
    fn new(camera: &'a Camera, width: usize, offset: f64) -> RayCache<'a> {
        let linear = match camera.model {
            CameraModel::SimplePinhole | CameraModel::Pinhole => camera
                .focal_principal()
                .ok()
                .filter(|(fx, fy, cx, cy)| [fx, fy, cx, cy].iter().all(|v| v.is_finite()) && *fx != 0.0 && *fy != 0.0),
            _ => None,
        };
        RayCache { camera, width, offset, linear, ring: Vec::new() }
    }

    #[inline]
    fn get(&mut self, row: usize, col: usize) -> Option<Vector3<f64>> {
        if let Some((fx, fy, cx, cy)) = self.linear {
            return Some(Vector3::new((col as f64 + self.offset - cx) / fx, (row as f64 + self.offset - cy) / fy, 1.0));
        }
        let slots = 2 * NORMAL_RADIUS + 2;
        if self.ring.is_empty() {
            self.ring = (0..slots).map(|_| (usize::MAX, Vec::new())).collect();
        }
        let slot = row % slots;
        if self.ring[slot].0 != row {
            let (camera, offset) = (self.camera, self.offset);
            let rays = (0..self.width)
                .map(|c| {
                    camera
                        .unproject(&Vector2::new(c as f64 + offset, row as f64 + offset))
                        .ok()
                        .filter(|v| v.iter().all(|x| x.is_finite()))
                })
                .collect();
            self.ring[slot] = (row, rays);
        }
        self.ring[slot].1.get(col).copied().flatten()
    }
}
