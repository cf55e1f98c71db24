//! The sequence's planes in the world frame (metres), built from the key frames: each labelled
//! region is fitted on its key frame, its polygons are lifted onto the fitted plane, and planes that
//! are one physical plane are merged — by plane id (ids are stable across label files) and, for
//! different ids from different key frames, by parameters and overlap.
use super::evidence::{self, FitSource, Points};
use super::extent::{self, basis, ExtentPart, Span};
use super::keys::KeyFrameLabels;
use super::moments::Moments;
use super::rays::RayCache;
use super::refit::{self, RegionSamples};
use super::run::FrameMessage;
use super::source::{FrameMaps, FrameSource};
use super::PropagateSettings;
use crate::error::Result;
use crate::fit::{fit_points, region_points, FitSettings};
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
    /// Further planes of the labelled surface where it is not one plane (world frame; see
    /// [`super::pieces`]): they claim pixels under this plane's id.
    pub pieces: Vec<Plane>,
    pub extent: Vec<ExtentPart>,
    /// Key frames that labelled it.
    pub key_frames: Vec<usize>,
    /// Other label ids merged into this plane.
    pub aliases: Vec<u32>,
    /// Inlier moments (world frame) of the key-frame fits.
    pub moments: Moments,
    pub fit: KeyFit,
    /// Where its parameters came from, and from which key frames.
    pub source: FitSource,
    pub source_frames: Vec<usize>,
    /// The two in words for the records, e.g. "depth in 000010, 000020".
    pub fit_note: String,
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
    /// The key frame's own fit (meaningful when `fitted`), and the pieces of the surface it leaves
    /// (world frame).
    plane: Plane,
    pieces: Vec<Plane>,
    fitted: bool,
    part: ExtentPart,
    moments: Moments,
    fit: KeyFit,
    /// The region is one plane in the data (see [`PropagateSettings::min_inlier_ratio`]).
    reliable: bool,
    /// Why the key frame's depth did not give the plane, for the message when nothing else does.
    failure: Option<String>,
    /// What else there is: sparse points inside the polygons and the pixels with depth (world).
    sparse: Points,
    depth: Points,
    /// Labelled pixels, and those with depth beyond `max_depth_m`.
    labelled: usize,
    far: usize,
    /// Camera-frame points with depth inside each hole polygon (to tell openings once the plane
    /// is known).
    holes: Vec<Vec<Vector3<f64>>>,
}

/// At most this many of a region's depth pixels are kept as evidence for the later fits.
const MAX_EVIDENCE: usize = 4096;

/// A fitted plane whose distance from the camera is less than this fraction of the distance of
/// its points is seen edge-on (within 0.6° of grazing): a degenerate fit.
const MIN_INCIDENCE: f64 = 0.01;

/// A plane mostly beyond `max_depth_m` is fitted from its depth up to this many times farther.
const FAR_EVIDENCE: f64 = 3.0;

