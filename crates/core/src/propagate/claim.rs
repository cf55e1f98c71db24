//! The default method: every target pixel is claimed by the world plane it lies on.
//!
//! 1. Each candidate plane is moved into the target camera and its extent projected there (row
//!    spans of the pixels whose rays meet the plane inside the lifted key-frame polygons).
//! 2. Inside its spans a plane claims a pixel with depth when |depth − plane depth| ≤
//!    rel·depth + abs (the residual along the ray, so the test scales with depth noise) and the map
//!    normal agrees; among several planes the smaller residual wins (ties: nearer key frame, as the
//!    candidates come sorted by key distance). A pixel whose depth is nearer than the plane by more
//!    than the tolerance is an occluder and stays unclaimed. A pixel without depth takes the
//!    nearest plane whose extent covers it (the first surface along the ray).
//! 3. Growth: from the claimed pixels, planes spread over 4-connected unclaimed pixels that pass
//!    the same tests, up to `grow_m` metres outside the bounding box of their extent. This recovers
//!    what the key frames could not see (behind an occluder, past their image border). Growth does
//!    not enter what a key frame of the plane saw as another plane (unless the point lies behind
//!    that plane there) or cut out of this plane as a hole.
//! 4. Depth edges: MVS gives a band of background pixels next to an occluder the occluder's depth.
//!    That band is returned to the background plane, whether the occluder is another plane
//!    ([`FATTEN_PX`]) or something no plane claims (`fatten_px`, see [`reclaim_fattened`]).
//!
//! Coverage of a plane is its claimed pixels over its predicted visible area: the pixels where it
//! is the nearest extent along the ray and nothing seen in the depth map is in front of it.
use super::extent::{self, Span};
use super::moments::Moments;
use super::plane_map::{KeyEntry, PlaneMap, PlaneRecord};
use super::quality::Answer;
use super::rays::Rays;
use super::source::FrameMaps;
use super::PropagateSettings;
use crate::error::Result;
use crate::plane::Plane;
use nalgebra::Vector3;
use planeforge_colmap::{CameraModel, Pose};
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// A plane offered to a target frame.
#[derive(Clone)]
pub struct Candidate<'a> {
    /// Index in the plane map.
    pub index: usize,
    pub record: &'a PlaneRecord,
    /// Frame distance to the nearest key frame that offers it.
    pub key_distance: usize,
    /// The key frames that labelled it, with their metric poses: growth does not enter what they
    /// saw without labelling it as this plane.
    pub keys: Vec<(&'a KeyEntry, Pose)>,
}

/// The candidates of a plan: (plane index, key distance) pairs of `map`, with their key frames.
pub fn candidates<'a>(map: &'a PlaneMap, planes: &[(usize, usize)], poses: &[Pose]) -> Vec<Candidate<'a>> {
    planes
        .iter()
        .map(|&(i, d)| {
            let record = &map.planes[i];
            let keys = record.key_frames.iter().filter_map(|k| map.key(*k)).map(|e| (e, poses[e.frame])).collect();
            Candidate { index: i, record, key_distance: d, keys }
        })
        .collect()
}

/// The answer for one frame: `labels[i]` = 0 or 1 + the index of the claiming candidate.
#[derive(Clone, Debug)]
pub struct Claims {
    pub width: usize,
    pub height: usize,
    pub labels: Vec<u8>,
    /// Per candidate: pixels claimed inside the extent, by hole filling (subset), by growth, and the
    /// predicted visible area.
    pub inside: Vec<usize>,
    pub filled: Vec<usize>,
    pub grown: Vec<usize>,
    pub visible: Vec<usize>,
    /// Per candidate: the plane in the target camera frame.
    pub planes_cam: Vec<Plane>,
}

