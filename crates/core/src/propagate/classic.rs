//! The dissertation's propagation (Chapter 4, "the last part of the algorithm"), step by step:
//! 1. the relative pose between the key frame and the target;
//! 2. the labelled region's 3-D points (key-frame depth, within `max_depth`) moved into the target
//!    and projected: the pixels they land on are the moved region;
//! 3. a RANSAC refit of the plane on the target's depth and normal maps inside the moved region
//!    (the same fit as in key frames, with its 60 % rule);
//! 4. pixels whose 3-D point is far from the refitted plane are removed;
//! 5. pixels whose geometric and photometric depths disagree are removed (when both exist);
//! 6. morphological closing of each plane's mask.
//!
//! Planes of one frame that claim the same pixel keep it by the smaller point-to-plane distance
//! (the dissertation does not say; this is the neutral choice).
use super::rays::Rays;
use super::source::FrameMaps;
use super::PropagateSettings;
use crate::fit::{fit_region, FitSettings};
use crate::labels::raster::Mask;
use crate::plane::Plane;
use image::{GrayImage, Luma};
use imageproc::distance_transform::Norm;
use planeforge_colmap::Pose;

/// A key frame's region of one plane: its 3-D points in the key camera frame.
#[derive(Clone, Debug)]
pub struct KeyRegion {
    /// Index in the plane map.
    pub index: usize,
    pub points: Vec<[f32; 3]>,
}

/// One plane's propagated mask in a target.
#[derive(Clone, Debug)]
pub struct ClassicPlane {
    pub index: usize,
    pub plane_cam: Plane,
    pub mask: Mask,
    /// Pixels of the moved region (before the clean-up).
    pub moved: usize,
}

/// The key region's points: labelled pixels with depth in (0, max_depth].
pub fn key_region(index: usize, mask: &Mask, maps: &FrameMaps, rays: &Rays, max_depth: f64) -> KeyRegion {
    let (w, h) = (maps.width(), maps.height());
    let mut points = Vec::new();
    for r in 0..h.min(mask.height) {
        for c in 0..w.min(mask.width) {
            if !mask.get(r, c) {
                continue;
            }
            let z = maps.depth.depth(r, c) as f64;
            if z > 0.0 && z <= max_depth {
                let x = rays.ray(r, c) * z;
                points.push([x.x as f32, x.y as f32, x.z as f32]);
            }
        }
    }
    KeyRegion { index, points }
}

/// Propagates one key region into a target frame. None when the refit fails (the plane is lost).
pub fn propagate_region(
    region: &KeyRegion,
    key_cam_from_world: &Pose,
    target: &FrameMaps,
    target_rays: &Rays,
    target_cam_from_world: &Pose,
    fit: &FitSettings,
    settings: &PropagateSettings,
) -> Option<ClassicPlane> {
    let (w, h) = (target.width(), target.height());
    // 1. Relative pose target ← key.
    let rel = target_cam_from_world.compose(&key_cam_from_world.inverse());
    // 2. Move and project.
    let mut moved = Mask::new(w, h);
    let mut n_moved = 0;
    for p in &region.points {
        let x = rel.rotation * nalgebra::Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) + rel.translation;
        if !(x.z > settings.near_m) {
            continue;
        }
        let Ok(px) = target.camera.project(&x) else { continue };
        let (c, r) = (px.x.floor(), px.y.floor());
        if c >= 0.0 && r >= 0.0 && (c as usize) < w && (r as usize) < h && !moved.get(r as usize, c as usize) {
            moved.set(r as usize, c as usize, true);
            n_moved += 1;
        }
    }
    if n_moved == 0 {
        return None;
    }
    // 3. Refit on the target's maps inside the moved region.
    let refit = fit_region(&moved, &target.depth, target.normals.as_ref(), &target.camera, 1.0, fit).ok()?;
    let plane = refit.plane_cam.facing_origin();
    // 4 + 5. Remove far pixels and geometric/photometric disagreement.
    let mut kept = GrayImage::new(w as u32, h as u32);
    let (mut c_lo, mut r_lo, mut c_hi, mut r_hi) = (w, h, 0usize, 0usize);
    for r in 0..h {
        for c in 0..w {
            if !moved.get(r, c) {
                continue;
            }
            let z = target.depth.depth(r, c) as f64;
            if !(z > 0.0) {
                continue;
            }
            let x = target_rays.ray(r, c) * z;
            if plane.signed_distance(&x.into()).abs() > settings.tolerance(z) {
                continue;
            }
            if let Some(second) = &target.second_depth {
                let z2 = second.depth(r, c) as f64;
                if z2 > 0.0 && (z - z2).abs() > settings.photometric_rel * z {
                    continue;
                }
            }
            kept.put_pixel(c as u32, r as u32, Luma([255]));
            (c_lo, r_lo, c_hi, r_hi) = (c_lo.min(c), r_lo.min(r), c_hi.max(c), r_hi.max(r));
        }
    }
    let mut mask = Mask::new(w, h);
    if c_hi >= c_lo && r_hi >= r_lo {
        // 6. Closing, on the bounding box plus a margin (the same result as on the whole image).
        let m = settings.close_radius as usize + 1;
        let (x0, y0) = (c_lo.saturating_sub(m), r_lo.saturating_sub(m));
        let (x1, y1) = ((c_hi + m + 1).min(w), (r_hi + m + 1).min(h));
        let sub = image::imageops::crop_imm(&kept, x0 as u32, y0 as u32, (x1 - x0) as u32, (y1 - y0) as u32).to_image();
        let closed = if settings.close_radius > 0 {
            imageproc::morphology::close(&sub, Norm::LInf, settings.close_radius)
        } else {
            sub
        };
        for (x, y, p) in closed.enumerate_pixels() {
            if p[0] != 0 {
                mask.set(y0 + y as usize, x0 + x as usize, true);
            }
        }
    }
    Some(ClassicPlane { index: region.index, plane_cam: plane, mask, moved: n_moved })
}

/// Combines propagated planes into one label map: `labels[i]` = 0 or 1 + index into `planes`.
/// `planes` come ordered by key distance, so on equal residuals the nearer key frame wins.
pub fn combine(planes: &[ClassicPlane], target: &FrameMaps, rays: &Rays) -> Vec<u8> {
    let (w, h) = (target.width(), target.height());
    let mut labels = vec![0u8; w * h];
    let mut best = vec![f64::INFINITY; w * h];
    for (k, p) in planes.iter().enumerate().take(255) {
        for r in 0..h {
            for c in 0..w {
                if !p.mask.get(r, c) {
                    continue;
                }
                let i = r * w + c;
                let z = target.depth.depth(r, c) as f64;
                let res =
                    if z > 0.0 { p.plane_cam.signed_distance(&(rays.ray(r, c) * z).into()).abs() } else { f64::MAX };
                if labels[i] == 0 || res < best[i] {
                    labels[i] = (k + 1) as u8;
                    best[i] = res;
                }
            }
        }
    }
    labels
}