/// Polygons are lifted onto their plane up to this many times `max_depth_m` from the key camera: a
/// frame that moves towards a plane sees nearer than the limit what its key frame saw beyond it
/// (claims stop at the limit in every frame).
pub const LIFT_FACTOR: f64 = 3.0;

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
    // Sparse observations are in the camera's image pixels.
    let sparse_scale = (w as f64 / info.image_width.max(1) as f64, h as f64 / info.image_height.max(1) as f64);
    let observations = source.sparse(key.frame);
    let world_from_cam = info.cam_from_world.inverse();
    let centre = info.cam_from_world.center().coords;
    let to_world = |x: &Vector3<f64>| world_from_cam.rotation * x + world_from_cam.translation;
    let classic = settings.method == super::Method::Classic;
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
        // The depth limit removes far pixels from the output, not the evidence of a plane: a plane
        // seen mostly beyond it is fitted from all its depth (noisier, but its few near pixels may
        // be a nearer surface's depth bled over its edge), and keeps only its near part.
        let mut pts = region_points(&mask, &maps.depth, maps.normals.as_ref(), &maps.camera, 1.0, fit);
        let mut fit_limit = fit.max_depth_m;
        if !classic && (pts.points.len() < fit.min_points.max(3) || 4 * pts.points.len() < pts.with_depth) {
            fit_limit = fit.max_depth_m * FAR_EVIDENCE;
            let far = pts.far;
            let wide = FitSettings { max_depth_m: fit_limit, ..fit.clone() };
            pts = region_points(&mask, &maps.depth, maps.normals.as_ref(), &maps.camera, 1.0, &wide);
            pts.far = far;
        }
        let mut kp = KeyPlane {
            frame: key.frame,
            label: lp.clone(),
            plane: Plane { n: nalgebra::Unit::new_unchecked(Vector3::z()), d: 0.0 },
            pieces: Vec::new(),
            fitted: false,
            part: ExtentPart { key_frame: key.frame, ..ExtentPart::default() },
            moments: Moments::new(centre),
            fit: KeyFit { labelled: pts.labelled, ..KeyFit::default() },
            reliable: false,
            failure: None,
            sparse: Points::default(),
            depth: Points::default(),
            labelled: pts.labelled,
            far: pts.far,
            holes: hole_points(&lp, (iw, ih), &maps, &rays),
        };
        let tol = |x: &Vector3<f64>| settings.tolerance(x.norm());
        for x in evidence::sparse_in_mask(&observations, &mask, sparse_scale, fit.max_depth_m) {
            kp.sparse.push(to_world(&x), tol(&x));
        }
        for x in pts.points.iter().step_by(pts.points.len().div_ceil(MAX_EVIDENCE).max(1)) {
            kp.depth.push(to_world(x), tol(x));
        }
        let fitted = match fit_points(&pts, w, h, fit, classic) {
            Ok(f) => f,
            Err(e) => {
                // Not fitted from this key frame's depth; other key frames, the sparse points or
                // the class may still give the plane (resolved by id after all key frames).
                kp.failure = Some(e.to_string());
                out.push(kp);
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
            kp.failure = Some("its polygons lie beyond max_depth_m or behind the camera on its fitted plane".into());
            out.push(kp);
            entry.planes.push((lp, Some(usize::MAX)));
            continue;
        }
        let foot = world_from_cam.rotation * (-plane_cam.d * plane_cam.n.into_inner()) + world_from_cam.translation;
        let samples = region_samples(&mask, &maps, &rays, fit_limit);
        let (plane_cam, moments, inliers) = refit::refit(&samples, &plane_cam, &world_from_cam, foot, settings);
        let plane = plane_cam.to_world(&info.cam_from_world);
        if !classic && super::pieces::BENDS.contains(&lp.class.as_str()) {
            kp.pieces = super::pieces::surface_pieces(&samples, &plane_cam, settings, fit.seed)
                .iter()
                .map(|p| p.to_world(&info.cam_from_world))
                .collect();
            if !kp.pieces.is_empty() {
                msgs.push(msg(format!(
                    "plane {}: its labelled pixels with depth lie on {} planes; the further ones claim under its id",
                    lp.plane_id,
                    1 + kp.pieces.len()
                )));
            }
        }
        let kf = KeyFit {
            labelled: fitted.labelled,
            kept: samples.len(),
            inliers,
            inlier_ratio: if samples.is_empty() { 0.0 } else { inliers as f64 / samples.len() as f64 },
            rms_m: fitted.rms,
        };
        // Support is counted over the labelled pixels that are not known to lie beyond the limit.
        let near_labelled = kf.labelled.saturating_sub(pts.far).max(1);
        let support = kf.inliers as f64 / near_labelled as f64;
        let mut reliable = kf.inlier_ratio >= settings.min_inlier_ratio && support >= settings.min_support;
        // A plane (nearly) through the camera contains the viewing rays: noisy depth along a far
        // region's rays fits it whatever the surface is. A labelled area is not seen edge-on.
        let range = moments.centroid().map_or(0.0, |c| (c - centre).norm());
        let edge_on = range > 0.0 && plane_cam.d.abs() < MIN_INCIDENCE * range;
        // The sparse points inside the polygons vote too: a depth fit most of them disagree with
        // fitted something else (depth bled over from a nearer surface, a grazing-angle smear).
        let agree = kp.sparse.inliers(&plane).len();
        if reliable && edge_on {
            reliable = false;
            kp.failure = Some(format!(
                "its depth gives a plane seen edge-on ({:.2} m from the camera at {range:.0} m): noise along its rays",
                plane_cam.d.abs()
            ));
        } else if reliable && kp.sparse.len() >= 2 * evidence::MIN_SPARSE && 2 * agree < kp.sparse.len() {
            reliable = false;
            kp.failure = Some(format!(
                "its depth gives a plane that only {agree} of the {} sparse points inside it lie on",
                kp.sparse.len()
            ));
        } else if !reliable {
            kp.failure = Some(format!(
                "only {:.0} % of its pixels with depth ({:.0} % of its labelled pixels) lie on one plane",
                100.0 * kf.inlier_ratio,
                100.0 * support
            ));
        }
        entry.openings.insert(lp.plane_id, openings);
        kp.plane = plane;
        kp.fitted = true;
        kp.part = part;
        kp.moments = moments;
        kp.fit = kf;
        kp.reliable = reliable;
        out.push(kp);
        entry.planes.push((lp, Some(usize::MAX))); // resolved after merging
    }
    (Some((entry, out)), msgs)
}

