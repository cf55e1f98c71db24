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
//! 5. Pixels seen through a plane that the plane encloses are its own (`see_through`, see
//!    `through`).
//!
//! A road's pieces (see [`super::pieces`]) take part in every step as planes of their own and are
//! folded into their candidate at the end.
//!
//! Coverage of a plane is its claimed pixels over its predicted visible area: the pixels where it
//! is the nearest extent along the ray and nothing seen in the depth map is in front of it.
use super::extent::{self, Span};
use super::holes;
use super::lanes::{f32s, put_f32s, put_u32s, u32s};
use super::moments::Moments;
use super::plane_map::{KeyEntry, PlaneMap, PlaneRecord};
use super::quality::Answer;
use super::rays::{Rays, RowY};
use super::source::FrameMaps;
use super::PropagateSettings;
use crate::error::Result;
use crate::plane::Plane;
use image::RgbImage;
use nalgebra::{Matrix3, Vector3};
use planeforge_colmap::{CameraModel, Pose};
use std::cell::Cell;
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use wide::{f32x8, u32x8};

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
    /// Per candidate: of `grown`, the pixels without depth reached across small colour steps.
    pub hole_grown: Vec<usize>,
    /// Per candidate: pixels whose depth lies behind the plane, inside its extent and enclosed by
    /// it (see `through`); not in `inside`, so coverage stays what the depth supports.
    pub through: Vec<usize>,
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
                fit_source: c.record.fit_note.clone(),
                filled: (self.filled[k] + self.hole_grown[k]) as u64,
                filled_by_image: self.hole_grown[k] as u64,
                seen_through: self.through[k] as u64,
            })
            .collect()
    }
}

/// Candidate planes in the target camera, with what the per-pixel tests need in f32.
pub(super) struct Prepared<'a> {
    plane: Plane,
    pub(super) n: [f32; 3],
    pub(super) d: f32,
    spans: Vec<Span>,
    /// In-plane frame in the camera: origin and directions, and the growth bounds.
    pub(super) o: Vector3<f64>,
    pub(super) u: Vector3<f64>,
    pub(super) v: Vector3<f64>,
    pub(super) bounds: [f64; 4],
    views: Vec<KeyView<'a>>,
    /// The plane's id and aliases.
    ids: Vec<u32>,
    /// The candidate it answers for, and whether it is a piece of that candidate's surface rather
    /// than its plane (see [`super::pieces`]).
    owner: usize,
    piece: bool,
}

/// A key frame of a candidate as seen from the target: target camera → key camera, and what the
/// key frame saw.
#[derive(Clone)]
struct KeyView<'a> {
    /// The rotation as a matrix: applied to every point growth asks about.
    rotation: Matrix3<f64>,
    key_from_target: Pose,
    entry: &'a KeyEntry,
    /// fx, fy, cx, cy of a pinhole key camera: growth asks every candidate pixel, and the general
    /// projection re-derives the intrinsics on each call.
    pinhole: Option<[f64; 4]>,
}

