//! The sequence's planes in the world frame (metres), built from the key frames: each labelled
//! region is fitted on its key frame, its polygons are lifted onto the fitted plane, and planes that
//! are one physical plane are merged — by plane id (ids are stable across label files) and, for
//! different ids from different key frames, by parameters and overlap.
use super::extent::{self, basis, ExtentPart, Span};
use super::keys::KeyFrameLabels;
use super::moments::Moments;
use super::rays::RayCache;
use super::refit::{self, RegionSamples};
use super::run::FrameMessage;
use super::source::{FrameMaps, FrameSource};
use super::PropagateSettings;
use crate::error::Result;
use crate::fit::{fit_region, FitSettings};
use crate::labels::raster::{labelled_planes_checked, rasterise_checked, LabelledPlane, Mask};
use crate::plane::Plane;
use nalgebra::Vector3;
use planeforge_colmap::{Camera, Pose};
use rayon::prelude::*;
use std::collections::BTreeMap;

/// How the key-frame fit of a plane went (first key frame that labelled it, or the merged sums).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct KeyFit {
    pub labelled: usize,
    pub kept: usize,
    pub inliers: usize,
    pub inlier_ratio: f64,
    pub rms_m: f64,
}

/// One world plane of the sequence.
#[derive(Clone, Debug)]
pub struct PlaneRecord {
    /// Global plane id (the smallest id among the labels merged into it).
    pub id: u32,
    pub class: String,
    /// World frame, metres.
    pub plane: Plane,
    pub extent: Vec<ExtentPart>,
    /// Key frames that labelled it.
    pub key_frames: Vec<usize>,
    /// Other label ids merged into this plane.
    pub aliases: Vec<u32>,
    /// Inlier moments (world frame) of the key-frame fits.
    pub moments: Moments,
    pub fit: KeyFit,
    /// In-plane frame: origin, two directions, and the extent's bounding box in it
    /// [u_min, u_max, v_min, v_max] (metres) — the bound for growth.
    pub origin: Vector3<f64>,
    pub u: Vector3<f64>,
    pub v: Vector3<f64>,
    pub bounds: [f64; 4],
}

impl PlaneRecord {
    /// Recomputes the in-plane frame and the extent's bounding box for the current plane.
    pub fn update_frame(&mut self) {
        let n = self.plane.n;
        let centre = self.moments.centroid().unwrap_or_else(|| -self.plane.d * n.into_inner());
        self.origin = centre - n.into_inner() * self.plane.signed_distance(&centre.into());
        let (u, v) = basis(&n);
        self.u = u;
        self.v = v;
        let mut b = [f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY];
        for part in &self.extent {
            for p in part.regions.iter().flatten() {
                let q = p - self.origin;
                let (a, c) = (q.dot(&u), q.dot(&v));
                b = [b[0].min(a), b[1].max(a), b[2].min(c), b[3].max(c)];
            }
        }
        self.bounds = b;
    }
}

/// A key frame as propagation keeps it: its camera at map size, and its labelled planes with the
/// index of the world plane each became (None when its fit failed).
#[derive(Clone, Debug)]
pub struct KeyEntry {
    pub frame: usize,
    pub camera: Camera,
    pub image_width: u32,
    pub image_height: u32,
    pub planes: Vec<(LabelledPlane, Option<usize>)>,
    /// Per plane id: which of its hole polygons are openings (see [`hole_openings`]).
    pub openings: BTreeMap<u32, Vec<bool>>,
    /// Per labelled plane id (and alias): its world plane in this key camera, once resolved.
    pub plane_of: BTreeMap<u32, Plane>,
    /// What the key frame saw, coarsely: the farthest valid depth of each block of pixels.
    pub seen: CoarseDepth,
}

/// What a key frame saw, per `block`×`block` block of its depth map: the nearest and farthest
/// valid depths (metres; `far` = 0 when none) — a point that projects into the block at a depth
/// between them (within the tolerance) was in view — and the plane id it labelled there
/// (`u32::MAX` = none).
#[derive(Clone, Debug, Default)]
pub struct CoarseDepth {
    pub block: usize,
    pub cols: usize,
    pub rows: usize,
    pub near: Vec<f32>,
    pub far: Vec<f32>,
    pub label: Vec<u32>,
    /// The plane id whose hole polygon covers the block (`u32::MAX` = none): the labeller cut it
    /// out of that plane (a window too small to label, a door of another plane).
    pub hole_of: Vec<u32>,
}