impl Claims {
    /// The frame's answer: every candidate with its camera-frame plane and its coverage (the share
    /// of its predicted visible area that it claimed inside its extent).
    pub fn answers(&self, cands: &[Candidate<'_>]) -> Vec<Answer> {
        cands
            .iter()
            .zip(&self.planes_cam)
            .enumerate()
            .map(|(k, (c, plane_cam))| Answer {
                plane_id: c.record.id,
                class: c.record.class.clone(),
                plane_cam: *plane_cam,
                plane_world: c.record.plane,
                coverage: (self.visible[k] > 0).then(|| (self.inside[k] as f64 / self.visible[k] as f64).min(1.0)),
            })
            .collect()
    }
}

/// Candidate planes in the target camera, with what the per-pixel tests need in f32.
struct Prepared<'a> {
    plane: Plane,
    n: [f32; 3],
    d: f32,
    spans: Vec<Span>,
    /// In-plane frame in the camera: origin and directions, and the growth bounds.
    o: Vector3<f64>,
    u: Vector3<f64>,
    v: Vector3<f64>,
    bounds: [f64; 4],
    views: Vec<KeyView<'a>>,
    /// The plane's id and aliases.
    ids: Vec<u32>,
}

/// A key frame of a candidate as seen from the target: target camera → key camera, and what the
/// key frame saw.
struct KeyView<'a> {
    key_from_target: Pose,
    entry: &'a KeyEntry,
    /// fx, fy, cx, cy of a pinhole key camera: growth asks every candidate pixel, and the general
    /// projection re-derives the intrinsics on each call.
    pinhole: Option<[f64; 4]>,
}

impl<'a> KeyView<'a> {
    fn new(key_from_target: Pose, entry: &'a KeyEntry) -> KeyView<'a> {
        let cam = &entry.camera;
        let p = &cam.params;
        let pinhole = match cam.model {
            CameraModel::Pinhole if p.len() == 4 => Some([p[0], p[1], p[2], p[3]]),
            CameraModel::SimplePinhole if p.len() == 3 => Some([p[0], p[0], p[1], p[2]]),
            _ => None,
        }
        .filter(|k| k[0].is_finite() && k[1].is_finite() && k[0] != 0.0 && k[1] != 0.0);
        KeyView { key_from_target, entry, pinhole }
    }

    /// Pixel of a key-camera point in front of the camera.
    #[inline]
    fn project(&self, y: &Vector3<f64>) -> Option<(f64, f64)> {
        match self.pinhole {
            Some([fx, fy, cx, cy]) => {
                if !(y.z >= f64::EPSILON && y.x.is_finite() && y.y.is_finite()) {
                    return None;
                }
                Some((fx * (y.x / y.z) + cx, fy * (y.y / y.z) + cy))
            }
            None => self.entry.camera.project(y).ok().map(|p| (p.x, p.y)),
        }
    }
}

impl KeyView<'_> {
    /// Whether the key frame saw the target-camera point `x` (in its image, not behind something
    /// nearer) and labelled it as a plane other than `ids`, or cut it out of this plane as a hole.
    fn saw_as_other(&self, x: &Vector3<f64>, ids: &[u32], settings: &PropagateSettings) -> bool {
        let y = self.key_from_target.rotation * x + self.key_from_target.translation;
        if !(y.z > 0.0) {
            return false;
        }
        let Some((px, py)) = self.project(&y) else { return false };
        let Some(b) = self.entry.seen.block_of(px, py) else { return false };
        let seen = &self.entry.seen;
        let (label, near, far) = (seen.label[b], seen.near[b] as f64, seen.far[b] as f64);
        let mut other = label != u32::MAX && !ids.contains(&label);
        if other {
            // Behind the other plane as the key frame saw it (a window's edge hidden by its facade,
            // the far part of a reveal): not seen. Two fitted planes are compared here, so the
            // margin is a fraction of the map-depth tolerance.
            if let Some(zq) = self.entry.plane_of.get(&label).and_then(|q| q.ray_depth(&(y / y.z))) {
                if y.z > zq + 0.25 * settings.tolerance(zq) {
                    other = false;
                }
            }
        }
        let cut = ids.contains(&seen.hole_of[b]);
        (other || cut) && far > 0.0 && y.z <= far + settings.tolerance(far) && y.z >= near - settings.tolerance(near)
    }
}