impl Prepared<'_> {
    /// The extent's spans on row `r`.
    pub(super) fn row_spans(&self, r: usize) -> &[Span] {
        let r = r as u32;
        let first = self.spans.partition_point(|s| s.row < r);
        let n = self.spans[first..].partition_point(|s| s.row == r);
        &self.spans[first..first + n]
    }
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
        let rotation = key_from_target.rotation.to_rotation_matrix().into_inner();
        KeyView { rotation, key_from_target, entry, pinhole }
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
        let y = self.rotation * x + self.key_from_target.translation;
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
    for (owner, c) in cands.iter().enumerate() {
        let rec = c.record;
        let plane = rec.plane.to_cam(pose).facing_origin();
        let spans = extent::project_extent(&rec.extent, pose, &maps.camera, settings.near_m)?;
        let g = settings.grow_m;
        let main = Prepared {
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
            owner,
            piece: false,
        };
        // Pieces come after their plane, so that ties go to the plane; they claim inside its
        // extent.
        out.push(main);
        let m = out.len() - 1;
        for p in &rec.pieces {
            let plane = p.to_cam(pose).facing_origin();
            let base = &out[m];
            let piece = Prepared {
                plane,
                n: [plane.n.x as f32, plane.n.y as f32, plane.n.z as f32],
                d: plane.d as f32,
                spans: base.spans.clone(),
                o: base.o,
                u: base.u,
                v: base.v,
                bounds: base.bounds,
                views: base.views.clone(),
                ids: base.ids.clone(),
                owner,
                piece: true,
            };
            out.push(piece);
        }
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

/// Per-frame buffers of a thread, kept between frames: allocating them afresh for every frame
/// costs a page fault per 4 KiB, about a tenth of the frame's time.
#[derive(Default)]
struct Scratch {
    ext: Vec<u8>,
    refused: Vec<u8>,
    near_claim: Vec<bool>,
    across: Vec<bool>,
    filled: Vec<u32>,
    open: Vec<u32>,
    bare: Vec<u32>,
    hole_grown: Vec<u32>,
    state: Vec<u8>,
    rgb: Vec<u8>,
}

thread_local! {
    static SCRATCH: Cell<Scratch> = Cell::new(Scratch::default());
}

/// The runs of the nearest extent's and the best claim's labels along a row, counted.
#[derive(Default)]
struct RowRuns {
    vis_lab: u32,
    vis_n: usize,
    in_lab: u32,
    in_n: usize,
}

impl RowRuns {
    /// One pixel: its visibility and claim counted, and listed when claimed without depth
    /// (`filled`) or unclaimed with depth (`open`).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn pixel(
        &mut self,
        out: &mut Claims,
        filled: &mut Vec<u32>,
        open: &mut Vec<u32>,
        bare: &mut Vec<u32>,
        i: usize,
        z: f32,
        near: f32,
        nl: u32,
        bl: u32,
        rel: f32,
        abs: f32,
    ) {
        if nl != self.vis_lab {
            if self.vis_lab != 0 {
                out.visible[self.vis_lab as usize - 1] += self.vis_n;
            }
            (self.vis_lab, self.vis_n) = (nl, 0);
        }
        if nl != 0 {
            self.vis_n += (!(z > 0.0) || z >= near - (rel * z + abs)) as usize;
        }
        if bl != self.in_lab {
            if self.in_lab != 0 {
                out.inside[self.in_lab as usize - 1] += self.in_n;
            }
            (self.in_lab, self.in_n) = (bl, 0);
        }
        if bl != 0 {
            self.in_n += 1;
            if !(z > 0.0) {
                filled.push(i as u32);
            }
        } else if z > 0.0 {
            open.push(i as u32);
        } else {
            bare.push(i as u32);
        }
    }

    fn flush(&mut self, out: &mut Claims) {
        if self.vis_lab != 0 {
            out.visible[self.vis_lab as usize - 1] += self.vis_n;
        }
        if self.in_lab != 0 {
            out.inside[self.in_lab as usize - 1] += self.in_n;
        }
        *self = RowRuns::default();
    }
}

/// `v` as `n` default values, reusing its memory.
fn zeroed<T: Clone + Default>(v: &mut Vec<T>, n: usize) {
    v.clear();
    v.resize(n, T::default());
}

/// The constants of the per-pixel claim tests.
struct Tests {
    rel: f32,
    abs: f32,
    zmax: f32,
    fill: bool,
    /// Squared cosine of the largest normal angle (0 when any angle passes).
    cos2: f32,
}

/// One row of the frame and the row's claim state.
struct Rows<'r> {
    xs: &'r [f32],
    drow: &'r [f32],
    nrow: Option<(&'r [f32], &'r [f32], &'r [f32])>,
    near: &'r mut [f32],
    near_lab: &'r mut [u32],
    best: &'r mut [f32],
    best_lab: &'r mut [u32],
}

/// Step 2 of the module for one plane over the columns `c0..c1` of a row: the nearest extent
/// along each ray, and the best claim so far. Eight pixels at a time, without branches: this loop
/// runs for every pixel of every candidate's extent.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn claim_span(rows: Rows<'_>, c0: usize, c1: usize, ys: &RowY<'_>, n: &[f32; 3], d: f32, lab: u32, t: &Tests) {
    let Rows { xs, drow, nrow, near, near_lab, best, best_lab } = rows;
    let (n0, n1, n2) = (f32x8::splat(n[0]), f32x8::splat(n[1]), f32x8::splat(n[2]));
    let (md, labv) = (f32x8::splat(-d), u32x8::splat(lab));
    let (zmax, zero, rel, abs) = (f32x8::splat(t.zmax), f32x8::ZERO, f32x8::splat(t.rel), f32x8::splat(t.abs));
    let (quarter, cos2) = (f32x8::splat(0.25), f32x8::splat(t.cos2));
    let fill = if t.fill { !f32x8::ZERO } else { f32x8::ZERO };
    let (load, store, load_lab, store_lab) = (f32s, put_f32s, u32s, put_u32s);
    if c1 - c0 < 8 {
        for c in c0..c1 {
            claim_pixel(xs, drow, nrow, near, near_lab, best, best_lab, c, ys.at(c), n, d, lab, t);
        }
        return;
    }
    let mut i = c0;
    while i < c1 {
        // A span whose length is not a multiple of eight ends with the eight pixels before its
        // end, repeating a few: pixels are independent and the update is idempotent.
        let c = i.min(c1 - 8);
        let x = load(xs, c);
        let y = match ys {
            RowY::Const(y) => f32x8::splat(*y),
            RowY::PerPixel(yr) => load(yr, c),
        };
        let a = n0 * x + n1 * y + n2;
        let zp = md / a;
        let z = load(drow, c);
        // Facing the ray, and both depths within reach.
        let ok = a.simd_lt(zero) & !z.simd_gt(zmax) & !zp.simd_gt(zmax);
        let (nr, nl) = (load(near, c), load_lab(near_lab, c));
        let nearer = ok & zp.simd_lt(nr);
        store(near, c, nearer.select(zp, nr));
        store_lab(near_lab, c, nearer.select(labv, nl));
        let has_depth = z.simd_gt(zero);
        let res = (z - zp).abs();
        // Unknown normals pass; otherwise |cos| ≥ cos_min, squared.
        let normal_pass = match nrow {
            None => !f32x8::ZERO,
            Some((nx, ny, nz)) => {
                let (p, q, r) = (load(nx, c), load(ny, c), load(nz, c));
                let len2 = p * p + q * q + r * r;
                let dot = p * n0 + q * n1 + r * n2;
                !len2.simd_gt(quarter) | (dot * dot).simd_ge(cos2 * len2)
            }
        };
        // With depth: the residual, within the tolerance; without: the nearest plane, when holes
        // are filled.
        let key = has_depth.select(res, zp);
        let admissible = has_depth.select(res.simd_le(rel * z + abs) & normal_pass, fill);
        let (b, bl) = (load(best, c), load_lab(best_lab, c));
        let better = ok & admissible & key.simd_lt(b);
        store(best, c, better.select(key, b));
        store_lab(best_lab, c, better.select(labv, bl));
        i = c + 8;
    }
}