impl CoarseDepth {
    pub fn new(depth: &planeforge_colmap::DepthMap, block: usize) -> CoarseDepth {
        let (w, h) = (depth.width(), depth.height());
        let (cols, rows) = (w.div_ceil(block), h.div_ceil(block));
        let mut far = vec![0f32; cols * rows];
        let mut near = vec![f32::INFINITY; cols * rows];
        for r in 0..h {
            for c in 0..w {
                let z = depth.depth(r, c);
                if z > 0.0 {
                    let i = (r / block) * cols + c / block;
                    far[i] = far[i].max(z);
                    near[i] = near[i].min(z);
                }
            }
        }
        CoarseDepth {
            block,
            cols,
            rows,
            near,
            far,
            label: vec![u32::MAX; cols * rows],
            hole_of: vec![u32::MAX; cols * rows],
        }
    }

    /// Marks the blocks of a plane's hole polygons with its id.
    pub fn mark_holes(&mut self, holes: &Mask, plane_id: u32) {
        for r in 0..holes.height {
            for c in 0..holes.width {
                if holes.get(r, c) {
                    let (br, bc) = (r / self.block, c / self.block);
                    if br < self.rows && bc < self.cols {
                        self.hole_of[br * self.cols + bc] = plane_id;
                    }
                }
            }
        }
    }

    /// Marks the blocks of a labelled region with its plane id.
    pub fn mark(&mut self, mask: &Mask, plane_id: u32) {
        for r in 0..mask.height {
            for c in 0..mask.width {
                if mask.get(r, c) {
                    let (br, bc) = (r / self.block, c / self.block);
                    if br < self.rows && bc < self.cols {
                        self.label[br * self.cols + bc] = plane_id;
                    }
                }
            }
        }
    }

    /// Index of the block of map pixel (x, y), None outside.
    #[inline]
    pub fn block_of(&self, x: f64, y: f64) -> Option<usize> {
        if !(x >= 0.0 && y >= 0.0) {
            return None;
        }
        let (c, r) = (x as usize / self.block, y as usize / self.block);
        (c < self.cols && r < self.rows).then(|| r * self.cols + c)
    }
}

#[derive(Clone, Debug, Default)]
pub struct PlaneMap {
    pub planes: Vec<PlaneRecord>,
    /// In frame order.
    pub keys: Vec<KeyEntry>,
}

impl PlaneMap {
    pub fn key(&self, frame: usize) -> Option<&KeyEntry> {
        self.keys.iter().find(|k| k.frame == frame)
    }

    /// Indices of the world planes labelled in a key frame.
    pub fn planes_of_key(&self, frame: usize) -> Vec<usize> {
        let mut v: Vec<usize> =
            self.key(frame).map(|k| k.planes.iter().filter_map(|p| p.1).collect()).unwrap_or_default();
        v.sort_unstable();
        v.dedup();
        v
    }
}

/// One labelled plane after its key-frame fit.
struct KeyPlane {
    frame: usize,
    label: LabelledPlane,
    plane: Plane,
    part: ExtentPart,
    moments: Moments,
    fit: KeyFit,
    /// The region is one plane in the data (see [`PropagateSettings::min_inlier_ratio`]).
    reliable: bool,
}