fn prepare<'a>(
    cands: &[Candidate<'a>],
    pose: &Pose,
    maps: &FrameMaps,
    settings: &PropagateSettings,
) -> Result<Vec<Prepared<'a>>> {
    let mut out = Vec::with_capacity(cands.len());
    for c in cands {
        let rec = c.record;
        let plane = rec.plane.to_cam(pose).facing_origin();
        let spans = extent::project_extent(&rec.extent, pose, &maps.camera, settings.near_m)?;
        let g = settings.grow_m;
        out.push(Prepared {
            plane,
            n: [plane.n.x as f32, plane.n.y as f32, plane.n.z as f32],
            d: plane.d as f32,
            spans,
            o: pose.rotation * rec.origin + pose.translation,
            u: pose.rotation * rec.u,
            v: pose.rotation * rec.v,
            bounds: [rec.bounds[0] - g, rec.bounds[1] + g, rec.bounds[2] - g, rec.bounds[3] + g],
            views: c
                .keys
                .iter()
                .map(|(entry, key_pose)| KeyView::new(key_pose.compose(&pose.inverse()), entry))
                .collect(),
            ids: std::iter::once(rec.id).chain(rec.aliases.iter().copied()).collect(),
        });
    }
    Ok(out)
}

/// Normal channels of a map, when present and of the right size.
fn normal_slices(maps: &FrameMaps) -> Option<(&[f32], &[f32], &[f32])> {
    let n = maps.normals.as_ref()?;
    let plane = maps.width() * maps.height();
    if n.width() != maps.width() || n.height() != maps.height() || n.0.channels != 3 || n.0.data.len() < 3 * plane {
        return None;
    }
    let d = &n.0.data;
    Some((&d[..plane], &d[plane..2 * plane], &d[2 * plane..3 * plane]))
}

/// Map normal agrees with the plane normal (unknown normals pass).
#[inline(always)]
fn normal_ok(normals: Option<(&[f32], &[f32], &[f32])>, i: usize, n: &[f32; 3], cos_min: f32) -> bool {
    match normals {
        None => true,
        Some((nx, ny, nz)) => {
            let (a, b, c) = (nx[i], ny[i], nz[i]);
            let len2 = a * a + b * b + c * c;
            if !(len2 > 0.25) {
                return true;
            }
            (a * n[0] + b * n[1] + c * n[2]).abs() >= cos_min * len2.sqrt()
        }
    }
}