/// [`claim_span`] for one pixel.
#[allow(clippy::too_many_arguments)]
#[inline]
fn claim_pixel(
    xs: &[f32],
    drow: &[f32],
    nrow: Option<(&[f32], &[f32], &[f32])>,
    near: &mut [f32],
    near_lab: &mut [u32],
    best: &mut [f32],
    best_lab: &mut [u32],
    c: usize,
    y: f32,
    n: &[f32; 3],
    d: f32,
    lab: u32,
    t: &Tests,
) {
    let a = n[0] * xs[c] + n[1] * y + n[2];
    let zp = -d / a;
    let z = drow[c];
    if !(a < 0.0) || z > t.zmax || zp > t.zmax {
        return;
    }
    if zp < near[c] {
        near[c] = zp;
        near_lab[c] = lab;
    }
    let (key, admissible) = if z > 0.0 {
        let res = (z - zp).abs();
        let normal_pass = match nrow {
            None => true,
            Some((nx, ny, nz)) => {
                let (p, q, r) = (nx[c], ny[c], nz[c]);
                let len2 = p * p + q * q + r * r;
                let dot = p * n[0] + q * n[1] + r * n[2];
                !(len2 > 0.25) || dot * dot >= t.cos2 * len2
            }
        };
        (res, res <= t.rel * z + t.abs && normal_pass)
    } else {
        (zp, t.fill)
    };
    if admissible && key < best[c] {
        best[c] = key;
        best_lab[c] = lab;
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
    image: Option<&RgbImage>,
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
        hole_grown: vec![0; k],
        through: vec![0; k],
        visible: vec![0; k],
        planes_cam: prepared.iter().take(k).map(|p| p.plane).collect(),
    };
    let depth = &maps.depth.0.data;
    let normals = normal_slices(maps);
    let cos_min = settings.normal_max_deg.to_radians().cos() as f32;
    let (rel, abs) = (settings.depth_rel as f32, settings.depth_abs_m as f32);
    let fill = settings.fill_holes;
    let zmax = max_depth as f32;
    let tests = Tests { rel, abs, zmax, fill, cos2: if cos_min > 0.0 { cos_min * cos_min } else { 0.0 } };
    let mut cursor = vec![0usize; k];
    let mut best = vec![f32::INFINITY; w];
    // Labels on lanes as wide as the depths (see `claim_span`).
    let mut best_lab = vec![0u32; w];
    let mut near = vec![f32::INFINITY; w];
    let mut near_lab = vec![0u32; w];
    let mut scratch = SCRATCH.with(Cell::take);
    let Scratch { ext, refused, near_claim, across, filled, open, bare, hole_grown, state, rgb } = &mut scratch;
    // The nearest extent at each pixel (0 = none), for the fattening correction.
    zeroed(ext, w * h);
    // Pixels claimed without depth (hole filling), and pixels with depth left unclaimed: the
    // later steps look only at these, in ascending order.
    filled.clear();
    open.clear();
    bare.clear();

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
            let lab = (j + 1) as u32;
            while s < spans.len() && spans[s].row as usize == r {
                touched = true;
                let (c0, c1) = (spans[s].c0 as usize, spans[s].c1 as usize);
                let nrow = normals.map(|(nx, ny, nz)| {
                    let i = r * w;
                    (&nx[i..i + w], &ny[i..i + w], &nz[i..i + w])
                });
                let rows = Rows {
                    xs,
                    drow,
                    nrow,
                    near: &mut near,
                    near_lab: &mut near_lab,
                    best: &mut best,
                    best_lab: &mut best_lab,
                };
                claim_span(rows, c0, c1, &ys, &p.n, p.d, lab, &tests);
                s += 1;
            }
            cursor[j] = s;
        }
        if !touched {
            for (c, &z) in drow.iter().enumerate() {
                if z > 0.0 { &mut *open } else { &mut *bare }.push((r * w + c) as u32);
            }
            continue;
        }
        // Runs of one label are counted in locals: counting each pixel straight into its label's
        // slot makes every pixel wait for the previous one's store. Eight pixels at a time where
        // they continue the current runs (almost everywhere), one by one elsewhere.
        let mut runs = RowRuns::default();
        let (tolr, tola) = (f32x8::splat(rel), f32x8::splat(abs));
        let mut c = 0;
        while c + 8 <= w {
            let nl = u32s(&near_lab, c);
            let bl = u32s(&best_lab, c);
            if !(nl.simd_eq(u32x8::splat(runs.vis_lab)).all() && bl.simd_eq(u32x8::splat(runs.in_lab)).all()) {
                for k in c..c + 8 {
                    runs.pixel(
                        &mut out,
                        filled,
                        open,
                        bare,
                        r * w + k,
                        drow[k],
                        near[k],
                        near_lab[k],
                        best_lab[k],
                        rel,
                        abs,
                    );
                }
                c += 8;
                continue;
            }
            let z = f32s(drow, c);
            let has_depth = z.simd_gt(f32x8::ZERO);
            if runs.vis_lab != 0 {
                let nr = f32s(&near, c);
                let visible = !has_depth | z.simd_ge(nr - (tolr * z + tola));
                runs.vis_n += visible.to_bitmask().count_ones() as usize;
            }
            let has = has_depth.to_bitmask();
            let base = (r * w + c) as u32;
            let push = |mut listed: u32, list: &mut Vec<u32>| {
                while listed != 0 {
                    list.push(base + listed.trailing_zeros());
                    listed &= listed - 1;
                }
            };
            if runs.in_lab != 0 {
                runs.in_n += 8;
                // Claimed without depth.
                push(!has & 0xff, filled);
            } else {
                // Unclaimed with depth, and without.
                push(has, open);
                push(!has & 0xff, bare);
            }
            c += 8;
        }
        for k in c..w {
            runs.pixel(&mut out, filled, open, bare, r * w + k, drow[k], near[k], near_lab[k], best_lab[k], rel, abs);
        }
        runs.flush(&mut out);
        for (dst, &l) in out.labels[r * w..(r + 1) * w].iter_mut().zip(&best_lab) {
            *dst = l as u8;
        }
        for (dst, &l) in ext[r * w..(r + 1) * w].iter_mut().zip(&near_lab) {
            *dst = l as u8;
        }
        best_lab.fill(0);
        best.fill(f32::INFINITY);
        near_lab.fill(0);
        near.fill(f32::INFINITY);
    }
    // The image at the maps' size, when there is one and the colour tests are on.
    let colours = match image {
        Some(img) if settings.fill_colour_max > 0.0 => {
            if (img.width() as usize, img.height() as usize) == (w, h) {
                Some(holes::Colours { rgb: img.as_raw() })
            } else {
                let small = image::imageops::resize(img, w as u32, h as u32, image::imageops::FilterType::Triangle);
                rgb.clear();
                rgb.extend_from_slice(small.as_raw());
                Some(holes::Colours { rgb })
            }
        }
        _ => None,
    };
    if fill {
        holes::check_filled(&mut out, filled, &prepared[..k], maps, rays, settings, colours.as_ref(), state);
        unfill_occluded(&mut out, filled, &prepared[..k], maps, rays, settings);
    }
    if settings.grow {
        hole_grown.clear();
        let col = colours.as_ref();
        grow(&mut out, ext, open, bare, col, refused, hole_grown, &prepared[..k], maps, rays, normals, settings, zmax);
        holes::check_grown(&mut out, hole_grown, &prepared[..k], maps, rays, settings, state);
    }
    unfatten(&mut out, ext, open, &prepared[..k], maps, rays, settings);
    if settings.fatten_px > 0 {
        claimed_within(&out.labels, w, h, settings.fatten_px, across, near_claim);
        reclaim_fattened(&mut out, ext, open, near_claim, &prepared[..k], maps, rays, settings, zmax);
    }
    if settings.see_through {
        super::through::claim_seen_through(&mut out, ext, open, &prepared[..k], maps, rays, settings, zmax, state);
    }
    SCRATCH.with(|c| c.set(scratch));
    fold_pieces(&mut out, &prepared[..k]);
    Ok(out)
}