fn fit_key_frame(
    source: &dyn FrameSource,
    key: &KeyFrameLabels,
    fit: &FitSettings,
    settings: &PropagateSettings,
    rays: &RayCache,
) -> (Option<(KeyEntry, Vec<KeyPlane>)>, Vec<FrameMessage>) {
    let info = &source.frames()[key.frame];
    let mut msgs = Vec::new();
    let msg = |m: String| FrameMessage::for_frame(key.frame, &info.name, m);
    let maps = match super::source::load_frame(source, key.frame, false, settings.normals_from_depth) {
        Ok(Some(m)) => m,
        Ok(None) => {
            msgs.push(msg(format!("key frame has no depth map; its labels ({}) are not used", key.path.display())));
            return (None, msgs);
        }
        Err(e) => {
            msgs.push(msg(format!("key frame maps could not be read: {e}; its labels are not used")));
            return (None, msgs);
        }
    };
    let rays = match rays.get(&maps.camera) {
        Ok(r) => r,
        Err(e) => {
            msgs.push(msg(format!("{e}; key frame not used")));
            return (None, msgs);
        }
    };
    let (w, h) = (maps.width(), maps.height());
    let (labelled, issues) = labelled_planes_checked(&key.file);
    for i in issues {
        msgs.push(msg(format!("{}: {i}", key.path.display())));
    }
    let (iw, ih) = (key.file.image_width, key.file.image_height);
    let (sx, sy) = (w as f64 / iw as f64, h as f64 / ih as f64);
    let world_from_cam = info.cam_from_world.inverse();
    let seen = CoarseDepth::new(&maps.depth, 2);
    let mut entry = KeyEntry {
        frame: key.frame,
        camera: maps.camera.clone(),
        image_width: iw,
        image_height: ih,
        planes: Vec::new(),
        openings: BTreeMap::new(),
        plane_of: BTreeMap::new(),
        seen,
    };
    let mut out = Vec::new();
    for lp in labelled {
        let (mask, issues) = rasterise_checked(&lp, iw, ih, w, h);
        for i in issues {
            msgs.push(msg(format!("{}: {i}", key.path.display())));
        }
        entry.seen.mark(&mask, lp.plane_id);
        if !lp.holes.is_empty() {
            let cut = LabelledPlane {
                plane_id: lp.plane_id,
                class: lp.class.clone(),
                regions: lp.holes.clone(),
                holes: Vec::new(),
            };
            entry.seen.mark_holes(&crate::labels::raster::rasterise(&cut, iw, ih, w, h), lp.plane_id);
        }
        if mask.count() == 0 {
            entry.planes.push((lp, None));
            continue;
        }
        let fitted = match fit_region(&mask, &maps.depth, maps.normals.as_ref(), &maps.camera, 1.0, fit) {
            Ok(f) => f,
            Err(e) => {
                // Not fitted here; the plane may still come from key frames where it fits, and
                // this key frame then offers it too (resolved by id after merging).
                msgs.push(msg(format!("plane {} ({}): not fitted in this key frame: {e}", lp.plane_id, lp.class)));
                entry.planes.push((lp, Some(usize::MAX)));
                continue;
            }
        };
        let plane_cam = fitted.plane_cam.facing_origin();
        let openings = hole_openings(&lp, (iw, ih), &maps, &rays, &plane_cam, settings);
        let part = match lift_part(
            &lp,
            &openings,
            key.frame,
            (sx, sy),
            &maps.camera,
            &info.cam_from_world,
            &plane_cam,
            fit.max_depth_m,
        ) {
            Ok(p) => p,
            Err(e) => {
                msgs.push(msg(format!("plane {}: {e}; dropped", lp.plane_id)));
                entry.planes.push((lp, None));
                continue;
            }
        };
        if part.regions.is_empty() {
            msgs.push(msg(format!(
                "plane {} ({}): its polygons lie beyond max_depth_m or behind the camera; dropped",
                lp.plane_id, lp.class
            )));
            entry.planes.push((lp, None));
            continue;
        }
        let foot = world_from_cam.rotation * (-plane_cam.d * plane_cam.n.into_inner()) + world_from_cam.translation;
        let samples = region_samples(&mask, &maps, &rays, fit.max_depth_m);
        let (plane_cam, moments, inliers) = refit::refit(&samples, &plane_cam, &world_from_cam, foot, settings);
        let plane = plane_cam.to_world(&info.cam_from_world);
        let kf = KeyFit {
            labelled: fitted.labelled,
            kept: samples.len(),
            inliers,
            inlier_ratio: if samples.is_empty() { 0.0 } else { inliers as f64 / samples.len() as f64 },
            rms_m: fitted.rms,
        };
        let support = if kf.labelled > 0 { kf.inliers as f64 / kf.labelled as f64 } else { 0.0 };
        let reliable = kf.inlier_ratio >= settings.min_inlier_ratio && support >= settings.min_support;
        if !reliable {
            msgs.push(msg(format!(
                "plane {} ({}): only {:.0} % of its pixels with depth ({:.0} % of its labelled pixels) lie on one \
                 plane; this key frame does not fit it",
                lp.plane_id,
                lp.class,
                100.0 * kf.inlier_ratio,
                100.0 * support
            )));
        }
        entry.openings.insert(lp.plane_id, openings);
        out.push(KeyPlane { frame: key.frame, label: lp.clone(), plane, part, moments, fit: kf, reliable });
        entry.planes.push((lp, Some(usize::MAX))); // resolved after merging
    }
    (Some((entry, out)), msgs)
}

