//! Plane proposals on one depth map, for labelling: grow a plane from a clicked pixel, propose the
//! dominant planes of a frame, and turn a mask into LabelMe polygons.
//!
//! Growth is over pixels with depth; a step may jump over up to `max_gap` pixels without depth
//! (sparse LiDAR has scan-line gaps, MVS maps have holes), and such gaps enclosed by the plane are
//! filled in the returned mask. A pixel joins a plane when its back-projected point is within the
//! depth-scaled distance of the plane and its normal agrees.
use crate::fit::{camera_for_map, normals_from_depth};
use crate::labels::raster::Mask;
use crate::plane::Plane;
use crate::ransac::{ransac_plane, PointMoments, RansacParams, Tolerance};
use nalgebra::{Vector2, Vector3};
use planeforge_colmap::{Camera, DepthMap, NormalMap};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

pub mod refine;

/// Settings of plane growing and proposals (`[detect]`).
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default)]
pub struct DetectSettings {
    /// Metres per model unit of the depth map. Default 1.
    pub scale: f64,
    /// Distance threshold relative to depth. Default 0.01.
    pub threshold_rel: f64,
    /// Absolute part of the distance threshold, metres. Default 0.02.
    pub threshold_abs_m: f64,
    /// Minimum |cos| between a pixel's normal and the plane. Default 0.9.
    pub normal_cos_min: f64,
    /// Half-size of the window around the seed pixel that gives the first plane. Default 4.
    pub seed_radius: usize,
    /// Pixels without depth a growth step may jump over. Default 3.
    pub max_gap: usize,
    /// Smallest plane returned, pixels with depth. Default 200.
    pub min_pixels: usize,
    /// Pixels farther than this (metres) are ignored. Default 100.
    pub max_depth_m: f64,
    /// Grow → refit rounds. Default 3.
    pub refits: usize,
    pub ransac_iterations: usize,
    pub seed: u64,
}

impl Default for DetectSettings {
    fn default() -> Self {
        DetectSettings {
            scale: 1.0,
            threshold_rel: 0.01,
            threshold_abs_m: 0.02,
            normal_cos_min: 0.9,
            seed_radius: 4,
            max_gap: 3,
            min_pixels: 200,
            max_depth_m: 100.0,
            refits: 3,
            ransac_iterations: 500,
            seed: 0,
        }
    }
}

/// The back-projected depth map: camera-frame points (NaN where there is no usable depth),
/// normals and per-pixel tolerances.
struct Cloud {
    w: usize,
    h: usize,
    points: Vec<[f32; 3]>,
    normals: Vec<[f32; 3]>,
    tol: Vec<f32>,
}

impl Cloud {
    fn new(depth: &DepthMap, normals: Option<&NormalMap>, camera: &Camera, s: &DetectSettings) -> Cloud {
        let (w, h) = (depth.width(), depth.height());
        if depth.0.data.len() < w * h {
            // A malformed map: no usable depth anywhere.
            let n = w * h;
            return Cloud { w, h, points: vec![[f32::NAN; 3]; n], normals: vec![[0.0; 3]; n], tol: vec![0.0; n] };
        }
        let cam = camera_for_map(camera, w, h);
        let scale = if s.scale > 0.0 && s.scale.is_finite() { s.scale } else { 1.0 };
        let max_depth = s.max_depth_m / scale;
        let mut points = vec![[f32::NAN; 3]; w * h];
        let mut tol = vec![0f32; w * h];
        for r in 0..h {
            for c in 0..w {
                let z = depth.depth(r, c) as f64;
                if !(z > 0.0 && z.is_finite() && z <= max_depth) {
                    continue;
                }
                let Ok(ray) = cam.unproject(&Vector2::new(c as f64 + 0.5, r as f64 + 0.5)) else { continue };
                let p = ray * z;
                points[r * w + c] = [p.x as f32, p.y as f32, p.z as f32];
                tol[r * w + c] = (s.threshold_rel * z + s.threshold_abs_m / scale) as f32;
            }
        }
        let estimated;
        let nm = match normals
            .filter(|n| n.width() == w && n.height() == h && n.0.channels == 3 && n.0.data.len() == 3 * w * h)
        {
            Some(n) => n,
            None => {
                estimated = normals_from_depth(depth, &cam);
                &estimated
            }
        };
        let normals = (0..w * h).map(|i| nm.normal(i / w, i % w)).collect();
        Cloud { w, h, points, normals, tol }
    }