/// The camera-frame points with depth inside each hole polygon of a labelled plane.
fn hole_points(
    lp: &LabelledPlane,
    (iw, ih): (u32, u32),
    maps: &FrameMaps,
    rays: &super::rays::Rays,
) -> Vec<Vec<Vector3<f64>>> {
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
            let mut v = Vec::new();
            for r in 0..h.min(mask.height) {
                for c in 0..w.min(mask.width) {
                    let z = maps.depth.depth(r, c) as f64;
                    if mask.get(r, c) && z > 0.0 {
                        v.push(rays.ray(r, c) * z);
                    }
                }
            }
            v
        })
        .collect()
}

/// [`hole_openings`] from the points of [`hole_points`].
fn openings_of(holes: &[Vec<Vector3<f64>>], plane_cam: &Plane, settings: &PropagateSettings) -> Vec<bool> {
    holes
        .iter()
        .map(|pts| {
            let (mut behind, mut front) = (0usize, 0usize);
            for x in pts {
                let Some(zp) = plane_cam.ray_depth(&(x / x.z)) else { continue };
                if x.z >= zp - settings.tolerance(x.z) {
                    behind += 1;
                } else {
                    front += 1;
                }
            }
            behind > 0 && behind >= 2 * front
        })
        .collect()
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
            let lifted = extent::lift_polygon(&scaled, camera, plane_cam, max_depth * LIFT_FACTOR)?;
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
    let mut key_planes: Vec<KeyPlane> = Vec::new();
    for (r, m) in results {
        messages.extend(m);
        if let Some((e, p)) = r {
            entries.push(e);
            key_planes.extend(p);
        }
    }
    let frames = source.frames();
    // 0. A fit its class rules out (a "facade" leaning 50°, a "sidewalk" facing the camera: depth
    // from something else) does not set the plane's parameters.
    if settings.class_prior_max_deg > 0.0 {
        let road = key_planes.iter().filter(|k| k.reliable && k.label.class == "road").max_by_key(|k| k.fit.inliers);
        if let Some(up) = road.map(|k| k.plane.n) {
            for kp in key_planes.iter_mut().filter(|k| k.reliable) {
                let Some(prior) = evidence::class_prior(&kp.label.class) else { continue };
                let tilt = kp.plane.n.dot(&up).abs().min(1.0).acos().to_degrees();
                let (off, what) = match prior {
                    FitSource::HorizontalPrior => (tilt, "the road"),
                    _ => (90.0 - tilt, "vertical"),
                };
                if off > settings.class_prior_max_deg {
                    kp.reliable = false;
                    kp.failure = Some(format!(
                        "its depth gives a plane {off:.0}° off {what}, which a {} is not",
                        kp.label.class
                    ));
                }
            }
        }
    }
    // 1. Same id → same plane.
    let mut groups: BTreeMap<u32, Vec<KeyPlane>> = BTreeMap::new();
    for kp in key_planes {
        groups.entry(kp.label.plane_id).or_default().push(kp);
    }
    let mut records: Vec<PlaneRecord> = Vec::new();
    let mut dropped: Vec<u32> = Vec::new();
    let mut unresolved: Vec<(u32, Vec<KeyPlane>)> = Vec::new();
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
            unresolved.push((id, group));
            continue;
        };
        let mut rec = PlaneRecord {
            id,
            class: first.label.class.clone(),
            plane: first.plane,
            pieces: Vec::new(),
            extent: Vec::new(),
            key_frames: Vec::new(),
            aliases: Vec::new(),
            moments: Moments::new(first.moments.origin()),
            fit: first.fit.clone(),
            source: FitSource::Depth,
            source_frames: group.iter().filter(|k| k.reliable).map(|k| k.frame).collect(),
            fit_note: String::new(),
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
                rec.pieces.extend(&kp.pieces);
            }
            rec.extent.push(kp.part.clone());
            rec.key_frames.push(kp.frame);
        }
        rec.fit = sum_fits(group.iter().filter(|k| k.reliable).map(|k| &k.fit));
        records.push(rec);
    }
    // 1b. Planes no key frame's depth gives: from the sparse points inside their polygons, else
    // from their class (vertical, or parallel to the road) and the few points they have.
    let up = road_normal(&records);
    for (id, mut group) in unresolved {
        let class = group[0].label.class.clone();
        // Each key camera with the median distance of the points it gave.
        let views: Vec<(Vector3<f64>, f64)> = group
            .iter()
            .map(|k| {
                let c = frames[k.frame].cam_from_world.center().coords;
                let mut d: Vec<f64> = k.sparse.points.iter().chain(&k.depth.points).map(|x| (x - c).norm()).collect();
                (c, median_of(&mut d))
            })
            .collect();
        match fit_from_evidence(&group, &class, up.as_ref(), &views, fit.seed) {
            Some((plane, source, kf, moments)) => {
                if source.is_prior() {
                    messages.push(FrameMessage::general(format!(
                        "plane {id} ({class}): {}; fitted from its class ({}) and {} point(s); check it",
                        why_not(&group, frames),
                        source.as_str(),
                        kf.inliers
                    )));
                }
                let mut rec = PlaneRecord {
                    id,
                    class: class.clone(),
                    plane,
                    pieces: Vec::new(),
                    extent: Vec::new(),
                    key_frames: Vec::new(),
                    aliases: Vec::new(),
                    moments,
                    fit: kf,
                    source,
                    source_frames: group.iter().map(|k| k.frame).collect(),
                    fit_note: String::new(),
                    origin: Vector3::zeros(),
                    u: Vector3::zeros(),
                    v: Vector3::zeros(),
                    bounds: [0.0; 4],
                };
                for kp in &mut group {
                    let pose = &frames[kp.frame].cam_from_world;
                    let plane_cam = plane.to_cam(pose).facing_origin();
                    let openings = openings_of(&kp.holes, &plane_cam, settings);
                    if let Some(e) = entries.iter_mut().find(|e| e.frame == kp.frame) {
                        let scale = (
                            e.camera.width as f64 / e.image_width as f64,
                            e.camera.height as f64 / e.image_height as f64,
                        );
                        if let Ok(part) = lift_part(
                            &kp.label,
                            &openings,
                            kp.frame,
                            scale,
                            &e.camera,
                            pose,
                            &plane_cam,
                            fit.max_depth_m,
                        ) {
                            rec.extent.push(part);
                        }
                        e.openings.insert(id, openings);
                    }
                    rec.key_frames.push(kp.frame);
                }
                records.push(rec);
            }
            None => {
                messages.push(FrameMessage::general(format!(
                    "plane {id} ({class}) cannot be fitted: {}; {}",
                    why_not(&group, frames),
                    what_to_do(&group, frames, fit.max_depth_m)
                )));
                dropped.push(id);
            }
        }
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
                target.pieces.extend(rec.pieces);
                target.extent.extend(rec.extent);
                target.key_frames.extend(rec.key_frames);
                target.fit = sum_fits([&target.fit, &rec.fit].into_iter());
                if target.source.is_prior() && !rec.source.is_prior() {
                    target.source = rec.source;
                }
                target.source_frames.extend(rec.source_frames);
            }
        }
    }
    let mut planes: Vec<PlaneRecord> = merged.into_values().collect();
    planes.sort_by_key(|p| p.id);
    for p in &mut planes {
        p.key_frames.sort_unstable();
        p.key_frames.dedup();
        p.source_frames.sort_unstable();
        p.source_frames.dedup();
        let stems: Vec<&str> = p.source_frames.iter().map(|&k| frames[k].stem.as_str()).collect();
        p.fit_note = format!("{} in {}", p.source.as_str(), stems.join(", "));
        // A plane from a class prior keeps its constrained normal (its few points would give any).
        if let Some(fitted) = p.moments.plane().filter(|_| !p.source.is_prior()) {
            // Keep the orientation of the key-frame fit.
            p.plane = if fitted.n.dot(&p.plane.n) < 0.0 { Plane { n: -fitted.n, d: -fitted.d } } else { fitted };
        }
        p.pieces = super::pieces::distinct(&p.plane, &p.pieces);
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

/// The world normal of the best-supported road plane (the reference of the class priors).
fn road_normal(records: &[PlaneRecord]) -> Option<nalgebra::Unit<Vector3<f64>>> {
    records.iter().filter(|r| r.class == "road").max_by_key(|r| r.fit.inliers).map(|r| r.plane.n)
}

/// A plane from what its key frames have besides a reliable depth fit: RANSAC over the sparse
/// points inside its polygons when they pin a plane down; else its class prior over the sparse
/// points and the pixels with depth. Returns the plane, where it came from, its fit statistics
/// and the moments of its inliers.
fn fit_from_evidence(
    group: &[KeyPlane],
    class: &str,
    up: Option<&nalgebra::Unit<Vector3<f64>>>,
    views: &evidence::Viewpoints,
    seed: u64,
) -> Option<(Plane, FitSource, KeyFit, Moments)> {
    let mut sparse = Points::default();
    let mut all = Points::default();
    for kp in group {
        sparse.extend(&kp.sparse);
    }
    all.extend(&sparse);
    for kp in group {
        all.extend(&kp.depth);
    }
    let labelled: usize = group.iter().map(|k| k.labelled).sum();
    let mut chosen = None;
    if sparse.len() >= evidence::MIN_SPARSE {
        if let Some(f) = evidence::fit_free(&sparse, seed) {
            if f.inliers.len() >= evidence::MIN_SPARSE
                && 2 * f.inliers.len() >= sparse.len()
                && evidence::well_conditioned(&sparse, &f, 2.0)
                && !evidence::edge_on(&f.plane, views, MIN_INCIDENCE)
            {
                chosen = Some((f.plane, FitSource::SparsePoints));
            }
        }
    }
    if chosen.is_none() {
        let prior = evidence::class_prior(class);
        let fitted = match (prior, up) {
            (Some(FitSource::HorizontalPrior), Some(up)) => evidence::fit_with_normal(&all, up),
            (Some(FitSource::VerticalPrior), Some(up)) => evidence::fit_vertical(&all, up, views, MIN_INCIDENCE, seed),
            _ => None,
        };
        // Two points fix a vertical plane and one a horizontal one; ask for a few more.
        if let (Some(f), Some(p)) = (fitted, prior) {
            if f.inliers.len() >= 3 && !evidence::edge_on(&f.plane, views, MIN_INCIDENCE) {
                chosen = Some((f.plane, p));
            }
        }
    }
    let (plane, source) = chosen?;
    // Statistics and moments over every point the plane explains.
    let inliers = all.inliers(&plane);
    let centre = inliers.iter().map(|&i| all.points[i]).sum::<Vector3<f64>>() / inliers.len().max(1) as f64;
    let mut moments = Moments::new(centre);
    let mut sq = 0.0;
    for &i in &inliers {
        let sigma = all.tolerances[i] / 3.0;
        moments.add(&all.points[i], 1.0 / (sigma * sigma));
        sq += plane.signed_distance(&all.points[i].into()).powi(2);
    }
    let kf = KeyFit {
        labelled,
        kept: all.len(),
        inliers: inliers.len(),
        inlier_ratio: inliers.len() as f64 / all.len().max(1) as f64,
        rms_m: (sq / inliers.len().max(1) as f64).sqrt(),
    };
    Some((plane, source, kf, moments))
}

/// The median of `v` (0 when empty).
fn median_of(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    v.select_nth_unstable_by(mid, f64::total_cmp);
    v[mid]
}

/// Why a plane's key frames did not fit it, in one clause.
fn why_not(group: &[KeyPlane], frames: &[super::source::FrameInfo]) -> String {
    let names: Vec<&str> = group.iter().map(|k| frames[k.frame].stem.as_str()).collect();
    let depth: usize = group.iter().map(|k| k.depth.len()).sum();
    let sparse: usize = group.iter().map(|k| k.sparse.len()).sum();
    let reason = group.iter().find_map(|k| k.failure.clone()).unwrap_or_else(|| "no plane fits its depth".into());
    format!(
        "in {} {reason} ({depth} pixel(s) with depth and {sparse} sparse point(s) inside its polygons)",
        names.join(", ")
    )
}

/// What the user can do about a plane that cannot be fitted.
fn what_to_do(group: &[KeyPlane], frames: &[super::source::FrameInfo], max_depth: f64) -> String {
    let far: usize = group.iter().map(|k| k.far).sum();
    let near: usize = group.iter().map(|k| k.depth.len()).sum();
    let names: Vec<&str> = group.iter().map(|k| frames[k.frame].stem.as_str()).collect();
    if far > near {
        format!(
            "most of its depth lies beyond max_depth_m ({max_depth} m): label it in a key frame where it is nearer, \
             or raise fit.max_depth_m"
        )
    } else {
        format!(
            "label it in another key frame where it has depth (e.g. nearer, or seen less obliquely than in {}), or cut \
             it into the parts that have depth",
            names.join(", ")
        )
    }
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