/// Which hole polygons of a labelled plane are openings in it (a window or door cut out of a
/// facade) rather than something in front of it (a tree): the pixels with depth inside the hole
/// mostly lie on or behind the plane. An opening is cut out of the plane's whole extent, also
/// where another key frame's polygon (drawn when the opening was too small to cut) covers it; an
/// occluder only hides the plane from this key frame.
pub fn hole_openings(
    lp: &LabelledPlane,
    (iw, ih): (u32, u32),
    maps: &FrameMaps,
    rays: &super::rays::Rays,
    plane_cam: &Plane,
    settings: &PropagateSettings,
) -> Vec<bool> {
    let (w, h) = (maps.width(), maps.height());
    lp.holes
        .iter()
        .map(|hole| {
            let one = LabelledPlane {
                plane_id: lp.plane_id,
                class: String::new(),
                regions: vec![hole.clone()],
                holes: vec![],
            };
            let mask = crate::labels::raster::rasterise(&one, iw, ih, w, h);
            let (mut behind, mut front) = (0usize, 0usize);
            for r in 0..h.min(mask.height) {
                for c in 0..w.min(mask.width) {
                    let z = maps.depth.depth(r, c) as f64;
                    if !(mask.get(r, c) && z > 0.0) {
                        continue;
                    }
                    let Some(zp) = plane_cam.ray_depth(&rays.ray(r, c)) else { continue };
                    if z >= zp - settings.tolerance(z) {
                        behind += 1;
                    } else {
                        front += 1;
                    }
                }
            }
            behind > 0 && behind >= 2 * front
        })
        .collect()
}

/// A labelled plane's polygons (label-image coordinates, scaled by `scale` to the map) lifted onto
/// `plane_cam` in the key camera and moved into the world frame; `openings` flags the holes that
/// are openings.
#[allow(clippy::too_many_arguments)]
fn lift_part(
    lp: &LabelledPlane,
    openings: &[bool],
    key_frame: usize,
    scale: (f64, f64),
    camera: &Camera,
    cam_from_world: &Pose,
    plane_cam: &Plane,
    max_depth: f64,
) -> Result<ExtentPart> {
    let world_from_cam = cam_from_world.inverse();
    let lift = |polys: &[Vec<[f64; 2]>]| -> Result<Vec<Vec<Vector3<f64>>>> {
        let mut v = Vec::new();
        for p in polys {
            let scaled: Vec<[f64; 2]> = p.iter().map(|q| [q[0] * scale.0, q[1] * scale.1]).collect();
            let lifted = extent::lift_polygon(&scaled, camera, plane_cam, max_depth)?;
            if lifted.len() >= 3 {
                v.push(lifted.iter().map(|x| world_from_cam.rotation * x + world_from_cam.translation).collect());
            }
        }
        Ok(v)
    };
    let open: Vec<Vec<[f64; 2]>> = lp.holes.iter().zip(openings).filter(|(_, &o)| o).map(|(h, _)| h.clone()).collect();
    Ok(ExtentPart { key_frame, regions: lift(&lp.regions)?, holes: lift(&lp.holes)?, openings: lift(&open)? })
}