    #[inline]
    fn valid(&self, i: usize) -> bool {
        !self.points[i][0].is_nan()
    }

    fn point(&self, i: usize) -> Vector3<f64> {
        let p = self.points[i];
        Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
    }

    /// On the plane: within tolerance, normal agreeing (unknown normals pass).
    #[inline]
    fn fits(&self, i: usize, plane: &Plane, cos_min: f64) -> bool {
        if !self.valid(i) {
            return false;
        }
        let dist = plane.n.dot(&self.point(i)) + plane.d;
        if !(dist.abs() <= self.tol[i] as f64) {
            return false;
        }
        let n = self.normals[i];
        let nn = Vector3::new(n[0] as f64, n[1] as f64, n[2] as f64);
        let norm = nn.norm();
        !(norm > 1e-6) || (plane.n.dot(&nn) / norm).abs() >= cos_min
    }

    /// The pixels reachable from `i` in one growth step: in each of the 4 directions, the first
    /// pixel with depth within `max_gap + 1` pixels.
    fn steps(&self, i: usize, max_gap: usize, out: &mut Vec<usize>) {
        out.clear();
        let (r, c) = ((i / self.w) as isize, (i % self.w) as isize);
        for (dr, dc) in [(0isize, 1isize), (0, -1), (1, 0), (-1, 0)] {
            for k in 1..=(max_gap as isize + 1) {
                let (rr, cc) = (r + dr * k, c + dc * k);
                if rr < 0 || cc < 0 || rr >= self.h as isize || cc >= self.w as isize {
                    break;
                }
                let j = rr as usize * self.w + cc as usize;
                if self.valid(j) {
                    out.push(j);
                    break;
                }
            }
        }
    }
}

/// Pixels of `plane` connected to `seeds` (and allowed by `available`), with the least-squares
/// plane of their points and their count.
fn grow(
    cloud: &Cloud,
    plane: &Plane,
    seeds: &[usize],
    available: Option<&[bool]>,
    s: &DetectSettings,
) -> (Vec<bool>, Option<Plane>, usize) {
    let n = cloud.w * cloud.h;
    let mut inside = vec![false; n];
    let mut queue = VecDeque::new();
    let ok = |i: usize| available.is_none_or(|a| a[i]) && cloud.fits(i, plane, s.normal_cos_min);
    for &i in seeds {
        if !inside[i] && ok(i) {
            inside[i] = true;
            queue.push_back(i);
        }
    }
    let centre = seeds.first().map(|&i| cloud.point(i)).filter(|p| p.iter().all(|v| v.is_finite()));
    let centre = centre.unwrap_or_else(Vector3::zeros);
    let mut m = PointMoments::default();
    let mut count = 0usize;
    let mut next = Vec::with_capacity(4);
    while let Some(i) = queue.pop_front() {
        m.add(&(cloud.point(i) - centre));
        count += 1;
        cloud.steps(i, s.max_gap, &mut next);
        for &j in &next {
            if !inside[j] && ok(j) {
                inside[j] = true;
                queue.push_back(j);
            }
        }
    }
    // Moments were accumulated around `centre`: n·(p − c) + d_c = 0 → d = d_c − n·c.
    let plane = m.plane().and_then(|p| Plane::new(p.n.into_inner(), p.d - p.n.dot(&centre))).map(|p| p.facing_origin());
    (inside, plane, count)
}

/// Pixels without depth enclosed by the plane along a row or a column within `max_gap`.
fn fill_gaps(cloud: &Cloud, inside: &[bool], max_gap: usize) -> Mask {
    let (w, h) = (cloud.w, cloud.h);
    let mut mask = Mask { width: w, height: h, data: inside.to_vec() };
    // Walking from a pixel without depth, the first pixel with depth within reach is the plane's.
    let hit = |r: isize, c: isize, dr: isize, dc: isize| {
        for k in 1..=max_gap as isize + 1 {
            let (rr, cc) = (r + dr * k, c + dc * k);
            if rr < 0 || cc < 0 || rr >= h as isize || cc >= w as isize {
                return false;
            }
            let j = rr as usize * w + cc as usize;
            if inside[j] {
                return true;
            }
            if cloud.valid(j) {
                return false;
            }
        }
        false
    };
    for r in 0..h {
        for c in 0..w {
            let i = r * w + c;
            if inside[i] || cloud.valid(i) {
                continue;
            }
            let (ri, ci) = (r as isize, c as isize);
            if (hit(ri, ci, 0, 1) && hit(ri, ci, 0, -1)) || (hit(ri, ci, 1, 0) && hit(ri, ci, -1, 0)) {
                mask.data[i] = true;
            }
        }
    }
    mask
}