/// Gives the pixels and counts of the pieces of a surface to the candidate they answer for:
/// until here the claims are by prepared plane, after it by candidate.
fn fold_pieces(out: &mut Claims, prepared: &[Prepared<'_>]) {
    if !prepared.iter().any(|p| p.piece) {
        return;
    }
    let n = prepared.last().map_or(0, |p| p.owner + 1);
    let mut to = [0u8; 256];
    for (j, p) in prepared.iter().enumerate() {
        to[j + 1] = (p.owner + 1) as u8;
    }
    for l in &mut out.labels {
        *l = to[*l as usize];
    }
    let fold = |v: &mut Vec<usize>| {
        let mut f = vec![0; n];
        for (p, x) in prepared.iter().zip(v.iter()) {
            f[p.owner] += x;
        }
        *v = f;
    };
    fold(&mut out.inside);
    fold(&mut out.filled);
    fold(&mut out.grown);
    fold(&mut out.hole_grown);
    fold(&mut out.through);
    fold(&mut out.visible);
    out.planes_cam = prepared.iter().filter(|p| !p.piece).map(|p| p.plane).collect();
}

/// Undoes foreground fattening over a claimed plane by an occluder no plane claims (a tree, a car,
/// a pole): MVS gives the pixels next to a depth edge the nearer depth, in a band up to
/// `fatten_px` wide on the background side. An unclaimed pixel with a depth in front of plane A
/// whose square neighbourhood of that radius reaches solid ground of A (two consecutive claimed
/// pixels with depth along one of the 8 directions, the first within the radius) is that band and
/// belongs to A. Requiring two consecutive pixels keeps the scattered band pixels that escaped the
/// fattening (and were claimed directly) from pulling the edge into the occluder itself.
#[allow(clippy::too_many_arguments)]
fn reclaim_fattened(
    out: &mut Claims,
    ext: &[u8],
    open: &[u32],
    claim_near: &[bool],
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
    for &i in open {
        let i = i as usize;
        let (r, c) = row_col(i, out.width);
        let (r, c) = (r as isize, c as isize);
        {
            let (xs, ys) = rays.row(r as usize);
            let z = depth[i];
            if out.labels[i] != 0 || !(z > 0.0 && z <= zmax) || !claim_near[i] {
                continue;
            }
            let tol = rel * z + abs;
            // The nearest solid ground along the eight directions (the first direction wins a
            // tie, so later ones look only nearer than what was found).
            let mut found: Option<(isize, u8)> = None;
            let mut within = reach;
            let interior = r > reach && c > reach && r + reach + 1 < h && c + reach + 1 < w;
            for (dr, dc) in [(0isize, -1isize), (0, 1), (-1, 0), (1, 0), (-1, -1), (-1, 1), (1, -1), (1, 1)] {
                let stride = dr * w + dc;
                for step in 1..=within {
                    let lab = if interior {
                        // Both pixels are inside the map.
                        let j = (i as isize + stride * step) as usize;
                        let lab = out.labels[j];
                        if lab == 0 || !(depth[j] > 0.0) {
                            continue;
                        }
                        let k = (j as isize + stride) as usize;
                        if out.labels[k] != lab || !(depth[k] > 0.0) {
                            continue;
                        }
                        lab
                    } else {
                        let (rr, cc) = (r + dr * step, c + dc * step);
                        if rr < 0 || cc < 0 || rr >= h || cc >= w {
                            break;
                        }
                        let lab = out.labels[(rr * w + cc) as usize];
                        if !(lab != 0 && solid(&out.labels, rr, cc, lab) && solid(&out.labels, rr + dr, cc + dc, lab)) {
                            continue;
                        }
                        lab
                    };
                    found = Some((step, lab));
                    within = step - 1;
                    break;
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

/// Row and column of pixel `i` in rows of `w` pixels. Pixel indices fit in 32 bits, and the
/// 32-bit division costs a fraction of the 64-bit one in these per-pixel loops.
#[inline(always)]
pub(super) fn row_col(i: usize, w: usize) -> (usize, usize) {
    let (i, w) = (i as u32, w as u32);
    ((i / w) as usize, (i % w) as usize)
}

/// Whether a claimed pixel lies within `radius` (Chebyshev distance) of each pixel: a separable
/// maximum filter, so that the neighbourhood scans skip pixels far from every claim (most
/// unclaimed pixels are inside occluders). Written here: imageproc's dilation goes through a
/// distance transform, several times slower for a radius of a few pixels.
fn claimed_within(labels: &[u8], w: usize, h: usize, radius: usize, across: &mut Vec<bool>, out: &mut Vec<bool>) {
    across.clear();
    across.extend(labels.iter().map(|&l| l != 0));
    out.clear();
    out.extend_from_slice(across);
    for r in 0..h {
        let (src, dst) = (&out[r * w..(r + 1) * w], &mut across[r * w..(r + 1) * w]);
        for o in 1..=radius.min(w.saturating_sub(1)) {
            for (d, &s) in dst[o..].iter_mut().zip(&src[..w - o]) {
                *d |= s;
            }
            for (d, &s) in dst[..w - o].iter_mut().zip(&src[o..]) {
                *d |= s;
            }
        }
    }
    out.clear();
    out.extend_from_slice(across);
    for o in 1..=radius.min(h.saturating_sub(1)) {
        let n = (h - o) * w;
        for (d, &s) in out[o * w..].iter_mut().zip(&across[..n]) {
            *d |= s;
        }
        for (d, &s) in out[..n].iter_mut().zip(&across[o * w..]) {
            *d |= s;
        }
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
    open: &[u32],
    prepared: &[Prepared<'_>],
    maps: &FrameMaps,
    rays: &Rays,
    settings: &PropagateSettings,
) {
    let (w, h) = (out.width, out.height);
    let depth = &maps.depth.0.data;
    let (rel, abs) = (settings.depth_rel as f32, settings.depth_abs_m as f32);
    let mut fix = Vec::new();
    for &i in open {
        let i = i as usize;
        let (r, c) = row_col(i, w);
        {
            let (xs, ys) = rays.row(r);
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
    filled: &[u32],
    prepared: &[Prepared],
    maps: &FrameMaps,
    rays: &Rays,
    settings: &PropagateSettings,
) {
    let (w, h) = (out.width, out.height);
    let depth = &maps.depth.0.data;
    let (rel, abs) = (settings.depth_rel as f32, settings.depth_abs_m as f32);
    // The first depth looking from pixel `i` along `stride`, within `steps` (∞: none).
    let first = |i: usize, stride: isize, steps: usize| -> f32 {
        if steps >= HOLE_LOOK {
            // Away from the border: all four loads, then a select chain (which step first has
            // depth is unpredictable, so branching on it costs more than the loads).
            let at = |s: isize| depth[(i as isize + stride * s) as usize];
            let (z1, z2, z3, z4) = (at(1), at(2), at(3), at(4));
            let f = if z4 > 0.0 { z4 } else { f32::INFINITY };
            let f = if z3 > 0.0 { z3 } else { f };
            let f = if z2 > 0.0 { z2 } else { f };
            return if z1 > 0.0 { z1 } else { f };
        }
        (1..=steps as isize)
            .map(|s| depth[(i as isize + stride * s) as usize])
            .find(|&z| z > 0.0)
            .unwrap_or(f32::INFINITY)
    };
    let load = |i: usize| f32s(depth, i);
    // `first` for eight pixels in a row at once.
    let first8 = |i: usize, stride: isize| -> f32x8 {
        let at = |s: isize| load((i as isize + stride * s) as usize);
        let (z1, z2, z3, z4) = (at(1), at(2), at(3), at(4));
        let zero = f32x8::ZERO;
        let f = z4.simd_gt(zero).select(z4, f32x8::splat(f32::INFINITY));
        let f = z3.simd_gt(zero).select(z3, f);
        let f = z2.simd_gt(zero).select(z2, f);
        z1.simd_gt(zero).select(z1, f)
    };
    let look = HOLE_LOOK;
    let mut undo = Vec::new();
    let mut j = 0;
    while j < filled.len() {
        let i = filled[j] as usize;
        let (r, c) = row_col(i, w);
        // Eight consecutive filled pixels of one plane, away from the border (most of them).
        if j + 8 <= filled.len()
            && filled[j + 7] as usize == i + 7
            && r >= look
            && r + look < h
            && c >= look
            && c + 7 + look < w
            && out.labels[i] != 0
            && out.labels[i..i + 8].iter().all(|&l| l == out.labels[i])
        {
            let (xs, ys) = rays.row(r);
            let p = &prepared[out.labels[i] as usize - 1];
            let x = f32s(xs, c);
            let y = f32x8::new(std::array::from_fn(|k| ys.at(c + k)));
            let a = f32x8::splat(p.n[0]) * x + f32x8::splat(p.n[1]) * y + f32x8::splat(p.n[2]);
            let zp = f32x8::splat(-p.d) / a;
            let limit = zp - (f32x8::splat(rel) * zp + f32x8::splat(abs));
            let wi = w as isize;
            let one = f32x8::ONE;
            let count = |f: f32x8| f.simd_lt(limit).select(one, f32x8::ZERO);
            let nearer = count(first8(i, -1)) + count(first8(i, 1)) + count(first8(i, -wi)) + count(first8(i, wi));
            let mut undone = nearer.simd_ge(f32x8::splat(2.0)).to_bitmask();
            while undone != 0 {
                undo.push(i + undone.trailing_zeros() as usize);
                undone &= undone - 1;
            }
            j += 8;
            continue;
        }
        j += 1;
        let l = out.labels[i];
        if l == 0 || depth[i] > 0.0 {
            continue;
        }
        let (xs, ys) = rays.row(r);
        let p = &prepared[l as usize - 1];
        let a = p.n[0] * xs[c] + p.n[1] * ys.at(c) + p.n[2];
        let zp = -p.d / a;
        let limit = zp - (rel * zp + abs);
        let wi = w as isize;
        let nearer = (first(i, -1, c) < limit) as u32
            + (first(i, 1, w - 1 - c) < limit) as u32
            + (first(i, -wi, r) < limit) as u32
            + (first(i, wi, h - 1 - r) < limit) as u32;
        if nearer >= 2 {
            undo.push(i);
        }
    }
    for i in undo {
        let k = out.labels[i] as usize - 1;
        out.labels[i] = 0;
        out.inside[k] -= 1;
    }
    // Counted by runs of one label (see the claim pass).
    let (mut run_lab, mut run) = (0u8, 0usize);
    for &i in filled {
        let l = out.labels[i as usize];
        if l != run_lab {
            if run_lab != 0 {
                out.filled[run_lab as usize - 1] += run;
            }
            (run_lab, run) = (l, 0);
        }
        run += 1;
    }
    if run_lab != 0 {
        out.filled[run_lab as usize - 1] += run;
    }
}

/// Spreads claims over connected unclaimed pixels with depth that lie on the claiming plane, best
/// first: candidate (pixel, plane) steps are taken in order of their residual relative to the
/// tolerance, so where two planes could both grow into a region (a window recessed in its facade,
/// where both pass the depth test), each pixel goes to the plane that explains it better.
///
/// Growth starts from the unclaimed pixels `open` next to a claim. Whether a key frame saw a step's
/// point as another plane is asked only when the step is taken (most queued steps are overtaken by
/// a better one first), and a refusal is remembered per pixel.
#[allow(clippy::too_many_arguments)]
fn grow(
    out: &mut Claims,
    ext: &[u8],
    open: &[u32],
    bare: &[u32],
    colours: Option<&holes::Colours<'_>>,
    refused: &mut Vec<u8>,
    hole_grown: &mut Vec<u32>,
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
    let (rel, abs) = (settings.depth_rel as f32, settings.depth_abs_m as f32);
    // Residual / tolerance when pixel `i` passes plane `k`'s tests, all but the key frames' views.
    let cost = |i: usize, k: usize| -> Option<f32> {
        let z = depth[i];
        if !(z > 0.0 && z <= zmax) {
            return None;
        }
        let p = &prepared[k];
        let (r, c) = row_col(i, w);
        let (xs, ys) = rays.row(r);
        let (x, y) = (xs[c], ys.at(c));
        let a = p.n[0] * x + p.n[1] * y + p.n[2];
        if !(a < 0.0) {
            return None;
        }
        let zp = -p.d / a;
        let tol = rel * z + abs;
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
        Some(res / tol)
    };
    // A key frame of plane `k` saw pixel `i`'s point (at its depth, or the plane's where it has
    // none) and labelled it as another plane: not ours.
    let seen_as_other = |i: usize, k: usize| -> bool {
        if ext[i] as usize == k + 1 {
            return false;
        }
        let (r, c) = row_col(i, w);
        let (xs, ys) = rays.row(r);
        let p = &prepared[k];
        let z = if depth[i] > 0.0 { depth[i] } else { holes::plane_depth(p, rays, i, w).unwrap_or(0.0) };
        let xt = Vector3::new(xs[c] as f64, ys.at(c) as f64, 1.0) * z as f64;
        p.views.iter().any(|v| v.saw_as_other(&xt, &p.ids, settings))
    };
    // Steps into pixels without depth (see `holes`): their cost, and how many such steps in a row
    // led there.
    let tau = settings.fill_colour_max.clamp(0.0, 255.0) as u8;
    let max_run = settings.fill_run_px.min(255) as u8;
    let holes_on = colours.is_some() && tau > 0 && max_run > 0;
    let hole = |labels: &[u8], i: usize, lab: u8, from: usize| -> Option<f32> {
        let col = colours?;
        holes::hole_cost(labels, ext, prepared, rays, col, tau, zmax, w, i, lab, from)
    };
    // Per pixel: the label whose step was refused there (0 = none).
    zeroed(refused, w * h);
    // Min-heap of (cost, run, pixel, label) packed into one integer, which orders them by cost
    // with one comparison; costs are in [0, 2], so their bits order like the values.
    let pack = |cost: f32, run: u8, pixel: usize, lab: u8| -> u128 {
        (cost.to_bits() as u128) << 64 | (run as u128) << 56 | (pixel as u128) << 8 | lab as u128
    };
    let mut heap: BinaryHeap<Reverse<u128>> = BinaryHeap::new();
    if holes_on {
        for &j in bare {
            let j = j as usize;
            for n in holes::neighbours(j, w, h) {
                let lab = out.labels[n];
                if lab != 0 {
                    if let Some(e) = hole(&out.labels, j, lab, n) {
                        heap.push(Reverse(pack(e, 1, j, lab)));
                    }
                }
            }
        }
    }
    for &j in open {
        let j = j as usize;
        if !(depth[j] <= zmax) {
            continue;
        }
        let (r, c) = row_col(j, w);
        let labels = &out.labels;
        let near = [
            if c > 0 { labels[j - 1] } else { 0 },
            if c + 1 < w { labels[j + 1] } else { 0 },
            if r > 0 { labels[j - w] } else { 0 },
            if r + 1 < h { labels[j + w] } else { 0 },
        ];
        for (m, &lab) in near.iter().enumerate() {
            if lab != 0 && !near[..m].contains(&lab) {
                if let Some(e) = cost(j, lab as usize - 1) {
                    heap.push(Reverse(pack(e, 0, j, lab)));
                }
            }
        }
    }
    let labels = &mut out.labels;
    while let Some(Reverse(top)) = heap.pop() {
        let (j, lab) = (((top >> 8) as u64 & ((1 << 48) - 1)) as usize, top as u8);
        let run = (top >> 56) as u8;
        if labels[j] != 0 || refused[j] == lab {
            continue;
        }
        if seen_as_other(j, lab as usize - 1) {
            refused[j] = lab;
            continue;
        }
        labels[j] = lab;
        out.grown[lab as usize - 1] += 1;
        if run > 0 {
            out.hole_grown[lab as usize - 1] += 1;
            hole_grown.push(j as u32);
        }
        let (r, c) = row_col(j, w);
        let k = lab as usize - 1;
        let mut at = |i: usize| {
            if labels[i] == 0 && refused[i] != lab {
                if depth[i] > 0.0 {
                    if let Some(e) = cost(i, k) {
                        heap.push(Reverse(pack(e, 0, i, lab)));
                    }
                } else if holes_on && run < max_run {
                    if let Some(e) = hole(labels, i, lab, j) {
                        heap.push(Reverse(pack(e, run + 1, i, lab)));
                    }
                }
            }
        };
        if c > 0 {
            at(j - 1);
        }
        if c + 1 < w {
            at(j + 1);
        }
        if r > 0 {
            at(j - w);
        }
        if r + 1 < h {
            at(j + w);
        }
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
        for p in &prepared {
            // The moments are of the candidates' planes: a piece's pixels are not on them.
            if p.piece {
                continue;
            }
            let j = p.owner;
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    /// The eight-pixel claim pass gives every pixel what the one-pixel version gives it, for rows
    /// of either ray layout, spans of every length and start, holes, unknown normals and depths
    /// past the limit.
    #[test]
    fn eight_pixel_pass_matches_the_pixel_one() {
        let mut rng = Pcg64::seed_from_u64(7);
        let w = 61;
        for round in 0..400 {
            let xs: Vec<f32> = (0..w).map(|c| (c as f32 - 30.0) / 40.0).collect();
            let yr: Vec<f32> = (0..w).map(|_| rng.random_range(-0.4..0.6)).collect();
            let drow: Vec<f32> =
                (0..w).map(|_| if rng.random_bool(0.2) { 0.0 } else { rng.random_range(2.0..60.0) }).collect();
            let normals: Vec<Vec<f32>> =
                (0..3).map(|_| (0..w).map(|_| rng.random_range(-1.0..1.0)).collect()).collect();
            let with_normals = round % 3 != 0;
            let nrow = with_normals.then(|| (&normals[0][..], &normals[1][..], &normals[2][..]));
            let t = Tests { rel: 0.03, abs: 0.05, zmax: 50.0, fill: round % 2 == 0, cos2: 0.94 };
            let n = Vector3::new(rng.random_range(-0.3..0.3), rng.random_range(0.5..1.0), rng.random_range(-0.5..0.5))
                .normalize();
            let n = [n.x as f32, n.y as f32, n.z as f32];
            let d = rng.random_range(1.0..3.0f32);
            let per_pixel = round % 2 == 1;
            let ys = if per_pixel { RowY::PerPixel(&yr) } else { RowY::Const(yr[0]) };
            let c0 = rng.random_range(0..w);
            let c1 = rng.random_range(c0..=w);
            // Earlier planes' state: some pixels already claimed or nearer.
            let near0: Vec<f32> = (0..w)
                .map(|_| if rng.random_bool(0.5) { f32::INFINITY } else { rng.random_range(1.0..40.0) })
                .collect();
            let best0: Vec<f32> =
                (0..w).map(|_| if rng.random_bool(0.5) { f32::INFINITY } else { rng.random_range(0.0..0.5) }).collect();
            let (mut near, mut near_lab, mut best, mut best_lab) =
                (near0.clone(), vec![1u32; w], best0.clone(), vec![1u32; w]);
            let rows = Rows {
                xs: &xs,
                drow: &drow,
                nrow,
                near: &mut near,
                near_lab: &mut near_lab,
                best: &mut best,
                best_lab: &mut best_lab,
            };
            claim_span(rows, c0, c1, &ys, &n, d, 2, &t);
            let (mut near_p, mut near_lab_p, mut best_p, mut best_lab_p) = (near0, vec![1u32; w], best0, vec![1u32; w]);
            for c in c0..c1 {
                claim_pixel(
                    &xs,
                    &drow,
                    nrow,
                    &mut near_p,
                    &mut near_lab_p,
                    &mut best_p,
                    &mut best_lab_p,
                    c,
                    ys.at(c),
                    &n,
                    d,
                    2,
                    &t,
                );
            }
            assert_eq!(near_lab, near_lab_p, "round {round}: nearest extent");
            assert_eq!(best_lab, best_lab_p, "round {round}: claims");
            assert_eq!(near, near_p, "round {round}: nearest depths");
            assert_eq!(best, best_p, "round {round}: best residuals");
        }
    }
}