/// Lifts every plane's key-frame polygons again onto its current plane (after the plane was
/// refitted), so that extents lie exactly on the planes they bound.
pub fn relift(map: &mut PlaneMap, poses: &[Pose], max_depth: f64) {
    for key in map.keys.iter_mut() {
        key.plane_of.clear();
        for (lp, idx) in &key.planes {
            if let Some(rec) = idx.and_then(|i| map.planes.get(i)) {
                key.plane_of.insert(lp.plane_id, rec.plane.to_cam(&poses[key.frame]).facing_origin());
            }
        }
    }
    for p in map.planes.iter_mut() {
        let mut parts = Vec::new();
        for key in map.keys.iter().filter(|k| p.key_frames.contains(&k.frame)) {
            let pose = &poses[key.frame];
            let plane_cam = p.plane.to_cam(pose).facing_origin();
            let scale =
                (key.camera.width as f64 / key.image_width as f64, key.camera.height as f64 / key.image_height as f64);
            for (lp, idx) in &key.planes {
                if lp.plane_id != p.id && !p.aliases.contains(&lp.plane_id) || idx.is_none() {
                    continue;
                }
                let openings = key.openings.get(&lp.plane_id).map(Vec::as_slice).unwrap_or(&[]);
                match lift_part(lp, openings, key.frame, scale, &key.camera, pose, &plane_cam, max_depth) {
                    Ok(part) if !part.regions.is_empty() => parts.push(part),
                    _ => {}
                }
            }
        }
        // Keep the old extent when the new plane no longer meets the key rays in front.
        if !parts.is_empty() {
            p.extent = parts;
        }
        p.update_frame();
    }
}

/// The labelled pixels with depth in (0, max_depth] as camera-frame points with their normals.
pub fn region_samples(mask: &Mask, maps: &FrameMaps, rays: &super::rays::Rays, max_depth: f64) -> RegionSamples {
    let mut s = RegionSamples::default();
    for r in 0..maps.height().min(mask.height) {
        for c in 0..maps.width().min(mask.width) {
            if !mask.get(r, c) {
                continue;
            }
            let z = maps.depth.depth(r, c) as f64;
            if z > 0.0 && z <= max_depth {
                s.push(rays.ray(r, c) * z, maps.normals.as_ref().map(|n| n.normal(r, c)));
            }
        }
    }
    s
}

/// Angle between two planes' normals (orientation ignored), degrees.
pub fn angle_deg(a: &Plane, b: &Plane) -> f64 {
    a.n.dot(&b.n).abs().min(1.0).acos().to_degrees()
}