/// Grows a plane from `seed` = (col, row) at the depth map's resolution: the plane of the pixels
/// with depth around the seed (RANSAC's from their depth, or their normals' where more of them lie
/// on that), grown over connected pixels that lie on it, refitted by
/// least squares and regrown (`refits` times). None when the seed has too little depth around it,
/// the window is not planar at the seed, or the plane has fewer than `min_pixels` pixels.
pub fn grow_from_seed(
    depth: &DepthMap,
    normals: Option<&NormalMap>,
    camera: &Camera,
    seed: (usize, usize),
    settings: &DetectSettings,
) -> Option<(Plane, Mask)> {
    let (col, row) = seed;
    if col >= depth.width() || row >= depth.height() {
        return None;
    }
    let cloud = Cloud::new(depth, normals, camera, settings);
    grow_in(&cloud, seed, None, settings)
}

fn grow_in(
    cloud: &Cloud,
    seed: (usize, usize),
    available: Option<&[bool]>,
    s: &DetectSettings,
) -> Option<(Plane, Mask)> {
    let (col, row) = seed;
    let w = cloud.w;
    // Window around the seed, widened until it holds enough points.
    let mut radius = s.seed_radius.max(1);
    let (idx, pts) = loop {
        let mut idx = Vec::new();
        for r in row.saturating_sub(radius)..(row + radius + 1).min(cloud.h) {
            for c in col.saturating_sub(radius)..(col + radius + 1).min(w) {
                let i = r * w + c;
                if cloud.valid(i) && available.is_none_or(|a| a[i]) {
                    idx.push(i);
                }
            }
        }
        if idx.len() >= 12 || radius >= 4 * s.seed_radius.max(1) {
            let pts: Vec<_> = idx.iter().map(|&i| cloud.point(i)).collect();
            break (idx, pts);
        }
        radius *= 2;
    };
    if pts.len() < 3 {
        return None;
    }
    let tol: Vec<f64> = idx.iter().map(|&i| cloud.tol[i] as f64).collect();
    let params = RansacParams {
        max_iterations: s.ransac_iterations,
        normal_cos_min: s.normal_cos_min,
        seed: s.seed,
        ..RansacParams::default()
    };
    // Far away a window's depth is too noisy to give its plane's tilt (at 35 m a 9-pixel window
    // spans well under a metre, with depth noise of tens of centimetres), while the map's normals
    // still do: the normals' hypothesis competes with RANSAC's (fitted to depth alone) on the
    // window's pixels that lie on it, normals agreeing, as growth will require.
    let on = |p: &Plane| idx.iter().copied().filter(|&i| cloud.fits(i, p, s.normal_cos_min)).collect::<Vec<_>>();
    let from_ransac = ransac_plane(&pts, Tolerance::PerPoint(&tol), None, &params).map(|r| {
        let inliers = on(&r.plane);
        (r.plane, inliers)
    });
    let from_normals = normal_hypothesis(cloud, &idx).map(|p| {
        let inliers = on(&p);
        (p, inliers)
    });
    let (mut plane, mut seeds) = match (from_ransac, from_normals) {
        (Some(a), Some(b)) if b.1.len() > a.1.len() => b,
        (Some(a), _) => a,
        (None, b) => b?,
    };
    if seeds.len() < 3 {
        return None;
    }
    // Seeds: the window's inliers nearest the clicked pixel first.
    let d2 = |i: usize| {
        let (r, c) = (i / w, i % w);
        (r as isize - row as isize).pow(2) + (c as isize - col as isize).pow(2)
    };
    seeds.sort_by_key(|&i| d2(i));
    for _ in 0..s.refits {
        match grow(cloud, &plane, &seeds, available, s).1 {
            Some(p) => plane = p,
            None => break,
        }
    }
    // The mask is that of the final plane.
    let (inside, _, count) = grow(cloud, &plane, &seeds, available, s);
    if count < s.min_pixels.max(3) {
        return None;
    }
    Some((plane, fill_gaps(cloud, &inside, s.max_gap)))
}

