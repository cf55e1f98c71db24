//! Pixels seen through a plane inside its labelled extent: glass, and openings the labels did not
//! cut out.
//!
//! The depth test leaves a pixel whose depth lies behind the plane unclaimed, as a view through
//! an opening. Where the key frames drew the plane over that spot without cutting a hole, and the
//! plane itself surrounds it, the person labelled the wall with its windows: the LiDAR or the
//! stereo saw the room behind the glass. Such a component of unclaimed pixels behind the plane,
//! inside its extent, whose border is mostly the plane's own claims, is the plane's.
use super::claim::{Claims, Prepared};
use super::holes::{neighbours, plane_depth};
use super::rays::Rays;
use super::source::FrameMaps;
use super::PropagateSettings;

/// A component is the plane's when at least this share of its border is claimed by the plane.
const ENCLOSED: f64 = 0.75;

/// Claims the enclosed components seen through their nearest extent's plane (see the module).
/// `ext` is the nearest extent per pixel, `open` the pixels with depth the claim pass left.
/// Returns the pixels claimed.
#[allow(clippy::too_many_arguments)]
pub(super) fn claim_seen_through(
    out: &mut Claims,
    ext: &[u8],
    open: &[u32],
    prepared: &[Prepared<'_>],
    maps: &FrameMaps,
    rays: &Rays,
    settings: &PropagateSettings,
    zmax: f32,
    state: &mut Vec<u8>,
) -> usize {
    let (w, h) = (out.width, out.height);
    let depth = &maps.depth.0.data;
    let (rel, abs) = (settings.depth_rel as f32, settings.depth_abs_m as f32);
    state.clear();
    state.resize(w * h, 0);
    let mut any = false;
    for &i in open {
        let i = i as usize;
        let e = ext[i];
        if out.labels[i] != 0 || e == 0 {
            continue;
        }
        let Some(zp) = plane_depth(&prepared[e as usize - 1], rays, i, w) else { continue };
        if zp > 0.0 && zp <= zmax && depth[i] > zp + rel * zp + abs {
            state[i] = 1;
            any = true;
        }
    }
    if !any {
        return 0;
    }
    let (mut comp, mut stack): (Vec<u32>, Vec<u32>) = (Vec::new(), Vec::new());
    let mut claimed = 0;
    for &s in open {
        let s = s as usize;
        if state[s] != 1 {
            continue;
        }
        let lab = ext[s];
        comp.clear();
        state[s] = 2;
        stack.push(s as u32);
        let (mut by_plane, mut other) = (0usize, 0usize);
        while let Some(i) = stack.pop() {
            let i = i as usize;
            comp.push(i as u32);
            for j in neighbours(i, w, h) {
                if state[j] == 1 && ext[j] == lab {
                    state[j] = 2;
                    stack.push(j as u32);
                } else if state[j] != 2 || ext[j] != lab {
                    if out.labels[j] == lab {
                        by_plane += 1;
                    } else {
                        other += 1;
                    }
                }
            }
        }
        let border = by_plane + other;
        if border > 0 && by_plane as f64 >= ENCLOSED * border as f64 {
            for &i in &comp {
                out.labels[i as usize] = lab;
            }
            out.through[lab as usize - 1] += comp.len();
            claimed += comp.len();
        }
    }
    claimed
}