/// Builds the plane map from the key frames (in parallel). Messages name the frame and plane.
pub fn build(
    source: &dyn FrameSource,
    keys: &[KeyFrameLabels],
    fit: &FitSettings,
    settings: &PropagateSettings,
    rays: &RayCache,
) -> (PlaneMap, Vec<FrameMessage>) {
    let results: Vec<_> = keys.par_iter().map(|k| fit_key_frame(source, k, fit, settings, rays)).collect();
    let mut messages = Vec::new();
    let mut entries = Vec::new();
    let mut key_planes = Vec::new();
    for (r, m) in results {
        messages.extend(m);
        if let Some((e, p)) = r {
            entries.push(e);
            key_planes.extend(p);
        }
    }
    let frames = source.frames();
    // 1. Same id → same plane.
    let mut groups: BTreeMap<u32, Vec<KeyPlane>> = BTreeMap::new();
    for kp in key_planes {
        groups.entry(kp.label.plane_id).or_default().push(kp);
    }
    let mut records: Vec<PlaneRecord> = Vec::new();
    let mut dropped: Vec<u32> = Vec::new();
    for (id, group) in groups {
        // Parameters come from the key frames where the region is one plane; the others still
        // contribute their polygons to the extent.
        // Among the reliable fits, the one with most inliers is the reference; fits that disagree
        // with it (one key frame saw something else there) do not set the parameters.
        let reference = group.iter().filter(|k| k.reliable).max_by_key(|k| k.fit.inliers).map(|k| (k.plane, k.frame));
        let mut group = group;
        if let Some((rp, rf)) = reference {
            for kp in group.iter_mut().filter(|k| k.reliable) {
                let angle = angle_deg(&kp.plane, &rp);
                let centre = kp.moments.centroid().unwrap_or_default();
                let range = (centre - frames[kp.frame].cam_from_world.center().coords).norm();
                let off = rp.signed_distance(&centre.into()).abs();
                if angle > settings.consensus_max_deg || off > settings.tolerance(range) {
                    messages.push(FrameMessage::for_frame(
                        kp.frame,
                        &frames[kp.frame].name,
                        format!(
                            "plane {id}: this key frame's fit differs from the one in {} by {angle:.1}° and {off:.2} m; \
                             not used for its parameters",
                            frames[rf].name
                        ),
                    ));
                    kp.reliable = false;
                }
            }
        }
        let Some(first) = group.iter().find(|k| k.reliable) else {
            messages.push(FrameMessage::general(format!(
                "plane {id} ({}): no key frame fits it reliably; dropped",
                group[0].label.class
            )));
            dropped.push(id);
            continue;
        };
        let mut rec = PlaneRecord {
            id,
            class: first.label.class.clone(),
            plane: first.plane,
            extent: Vec::new(),
            key_frames: Vec::new(),
            aliases: Vec::new(),
            moments: Moments::new(first.moments.origin()),
            fit: first.fit.clone(),
            origin: Vector3::zeros(),
            u: Vector3::zeros(),
            v: Vector3::zeros(),
            bounds: [0.0; 4],
        };
        for kp in &group {
            if kp.label.class != rec.class {
                messages.push(FrameMessage::for_frame(
                    kp.frame,
                    &frames[kp.frame].name,
                    format!(
                        "plane {id}: class {:?} differs from {:?} in {}",
                        kp.label.class, rec.class, frames[first.frame].name
                    ),
                ));
            }
            if kp.reliable {
                rec.moments.merge(&kp.moments);
            }
            rec.extent.push(kp.part.clone());
            rec.key_frames.push(kp.frame);
        }
        rec.fit = sum_fits(group.iter().filter(|k| k.reliable).map(|k| &k.fit));
        records.push(rec);
    }
    for e in &mut entries {
        for (lp, idx) in &mut e.planes {
            if dropped.contains(&lp.plane_id) {
                *idx = None;
            }
        }
    }
    // 2. Different ids from different key frames that are the same physical plane.
    let cams: BTreeMap<usize, (Camera, Pose)> =
        entries.iter().map(|e| (e.frame, (e.camera.clone(), frames[e.frame].cam_from_world))).collect();
    let mut parent: Vec<usize> = (0..records.len()).collect();
    fn find(p: &mut Vec<usize>, i: usize) -> usize {
        let mut r = i;
        while p[r] != r {
            r = p[r];
        }
        let mut k = i;
        while p[k] != r {
            let next = p[k];
            p[k] = r;
            k = next;
        }
        r
    }
    for i in 0..records.len() {
        for j in i + 1..records.len() {
            let (a, b) = (&records[i], &records[j]);
            if a.key_frames.iter().any(|k| b.key_frames.contains(k)) {
                continue; // a person told them apart in one key frame
            }
            if a.class != b.class {
                // A door and the facade it is set into, or a window and a door of one wall, are
                // parallel and, seen from far, within the depth tolerance of each other; a person
                // who gave them different classes told them apart.
                continue;
            }
            if angle_deg(&a.plane, &b.plane) > settings.merge_max_deg {
                continue;
            }
            if !same_offset(a, b, &cams, settings) || !overlapping(a, b, &cams, settings) {
                continue;
            }
            let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
            if ri != rj {
                let (lo, hi) = if records[ri].id <= records[rj].id { (ri, rj) } else { (rj, ri) };
                parent[hi] = lo;
            }
        }
    }
    let mut merged: BTreeMap<usize, PlaneRecord> = BTreeMap::new();
    for (i, rec) in records.into_iter().enumerate() {
        let root = find(&mut parent, i);
        match merged.get_mut(&root) {
            None => {
                merged.insert(root, rec);
            }
            Some(target) => {
                messages.push(FrameMessage::general(format!(
                    "plane {} ({}) is the same physical plane as plane {} ({}): merged",
                    rec.id, rec.class, target.id, target.class
                )));
                target.aliases.push(rec.id);
                target.aliases.extend(rec.aliases.iter().copied());
                target.moments.merge(&rec.moments);
                target.extent.extend(rec.extent);
                target.key_frames.extend(rec.key_frames);
                target.fit = sum_fits([&target.fit, &rec.fit].into_iter());
            }
        }
    }
    let mut planes: Vec<PlaneRecord> = merged.into_values().collect();
    planes.sort_by_key(|p| p.id);
    for p in &mut planes {
        p.key_frames.sort_unstable();
        p.key_frames.dedup();
        if let Some(fitted) = p.moments.plane() {
            // Keep the orientation of the key-frame fit.
            p.plane = if fitted.n.dot(&p.plane.n) < 0.0 { Plane { n: -fitted.n, d: -fitted.d } } else { fitted };
        }
        p.update_frame();
    }
    // Resolve each key-frame label to the world plane it became.
    let index: BTreeMap<u32, usize> = planes
        .iter()
        .enumerate()
        .flat_map(|(i, p)| std::iter::once(p.id).chain(p.aliases.iter().copied()).map(move |id| (id, i)))
        .collect();
    let index_of = |id: u32| index.get(&id).copied();
    for e in &mut entries {
        for (lp, idx) in &mut e.planes {
            if idx.is_some() {
                *idx = index_of(lp.plane_id);
                if let Some(i) = *idx {
                    if !planes[i].key_frames.contains(&e.frame) {
                        planes[i].key_frames.push(e.frame);
                        planes[i].key_frames.sort_unstable();
                    }
                }
            }
        }
    }
    entries.sort_by_key(|e| e.frame);
    let mut map = PlaneMap { planes, keys: entries };
    let poses: Vec<Pose> = frames.iter().map(|f| f.cam_from_world).collect();
    relift(&mut map, &poses, fit.max_depth_m);
    (map, messages)
}