/// The plane of the window's pixels `idx` that their normals give: the mean normal (each turned
/// to face the camera) through the median offset of their points. None when none of them has a
/// normal.
fn normal_hypothesis(cloud: &Cloud, idx: &[usize]) -> Option<Plane> {
    let mut sum = Vector3::zeros();
    for &i in idx {
        let n = cloud.normals[i];
        let n = Vector3::new(n[0] as f64, n[1] as f64, n[2] as f64);
        let len = n.norm();
        if !(len > 1e-6) {
            continue;
        }
        let n = n / len;
        sum += if n.dot(&cloud.point(i)) > 0.0 { -n } else { n };
    }
    let n = sum.try_normalize(1e-9)?;
    let mut offsets: Vec<f64> = idx.iter().map(|&i| -n.dot(&cloud.point(i))).filter(|d| d.is_finite()).collect();
    if offsets.is_empty() {
        return None;
    }
    let mid = offsets.len() / 2;
    let (_, d, _) = offsets.select_nth_unstable_by(mid, f64::total_cmp);
    Plane::new(n, *d)
}

/// What [`grow_prompted`] made of a click and its extra clicks.
#[derive(Clone, Debug)]
pub struct Grown {
    pub plane: Plane,
    pub mask: Mask,
    /// Per extra click: whether its pixel (or one with depth within 2 pixels) lies on the plane,
    /// so the plane was grown from it too.
    pub on_plane: Vec<bool>,
    /// Per extra click: whether its pixel has depth that is off the plane.
    pub off_plane: Vec<bool>,
}

/// [`grow_from_seed`], then the same plane (not refitted: a region stays on its plane) grown
/// from each of `extra` (col, row) and united with it; pixels of `taken` are never part of it.
pub fn grow_prompted(
    depth: &DepthMap,
    normals: Option<&NormalMap>,
    camera: &Camera,
    seed: (usize, usize),
    extra: &[(usize, usize)],
    taken: Option<&Mask>,
    settings: &DetectSettings,
) -> Option<Grown> {
    let (col, row) = seed;
    if col >= depth.width() || row >= depth.height() {
        return None;
    }
    let cloud = Cloud::new(depth, normals, camera, settings);
    let available = taken
        .filter(|t| t.width == cloud.w && t.height == cloud.h)
        .map(|t| t.data.iter().map(|&b| !b).collect::<Vec<bool>>());
    let (plane, mut mask) = grow_in(&cloud, seed, available.as_deref(), settings)?;
    let mut on_plane = Vec::with_capacity(extra.len());
    let mut off_plane = Vec::with_capacity(extra.len());
    for &(c, r) in extra {
        let near = |radius: isize| {
            let mut best: Option<(isize, usize)> = None;
            for dr in -radius..=radius {
                for dc in -radius..=radius {
                    let (rr, cc) = (r as isize + dr, c as isize + dc);
                    if rr < 0 || cc < 0 || rr >= cloud.h as isize || cc >= cloud.w as isize {
                        continue;
                    }
                    let j = rr as usize * cloud.w + cc as usize;
                    let free = available.as_ref().is_none_or(|a| a[j]);
                    if free && cloud.fits(j, &plane, settings.normal_cos_min) {
                        let d = dr * dr + dc * dc;
                        if best.is_none_or(|(b, _)| d < b) {
                            best = Some((d, j));
                        }
                    }
                }
            }
            best.map(|b| b.1)
        };
        let inside_map = c < cloud.w && r < cloud.h;
        let i = if inside_map { r * cloud.w + c } else { usize::MAX };
        let off = inside_map && cloud.valid(i) && !cloud.fits(i, &plane, settings.normal_cos_min);
        let start = if !inside_map || off { None } else { near(2) };
        off_plane.push(off);
        on_plane.push(start.is_some());
        if let Some(j) = start {
            let (more, _, _) = grow(&cloud, &plane, &[j], available.as_deref(), settings);
            let more = fill_gaps(&cloud, &more, settings.max_gap);
            for (m, x) in mask.data.iter_mut().zip(&more.data) {
                *m |= *x;
            }
        }
    }
    Some(Grown { plane, mask, on_plane, off_plane })
}

