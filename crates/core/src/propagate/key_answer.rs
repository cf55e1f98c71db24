//! A key frame answers with its own labels: each plane's rasterised polygons (holes cut), changed
//! only where depth proves a pixel wrong, and the changes counted by reason:
//! - beyond the depth limit: the pixel's depth (the plane's depth along its ray where the plane
//!   explains the pixel or the map has none, else the map's) is farther than `max_depth_m`;
//! - two planes' polygons overlap: the pixel goes to the plane whose depth it matches better;
//! - in front of the plane: the map depth is nearer than the plane by more than twice the
//!   tolerance, on a pixel farther than `fatten_px` + 1 from every pixel of the plane whose depth
//!   lies on it (an occluder the polygon does not cut out; a band that close may be the
//!   occluder's depth bled over the plane, and a lone outlier has on-plane neighbours).
use super::rays::Rays;
use super::source::FrameMaps;
use super::PropagateSettings;
use crate::labels::raster::Mask;
use crate::plane::Plane;
use crate::records::KeyChanges;

/// One labelled plane of the key frame: its mask at map resolution and its camera-frame plane.
pub struct KeyRegion<'a> {
    pub mask: &'a Mask,
    pub plane_cam: Plane,
    /// Index into the answers (the label is this + 1).
    pub answer: usize,
}

/// The key frame's label map (0 = none, k = answer k − 1) and what was changed.
pub fn answer(
    regions: &[KeyRegion<'_>],
    maps: &FrameMaps,
    rays: &Rays,
    settings: &PropagateSettings,
    max_depth: f64,
) -> (Vec<u8>, KeyChanges) {
    let (w, h) = (maps.width(), maps.height());
    let mut labels = vec![0u8; w * h];
    let mut best = vec![f64::INFINITY; w * h];
    let mut changes = KeyChanges::default();
    // Pixels of a region in front of its plane, and whether each pixel lies on its label's plane.
    let mut front: Vec<u32> = Vec::new();
    let mut covered = vec![false; w * h];
    for reg in regions {
        if reg.answer >= 255 {
            continue;
        }
        let lab = (reg.answer + 1) as u8;
        for row in 0..h.min(reg.mask.height) {
            for col in 0..w.min(reg.mask.width) {
                if !reg.mask.get(row, col) {
                    continue;
                }
                let i = row * w + col;
                let z = maps.depth.depth(row, col) as f64;
                let has = z > 0.0 && z.is_finite();
                let zp = reg.plane_cam.ray_depth(&rays.ray(row, col));
                let tol = settings.tolerance(if has { z } else { zp.unwrap_or(0.0) });
                let on = match (has, zp) {
                    (true, Some(zp)) => (z - zp).abs() <= tol,
                    _ => false,
                };
                let limit_depth = match (has, zp) {
                    (true, Some(zp)) if on => zp,
                    (true, _) => z,
                    (false, Some(zp)) => zp,
                    (false, None) => 0.0,
                };
                if limit_depth > max_depth {
                    changes.beyond_depth_limit += 1;
                    continue;
                }
                let res = match (has, zp) {
                    (true, Some(zp)) => (z - zp).abs() / tol.max(1e-9),
                    _ => f64::MAX,
                };
                if covered[i] {
                    changes.overlap += 1;
                    if !(res < best[i]) {
                        continue;
                    }
                }
                covered[i] = true;
                labels[i] = lab;
                best[i] = res;
                if has && zp.is_some_and(|zp| z < zp - 2.0 * tol) {
                    front.push(i as u32);
                }
            }
        }
    }
    if front.is_empty() {
        return (labels, changes);
    }
    // Which pixels lie on their label's plane (`best` ≤ 1 is within the tolerance).
    let on: Vec<bool> = (0..w * h).map(|i| labels[i] != 0 && best[i] <= 1.0).collect();
    let reach = settings.fatten_px as isize + 1;
    let mut undo = Vec::new();
    for &i in &front {
        let i = i as usize;
        let lab = labels[i];
        let (r, c) = ((i / w) as isize, (i % w) as isize);
        // Still the pixel's label and still in front (another plane may have taken it).
        if !(lab != 0 && best[i] > 2.0) {
            continue;
        }
        let mut near_plane = false;
        'scan: for rr in (r - reach).max(0)..=(r + reach).min(h as isize - 1) {
            for cc in (c - reach).max(0)..=(c + reach).min(w as isize - 1) {
                let j = rr as usize * w + cc as usize;
                if labels[j] == lab && on[j] {
                    near_plane = true;
                    break 'scan;
                }
            }
        }
        if !near_plane {
            undo.push(i);
        }
    }
    for i in undo {
        labels[i] = 0;
        changes.in_front_of_plane += 1;
    }
    (labels, changes)
}