fn sum_fits<'a>(fits: impl Iterator<Item = &'a KeyFit>) -> KeyFit {
    let mut s = KeyFit::default();
    let mut sq = 0.0;
    for f in fits {
        s.labelled += f.labelled;
        s.kept += f.kept;
        s.inliers += f.inliers;
        sq += f.rms_m * f.rms_m * f.inliers as f64;
    }
    s.inlier_ratio = if s.kept > 0 { s.inliers as f64 / s.kept as f64 } else { 0.0 };
    s.rms_m = if s.inliers > 0 { (sq / s.inliers as f64).sqrt() } else { 0.0 };
    s
}

/// Each plane's support centroid lies on the other plane within the depth tolerance at the
/// distance it is seen from.
fn same_offset(
    a: &PlaneRecord,
    b: &PlaneRecord,
    cams: &BTreeMap<usize, (Camera, Pose)>,
    s: &PropagateSettings,
) -> bool {
    let check = |x: &PlaneRecord, y: &PlaneRecord| -> bool {
        let Some(c) = x.moments.centroid() else { return false };
        let Some((_, pose)) = x.key_frames.first().and_then(|k| cams.get(k)) else { return false };
        let range = (c - pose.center().coords).norm();
        y.plane.signed_distance(&c.into()).abs() <= s.tolerance(range)
    };
    check(a, b) && check(b, a)
}

/// The extents overlap by at least `merge_min_overlap` of the smaller one, seen from a key frame
/// of `b`.
fn overlapping(
    a: &PlaneRecord,
    b: &PlaneRecord,
    cams: &BTreeMap<usize, (Camera, Pose)>,
    s: &PropagateSettings,
) -> bool {
    for k in &b.key_frames {
        let Some((camera, pose)) = cams.get(k) else { continue };
        let sa: Vec<Span> = match extent::project_extent(&a.extent, pose, camera, s.near_m) {
            Ok(v) => v,
            Err(_) => continue,
        };
        let sb = match extent::project_extent(&b.extent, pose, camera, s.near_m) {
            Ok(v) => v,
            Err(_) => continue,
        };
        let smaller = extent::area(&sa).min(extent::area(&sb));
        if smaller > 0 && extent::intersection_area(&sa, &sb) as f64 >= s.merge_min_overlap * smaller as f64 {
            return true;
        }
    }
    false
}