/// Proposes up to `max_planes` dominant planes, largest first: sequential RANSAC over the pixels
/// not yet taken (hypotheses scored on a sample of them), each plane then grown from its inliers'
/// largest connected part and refitted; its pixels are removed before the next one. Stops when a
/// plane would have fewer than `min_pixels` pixels.
pub fn propose_planes(
    depth: &DepthMap,
    normals: Option<&NormalMap>,
    camera: &Camera,
    max_planes: usize,
    settings: &DetectSettings,
) -> Vec<(Plane, Mask)> {
    propose_planes_excluding(depth, normals, camera, max_planes, None, settings)
}

/// [`propose_planes`] over the pixels not in `taken` (labelled already): no proposal covers one.
pub fn propose_planes_excluding(
    depth: &DepthMap,
    normals: Option<&NormalMap>,
    camera: &Camera,
    max_planes: usize,
    taken: Option<&Mask>,
    settings: &DetectSettings,
) -> Vec<(Plane, Mask)> {
    let cloud = Cloud::new(depth, normals, camera, settings);
    let n = cloud.w * cloud.h;
    let taken = taken.filter(|t| t.width == cloud.w && t.height == cloud.h && t.data.len() == n);
    let mut available: Vec<bool> = (0..n).map(|i| cloud.valid(i) && taken.is_none_or(|t| !t.data[i])).collect();
    let mut out = Vec::new();
    let mut rng = Pcg64::seed_from_u64(settings.seed);
    let mut failures = 0;
    while out.len() < max_planes && failures < 3 {
        let free: Vec<usize> = (0..n).filter(|&i| available[i]).collect();
        if free.len() < settings.min_pixels.max(3) {
            break;
        }
        // A bounded sample keeps each round's RANSAC cheap on large maps.
        let take = free.len().min(50_000);
        let sample: Vec<usize> = if take == free.len() {
            free.clone()
        } else {
            (0..take).map(|_| free[rng.random_range(0..free.len())]).collect()
        };
        let pts: Vec<_> = sample.iter().map(|&i| cloud.point(i)).collect();
        let tol: Vec<f64> = sample.iter().map(|&i| cloud.tol[i] as f64).collect();
        let nrm: Vec<_> = sample
            .iter()
            .map(|&i| {
                let v = cloud.normals[i];
                Vector3::new(v[0] as f64, v[1] as f64, v[2] as f64)
            })
            .collect();
        let params = RansacParams {
            max_iterations: settings.ransac_iterations,
            normal_cos_min: settings.normal_cos_min,
            seed: rng.random(),
            ..RansacParams::default()
        };
        let Some(res) = ransac_plane(&pts, Tolerance::PerPoint(&tol), Some(&nrm), &params) else { break };
        // Largest connected set of this plane's pixels among the free ones.
        let on: Vec<bool> =
            (0..n).map(|i| available[i] && cloud.fits(i, &res.plane, settings.normal_cos_min)).collect();
        let Some(seeds) = largest_component(&cloud, &on, settings.max_gap) else { break };
        let mut plane = res.plane;
        for _ in 0..settings.refits {
            match grow(&cloud, &plane, &seeds, Some(&available), settings).1 {
                Some(p) => plane = p,
                None => break,
            }
        }
        let (region, _, count) = grow(&cloud, &plane, &seeds, Some(&available), settings);
        if count < settings.min_pixels.max(3) {
            // Take the component away anyway so the next round looks elsewhere.
            seeds.iter().for_each(|&i| available[i] = false);
            failures += 1;
            continue;
        }
        for i in 0..n {
            if region[i] {
                available[i] = false;
            }
        }
        let mut mask = fill_gaps(&cloud, &region, settings.max_gap);
        if let Some(t) = taken {
            for (m, &x) in mask.data.iter_mut().zip(&t.data) {
                *m &= !x;
            }
        }
        out.push((plane, mask));
    }
    out
}