/// Claims every pixel of one target frame. Pixels farther than `max_depth` (metres) stay
/// unclaimed (the fit's rule, applied in every frame).
pub fn claim_frame(
    maps: &FrameMaps,
    rays: &Rays,
    pose: &Pose,
    cands: &[Candidate<'_>],
    settings: &PropagateSettings,
    max_depth: f64,
) -> Result<Claims> {
    let prepared = prepare(cands, pose, maps, settings)?;
    let (w, h) = (maps.width(), maps.height());
    let k = prepared.len().min(255);
    let mut out = Claims {
        width: w,
        height: h,
        labels: vec![0u8; w * h],
        inside: vec![0; k],
        filled: vec![0; k],
        grown: vec![0; k],
        visible: vec![0; k],
        planes_cam: prepared.iter().take(k).map(|p| p.plane).collect(),
    };
    let depth = &maps.depth.0.data;
    let normals = normal_slices(maps);
    let cos_min = settings.normal_max_deg.to_radians().cos() as f32;
    let (rel, abs) = (settings.depth_rel as f32, settings.depth_abs_m as f32);
    let fill = settings.fill_holes;
    let zmax = max_depth as f32;
    let mut cursor = vec![0usize; k];
    let mut best = vec![f32::INFINITY; w];
    let mut best_lab = vec![0u8; w];
    let mut near = vec![f32::INFINITY; w];
    let mut near_lab = vec![0u8; w];
    // The nearest extent at each pixel (0 = none), for the fattening correction.
    let mut ext = vec![0u8; w * h];

    for r in 0..h {
        let (xs, ys) = rays.row(r);
        let drow = &depth[r * w..(r + 1) * w];
        let mut touched = false;
        for (j, p) in prepared.iter().take(k).enumerate() {
            let spans = &p.spans;
            let mut s = cursor[j];
            while s < spans.len() && (spans[s].row as usize) < r {
                s += 1;
            }
            let lab = (j + 1) as u8;
            while s < spans.len() && spans[s].row as usize == r {
                touched = true;
                let (c0, c1) = (spans[s].c0 as usize, spans[s].c1 as usize);
                for c in c0..c1 {
                    let a = p.n[0] * xs[c] + p.n[1] * ys.at(c) + p.n[2];
                    if !(a < 0.0) {
                        continue;
                    }
                    let zp = -p.d / a;
                    let z = drow[c];
                    if z > zmax || zp > zmax {
                        continue;
                    }
                    if z > 0.0 {
                        let tol = rel * z + abs;
                        if zp < near[c] {
                            near[c] = zp;
                            near_lab[c] = lab;
                        }
                        let res = (z - zp).abs();
                        if res <= tol && res < best[c] && normal_ok(normals, r * w + c, &p.n, cos_min) {
                            best[c] = res;
                            best_lab[c] = lab;
                        }
                    } else {
                        if zp < near[c] {
                            near[c] = zp;
                            near_lab[c] = lab;
                        }
                        if fill && zp < best[c] {
                            best[c] = zp;
                            best_lab[c] = lab;
                        }
                    }
                }
                s += 1;
            }
            cursor[j] = s;
        }
        if !touched {
            continue;
        }
        let lrow = &mut out.labels[r * w..(r + 1) * w];
        for c in 0..w {
            let nl = near_lab[c];
            if nl != 0 {
                ext[r * w + c] = nl;
                let z = drow[c];
                let visible = !(z > 0.0) || z >= near[c] - (rel * z + abs);
                if visible {
                    out.visible[nl as usize - 1] += 1;
                }
                near_lab[c] = 0;
                near[c] = f32::INFINITY;
            }
            let bl = best_lab[c];
            if bl != 0 {
                lrow[c] = bl;
                out.inside[bl as usize - 1] += 1;
                if !(drow[c] > 0.0) {
                    out.filled[bl as usize - 1] += 1;
                }
                best_lab[c] = 0;
                best[c] = f32::INFINITY;
            }
        }
    }
    if fill {
        unfill_occluded(&mut out, &prepared[..k], maps, rays, settings);
    }
    if settings.grow {
        grow(&mut out, &ext, &prepared[..k], maps, rays, normals, settings, zmax);
    }
    unfatten(&mut out, &ext, &prepared[..k], maps, rays, settings);
    if settings.fatten_px > 0 {
        reclaim_fattened(&mut out, &ext, &prepared[..k], maps, rays, settings, zmax);
    }
    Ok(out)
}

/// Undoes foreground fattening over a claimed plane by an occluder no plane claims (a tree, a car,
/// a pole): MVS gives the pixels next to a depth edge the nearer depth, in a band up to
/// `fatten_px` wide on the background side. An unclaimed pixel with a depth in front of plane A
/// whose square neighbourhood of that radius reaches solid ground of A (two consecutive claimed
/// pixels with depth along one of the 8 directions, the first within the radius) is that band and
/// belongs to A. Requiring two consecutive pixels keeps the scattered band pixels that escaped the
/// fattening (and were claimed directly) from pulling the edge into the occluder itself.
fn reclaim_fattened(
    out: &mut Claims,
    ext: &[u8],
    prepared: &[Prepared<'_>],
    maps: &FrameMaps,
    rays: &Rays,
    settings: &PropagateSettings,
    zmax: f32,
) {
    let (w, h) = (out.width as isize, out.height as isize);
    let depth = &maps.depth.0.data;
    let (rel, abs) = (settings.depth_rel as f32, settings.depth_abs_m as f32);
    let reach = settings.fatten_px as isize;
    let solid = |labels: &[u8], rr: isize, cc: isize, lab: u8| -> bool {
        if rr < 0 || cc < 0 || rr >= h || cc >= w {
            return false;
        }
        let j = (rr * w + cc) as usize;
        labels[j] == lab && depth[j] > 0.0
    };
    let mut fix = Vec::new();
    for r in 0..h {
        let (xs, ys) = rays.row(r as usize);
        for c in 0..w {
            let i = (r * w + c) as usize;
            let z = depth[i];
            if out.labels[i] != 0 || !(z > 0.0 && z <= zmax) {
                continue;
            }
            let tol = rel * z + abs;
            let mut found: Option<(isize, u8)> = None;
            for (dr, dc) in [(0isize, -1isize), (0, 1), (-1, 0), (1, 0), (-1, -1), (-1, 1), (1, -1), (1, 1)] {
                for step in 1..=reach {
                    let (rr, cc) = (r + dr * step, c + dc * step);
                    if rr < 0 || cc < 0 || rr >= h || cc >= w {
                        break;
                    }
                    let lab = out.labels[(rr * w + cc) as usize];
                    if lab != 0 && solid(&out.labels, rr, cc, lab) && solid(&out.labels, rr + dr, cc + dc, lab) {
                        if found.is_none_or(|(s, _)| step < s) {
                            found = Some((step, lab));
                        }
                        break;
                    }
                }
            }
            let Some((_, lab)) = found else { continue };
            let k = lab as usize - 1;
            let p = &prepared[k];
            let (x, y) = (xs[c as usize], ys.at(c as usize));
            let a = p.n[0] * x + p.n[1] * y + p.n[2];
            if !(a < 0.0) {
                continue;
            }
            let zp = -p.d / a;
            if !(zp <= zmax && z < zp - tol) {
                continue;
            }
            let e = ext[i];
            let ours = if e as usize == k + 1 {
                true
            } else if e == 0 {
                let xt = Vector3::new(x as f64, y as f64, 1.0) * zp as f64;
                let q = xt - p.o;
                let (uu, vv) = (q.dot(&p.u), q.dot(&p.v));
                uu >= p.bounds[0]
                    && uu <= p.bounds[1]
                    && vv >= p.bounds[2]
                    && vv <= p.bounds[3]
                    && !p.views.iter().any(|v| v.saw_as_other(&xt, &p.ids, settings))
            } else {
                false
            };
            if ours {
                fix.push((i, lab));
            }
        }
    }
    for (i, l) in fix {
        out.labels[i] = l;
        out.grown[l as usize - 1] += 1;
    }
}

/// How far (pixels) MVS may bleed a foreground depth over a background surface.
const FATTEN_PX: usize = 3;

/// Undoes edge fattening between planes: a pixel inside plane A's extent whose depth is nearer
/// than A, where that depth continues a neighbouring region claimed by another plane B within
/// [`FATTEN_PX`] (B's surface bled over the edge; B's own extent does not reach the pixel, or B
/// would have claimed it), belongs to A. Occluders that no plane claims (trees, cars) are left
/// alone.
fn unfatten(
    out: &mut Claims,
    ext: &[u8],
    prepared: &[Prepared<'_>],
    maps: &FrameMaps,
    rays: &Rays,
    settings: &PropagateSettings,
) {
    let (w, h) = (out.width, out.height);
    let depth = &maps.depth.0.data;
    let (rel, abs) = (settings.depth_rel as f32, settings.depth_abs_m as f32);
    let mut fix = Vec::new();
    for r in 0..h {
        let (xs, ys) = rays.row(r);
        for c in 0..w {
            let i = r * w + c;
            let a_lab = ext[i];
            let z = depth[i];
            if a_lab == 0 || out.labels[i] != 0 || !(z > 0.0) {
                continue;
            }
            let p = &prepared[a_lab as usize - 1];
            let a = p.n[0] * xs[c] + p.n[1] * ys.at(c) + p.n[2];
            let za = -p.d / a;
            let tol = rel * z + abs;
            if !(z < za - tol) {
                continue;
            }
            let mut bled = false;
            'dirs: for (dr, dc) in [(0isize, -1isize), (0, 1), (-1, 0), (1, 0)] {
                for step in 1..=FATTEN_PX as isize {
                    let (rr, cc) = (r as isize + dr * step, c as isize + dc * step);
                    if rr < 0 || cc < 0 || rr >= h as isize || cc >= w as isize {
                        break;
                    }
                    let j = rr as usize * w + cc as usize;
                    let l = out.labels[j];
                    if l != 0 && l != a_lab && depth[j] > 0.0 && (depth[j] - z).abs() <= tol {
                        bled = true;
                        break 'dirs;
                    }
                }
            }
            if bled {
                fix.push((i, a_lab));
            }
        }
    }
    for (i, l) in fix {
        out.labels[i] = l;
        out.inside[l as usize - 1] += 1;
    }
}

/// How far (pixels) a filled hole looks for depth around it.
const HOLE_LOOK: usize = 4;

/// A hole filled by plane depth is only kept where nothing nearer is seen: when, looking left,
/// right, up and down, the first pixel with depth in two or more directions lies in front of the
/// plane by more than the tolerance, the hole is inside something in front of the plane (a tree
/// with missing depth) and is unclaimed again.
fn unfill_occluded(
    out: &mut Claims,
    prepared: &[Prepared],
    maps: &FrameMaps,
    rays: &Rays,
    settings: &PropagateSettings,
) {
    let (w, h) = (out.width, out.height);
    let depth = &maps.depth.0.data;
    let (rel, abs) = (settings.depth_rel as f32, settings.depth_abs_m as f32);
    let mut undo = Vec::new();
    for r in 0..h {
        let (xs, ys) = rays.row(r);
        for c in 0..w {
            let i = r * w + c;
            let l = out.labels[i];
            if l == 0 || depth[i] > 0.0 {
                continue;
            }
            let p = &prepared[l as usize - 1];
            let a = p.n[0] * xs[c] + p.n[1] * ys.at(c) + p.n[2];
            let zp = -p.d / a;
            let limit = zp - (rel * zp + abs);
            let mut nearer = 0;
            for (dr, dc) in [(0isize, -1isize), (0, 1), (-1, 0), (1, 0)] {
                for step in 1..=HOLE_LOOK as isize {
                    let (rr, cc) = (r as isize + dr * step, c as isize + dc * step);
                    if rr < 0 || cc < 0 || rr >= h as isize || cc >= w as isize {
                        break;
                    }
                    let z = depth[rr as usize * w + cc as usize];
                    if z > 0.0 {
                        if z < limit {
                            nearer += 1;
                        }
                        break;
                    }
                }
            }
            if nearer >= 2 {
                undo.push(i);
            }
        }
    }
    for i in undo {
        let k = out.labels[i] as usize - 1;
        out.labels[i] = 0;
        out.inside[k] -= 1;
        out.filled[k] -= 1;
    }
}

/// Spreads claims over connected unclaimed pixels with depth that lie on the claiming plane, best
/// first: candidate (pixel, plane) steps are taken in order of their residual relative to the
/// tolerance, so where two planes could both grow into a region (a window recessed in its facade,
/// where both pass the depth test), each pixel goes to the plane that explains it better.
#[allow(clippy::too_many_arguments)]
fn grow(
    out: &mut Claims,
    ext: &[u8],
    prepared: &[Prepared<'_>],
    maps: &FrameMaps,
    rays: &Rays,
    normals: Option<(&[f32], &[f32], &[f32])>,
    settings: &PropagateSettings,
    zmax: f32,
) {
    let (w, h) = (out.width, out.height);
    let depth = &maps.depth.0.data;
    let cos_min = settings.normal_max_deg.to_radians().cos() as f32;
    // Residual / tolerance when pixel `i` passes plane `k`'s tests.
    let cost = |i: usize, k: usize| -> Option<f32> {
        let z = depth[i];
        if !(z > 0.0 && z <= zmax) {
            return None;
        }
        let p = &prepared[k];
        let (r, c) = (i / w, i % w);
        let (xs, ys) = rays.row(r);
        let (x, y) = (xs[c], ys.at(c));
        let a = p.n[0] * x + p.n[1] * y + p.n[2];
        if !(a < 0.0) {
            return None;
        }
        let zp = -p.d / a;
        let tol = settings.depth_rel as f32 * z + settings.depth_abs_m as f32;
        let res = (z - zp).abs();
        if res > tol || !normal_ok(normals, i, &p.n, cos_min) {
            return None;
        }
        // Inside another plane's extent with a depth in front of that plane: an occluder or this
        // plane's depth bled over the edge; growth does not decide it (see `unfatten`).
        let e = ext[i];
        if e != 0 && e as usize != k + 1 {
            let q = &prepared[e as usize - 1];
            let ae = q.n[0] * x + q.n[1] * y + q.n[2];
            if ae < 0.0 && z < -q.d / ae - tol {
                return None;
            }
        }
        let xt = Vector3::new(x as f64, y as f64, 1.0) * z as f64;
        let q = xt - p.o;
        let (uu, vv) = (q.dot(&p.u), q.dot(&p.v));
        if !(uu >= p.bounds[0] && uu <= p.bounds[1] && vv >= p.bounds[2] && vv <= p.bounds[3]) {
            return None;
        }
        // A key frame of this plane saw the point and labelled it as another plane: not ours.
        if ext[i] as usize != k + 1 && p.views.iter().any(|v| v.saw_as_other(&xt, &p.ids, settings)) {
            return None;
        }
        Some(res / tol)
    };
    let labels = &mut out.labels;
    // Min-heap of (cost, pixel, label); costs are in [0, 1], so their bits order like the values.
    let mut heap: BinaryHeap<Reverse<(u32, u32, u8)>> = BinaryHeap::new();
    let push_neighbours = |i: usize, lab: u8, labels: &[u8], heap: &mut BinaryHeap<Reverse<(u32, u32, u8)>>| {
        let (r, c) = (i / w, i % w);
        let k = lab as usize - 1;
        let mut at = |j: usize| {
            if labels[j] == 0 {
                if let Some(e) = cost(j, k) {
                    heap.push(Reverse((e.to_bits(), j as u32, lab)));
                }
            }
        };
        if c > 0 {
            at(i - 1);
        }
        if c + 1 < w {
            at(i + 1);
        }
        if r > 0 {
            at(i - w);
        }
        if r + 1 < h {
            at(i + w);
        }
    };
    for i in 0..w * h {
        if labels[i] != 0 {
            push_neighbours(i, labels[i], labels, &mut heap);
        }
    }
    while let Some(Reverse((_, j, lab))) = heap.pop() {
        let j = j as usize;
        if labels[j] != 0 {
            continue;
        }
        labels[j] = lab;
        out.grown[lab as usize - 1] += 1;
        push_neighbours(j, lab, labels, &mut heap);
    }
}

/// Refinement: claims on every `stride`-th row and column (inside extents, no growth) and adds the
/// claimed points with depth to each candidate's world-frame moments, weighted by 1/tolerance².
pub fn accumulate(
    maps: &FrameMaps,
    rays: &Rays,
    pose: &Pose,
    cands: &[Candidate<'_>],
    settings: &PropagateSettings,
    max_depth: f64,
    stride: usize,
    moments: &mut [Moments],
) -> Result<()> {
    let prepared = prepare(cands, pose, maps, settings)?;
    let (w, h) = (maps.width(), maps.height());
    let depth = &maps.depth.0.data;
    let normals = normal_slices(maps);
    let cos_min = settings.normal_max_deg.to_radians().cos() as f32;
    let world_from_cam = pose.inverse();
    let stride = stride.max(1);
    let mut best = vec![f32::INFINITY; w];
    let mut best_lab = vec![usize::MAX; w];
    for r in (0..h).step_by(stride) {
        let (xs, ys) = rays.row(r);
        for (j, p) in prepared.iter().enumerate() {
            let first = p.spans.partition_point(|s| (s.row as usize) < r);
            for s in p.spans[first..].iter().take_while(|s| s.row as usize == r) {
                let c0 = (s.c0 as usize).div_ceil(stride) * stride;
                for c in (c0..s.c1 as usize).step_by(stride) {
                    let z = depth[r * w + c];
                    if !(z > 0.0 && z as f64 <= max_depth) {
                        continue;
                    }
                    let a = p.n[0] * xs[c] + p.n[1] * ys.at(c) + p.n[2];
                    if !(a < 0.0) {
                        continue;
                    }
                    let res = (z - (-p.d / a)).abs();
                    let tol = settings.depth_rel as f32 * z + settings.depth_abs_m as f32;
                    if res <= tol && res < best[c] && normal_ok(normals, r * w + c, &p.n, cos_min) {
                        best[c] = res;
                        best_lab[c] = j;
                    }
                }
            }
        }
        for c in (0..w).step_by(stride) {
            let j = best_lab[c];
            if j == usize::MAX {
                continue;
            }
            let z = depth[r * w + c] as f64;
            let x = Vector3::new(xs[c] as f64, ys.at(c) as f64, 1.0) * z;
            let xw = world_from_cam.rotation * x + world_from_cam.translation;
            moments[j].add(&xw, settings.point_weight(z));
            if let Some((nx, ny, nz)) = normals {
                let i = r * w + c;
                let n = Vector3::new(nx[i] as f64, ny[i] as f64, nz[i] as f64);
                moments[j].add_normal(&(world_from_cam.rotation * n), settings.normal_weight());
            }
            best_lab[c] = usize::MAX;
            best[c] = f32::INFINITY;
        }
    }
    Ok(())
}