/// How well the pixels of `mask` (with depth) lie on `plane`: the median of their distance to it
/// over their tolerance (`threshold_rel`·depth + `threshold_abs_m`), from at most 4000 of them
/// spread over the mask; None without such pixels. At most 1 means the plane is theirs.
pub fn plane_agreement(
    depth: &DepthMap,
    camera: &Camera,
    mask: &Mask,
    plane: &Plane,
    settings: &DetectSettings,
) -> Option<f64> {
    let (w, h) = (depth.width(), depth.height());
    if mask.width != w || mask.height != h || depth.0.data.len() < w * h {
        return None;
    }
    let cam = camera_for_map(camera, w, h);
    let scale = if settings.scale > 0.0 && settings.scale.is_finite() { settings.scale } else { 1.0 };
    let max_depth = settings.max_depth_m / scale;
    let on: Vec<usize> = (0..w * h)
        .filter(|&i| mask.data[i])
        .filter(|&i| {
            let z = depth.depth(i / w, i % w) as f64;
            z > 0.0 && z.is_finite() && z <= max_depth
        })
        .collect();
    let step = on.len().div_ceil(4000).max(1);
    let mut ratios: Vec<f64> = on
        .iter()
        .step_by(step)
        .filter_map(|&i| {
            let z = depth.depth(i / w, i % w) as f64;
            let ray = cam.unproject(&Vector2::new((i % w) as f64 + 0.5, (i / w) as f64 + 0.5)).ok()?;
            let tol = settings.threshold_rel * z + settings.threshold_abs_m / scale;
            Some((plane.n.dot(&(ray * z)) + plane.d).abs() / tol)
        })
        .collect();
    if ratios.is_empty() {
        return None;
    }
    let mid = ratios.len() / 2;
    ratios.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    Some(ratios[mid])
}

/// Pixels of the largest connected set of `on` (growth steps as in [`grow`]).
fn largest_component(cloud: &Cloud, on: &[bool], max_gap: usize) -> Option<Vec<usize>> {
    let n = on.len();
    let mut seen = vec![false; n];
    let mut best: Vec<usize> = Vec::new();
    let mut next = Vec::with_capacity(4);
    for start in 0..n {
        if !on[start] || seen[start] {
            continue;
        }
        let mut comp = vec![start];
        seen[start] = true;
        let mut k = 0;
        while k < comp.len() {
            let i = comp[k];
            k += 1;
            cloud.steps(i, max_gap, &mut next);
            for &j in &next {
                if on[j] && !seen[j] {
                    seen[j] = true;
                    comp.push(j);
                }
            }
        }
        if comp.len() > best.len() {
            best = comp;
        }
    }
    (!best.is_empty()).then_some(best)
}

/// Outer boundaries of the mask's 4-connected regions as polygons in pixel coordinates (vertices
/// on pixel corners), simplified to within 0.75 px, ready for a LabelMe file. Holes inside a
/// region are not returned. Re-rasterised with the pixel-centre rule, an unsimplified boundary
/// gives back exactly its region (with holes filled).
pub fn mask_to_polygons(mask: &Mask) -> Vec<Vec<[f64; 2]>> {
    mask_to_polygons_with(mask, 0.75)
}

/// [`mask_to_polygons`] with a chosen simplification tolerance (pixels; 0 keeps every corner).
pub fn mask_to_polygons_with(mask: &Mask, tolerance_px: f64) -> Vec<Vec<[f64; 2]>> {
    let (w, h) = (mask.width, mask.height);
    if mask.data.len() != w * h {
        return Vec::new();
    }
    let mut label = vec![0u32; w * h];
    let mut next = 0u32;
    let mut out = Vec::new();
    for start in 0..w * h {
        if !mask.data[start] || label[start] != 0 {
            continue;
        }
        next += 1;
        // Flood the component (4-connected).
        let mut stack = vec![start];
        label[start] = next;
        while let Some(i) = stack.pop() {
            let (r, c) = (i / w, i % w);
            let mut push = |j: usize| {
                if mask.data[j] && label[j] == 0 {
                    label[j] = next;
                    stack.push(j);
                }
            };
            if c + 1 < w {
                push(i + 1);
            }
            if c > 0 {
                push(i - 1);
            }
            if r + 1 < h {
                push(i + w);
            }
            if r > 0 {
                push(i - w);
            }
        }
        // `start` is the component's first pixel in row-major order: its top edge is on the
        // outer boundary.
        let ring = trace(&label, w, h, next, (start % w) as i64, (start / w) as i64);
        out.push(simplify_closed(&ring, tolerance_px));
    }
    out
}

/// Walks the boundary along pixel edges with the region on the right (clockwise on screen),
/// turning right before going straight, so diagonal neighbours are not joined (4-connectivity).
fn trace(label: &[u32], w: usize, h: usize, id: u32, x0: i64, y0: i64) -> Vec<[f64; 2]> {
    let inside = |x: i64, y: i64| {
        x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h && label[y as usize * w + x as usize] == id
    };
    let (mut x, mut y) = (x0, y0);
    let (mut dx, mut dy) = (1i64, 0i64);
    let mut ring = vec![[x0 as f64, y0 as f64]];
    let limit = 4 * (w + 1) * (h + 1) + 8;
    for _ in 0..limit {
        // Pixels ahead of vertex (x, y): ahead-right and ahead-left of the heading.
        let (rx, ry) = (-dy, dx);
        let (lx, ly) = (dy, -dx);
        let px = |sx: i64, sy: i64| {
            // Pixel whose centre is vertex + ½·heading + ½·side.
            let cx2 = 2 * x + dx + sx; // twice the centre's x
            let cy2 = 2 * y + dy + sy;
            inside(cx2.div_euclid(2), cy2.div_euclid(2))
        };
        let (fr, fl) = (px(rx, ry), px(lx, ly));
        let (ndx, ndy) = if !fr {
            (rx, ry)
        } else if fl {
            (lx, ly)
        } else {
            (dx, dy)
        };
        if (ndx, ndy) != (dx, dy) {
            ring.push([x as f64, y as f64]);
        }
        dx = ndx;
        dy = ndy;
        x += dx;
        y += dy;
        // The start (top-left corner of the region's first pixel) is on the boundary once.
        if x == x0 && y == y0 {
            break;
        }
    }
    // Corners only: drop the duplicate start and points where the heading did not change.
    ring.dedup();
    if ring.len() > 1 && ring.first() == ring.last() {
        ring.pop();
    }
    remove_collinear(ring)
}

fn remove_collinear(ring: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    let n = ring.len();
    if n < 4 {
        return ring;
    }
    (0..n)
        .filter(|&i| {
            let (a, b, c) = (ring[(i + n - 1) % n], ring[i], ring[(i + 1) % n]);
            ((b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])).abs() > 1e-12
        })
        .map(|i| ring[i])
        .collect()
}

/// Douglas–Peucker on a closed ring: split at the vertex farthest from the first one.
fn simplify_closed(ring: &[[f64; 2]], tol: f64) -> Vec<[f64; 2]> {
    if tol <= 0.0 || ring.len() <= 4 {
        return ring.to_vec();
    }
    let d2 = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
    let far = (0..ring.len()).max_by(|&i, &j| d2(ring[i], ring[0]).total_cmp(&d2(ring[j], ring[0]))).unwrap_or(0);
    let mut chain1: Vec<[f64; 2]> = ring[..=far].to_vec();
    let mut chain2: Vec<[f64; 2]> = ring[far..].to_vec();
    chain2.push(ring[0]);
    chain1 = dp(&chain1, tol);
    chain2 = dp(&chain2, tol);
    chain1.pop();
    chain2.pop();
    chain1.extend(chain2);
    if chain1.len() < 3 {
        return ring.to_vec();
    }
    chain1
}

fn dp(pts: &[[f64; 2]], tol: f64) -> Vec<[f64; 2]> {
    if pts.len() <= 2 {
        return pts.to_vec();
    }
    let (a, b) = (pts[0], pts[pts.len() - 1]);
    let (vx, vy) = (b[0] - a[0], b[1] - a[1]);
    let len = (vx * vx + vy * vy).sqrt();
    let dist = |p: [f64; 2]| {
        if len == 0.0 {
            ((p[0] - a[0]).powi(2) + (p[1] - a[1]).powi(2)).sqrt()
        } else {
            ((p[0] - a[0]) * vy - (p[1] - a[1]) * vx).abs() / len
        }
    };
    let (k, dmax) =
        (1..pts.len() - 1).map(|i| (i, dist(pts[i]))).fold((0, -1.0), |acc, x| if x.1 > acc.1 { x } else { acc });
    if dmax <= tol {
        return vec![a, b];
    }
    let mut left = dp(&pts[..=k], tol);
    let right = dp(&pts[k..], tol);
    left.pop();
    left.extend(right);
    left
}
