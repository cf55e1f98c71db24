//! Pixels without depth, decided with the image: a depth map has holes where stereo (or a LiDAR
//! scan) found nothing — texture-less walls, scan-line gaps, glass, dropouts — and the depth
//! tests of [`super::claim`] cannot judge them.
//!
//! 1. Inside an extent a hole is first filled by the nearest plane. Where extents overlap the
//!    nearest is not always right (a window reveal's extent reaches over its wall, a wall's over
//!    the next building's): a filled component (4-connected pixels of one plane without depth)
//!    bordered more by another plane's own pixels than by its own goes to that plane where that
//!    plane's extent covers it (with the image, only as far as that plane's own pixels reach
//!    across small colour steps). With the image, a filled component that borders its plane's own
//!    pixels keeps only what they reach across small colour steps: an extent that overshoots a
//!    wall's top reaches into the sky, which has no depth to refuse it, but the image does. One
//!    that does not border them (a texture-less sidewalk with almost no depth of its own) is kept
//!    unless it lies inside an occluder (a car's glass, a gap in a tree): its border mostly depth
//!    in front of the plane. "Mostly" weighs the front against every border pixel that shows the
//!    hole open: depth on the plane, whichever plane claimed it, and depth behind it. A sidewalk
//!    is bordered by its kerb and the road beyond (behind its plane) as well as by the cars and
//!    trees in front of it, so it is not taken for the inside of an occluder, which encloses its
//!    hole. Without the image, only the inside of an occluder is unclaimed, border to border.
//! 2. Outside the extents, claims spread from claimed pixels into unclaimed pixels without depth
//!    across small colour steps (not across an image edge), along the plane (its depth along the ray
//!    within the depth limit, inside its growth bounds, not what a key frame saw as another plane),
//!    at most `fill_run_px` pixels from the nearest pixel with depth. A component grown so is kept
//!    only when the plane encloses it (see [`check_grown`]).
//!
//! A colour step is the largest difference of the three 8-bit channels between 4-neighbours.
use super::claim::{Claims, Prepared};
use super::extent::Span;
use super::rays::Rays;
use super::source::FrameMaps;
use super::PropagateSettings;
use nalgebra::Vector3;

/// The image of a frame at its maps' size, RGB interleaved.
pub struct Colours<'a> {
    pub rgb: &'a [u8],
}

impl Colours<'_> {
    /// The colour step between pixels `a` and `b`.
    #[inline(always)]
    pub fn step(&self, a: usize, b: usize) -> u8 {
        let (p, q) = (&self.rgb[3 * a..3 * a + 3], &self.rgb[3 * b..3 * b + 3]);
        p[0].abs_diff(q[0]).max(p[1].abs_diff(q[1])).max(p[2].abs_diff(q[2]))
    }
}

/// The 4-neighbours of pixel `i` in a `w`×`h` map.
#[inline(always)]
pub(super) fn neighbours(i: usize, w: usize, h: usize) -> impl Iterator<Item = usize> {
    let (r, c) = (i / w, i % w);
    [(c > 0).then(|| i - 1), (c + 1 < w).then(|| i + 1), (r > 0).then(|| i - w), (r + 1 < h).then(|| i + w)]
        .into_iter()
        .flatten()
}

/// Plane depth along the ray of pixel `i` (None when the ray does not meet it in front).
#[inline(always)]
pub(super) fn plane_depth(p: &Prepared<'_>, rays: &Rays, i: usize, w: usize) -> Option<f32> {
    let (r, c) = super::claim::row_col(i, w);
    let (xs, ys) = rays.row(r);
    ray_plane_depth(p, xs[c], ys.at(c))
}

/// Plane depth along the ray (x, y, 1), as [`plane_depth`].
#[inline(always)]
fn ray_plane_depth(p: &Prepared<'_>, x: f32, y: f32) -> Option<f32> {
    let a = p.n[0] * x + p.n[1] * y + p.n[2];
    (a < 0.0).then(|| -p.d / a)
}

/// Whether depth `z` at pixel `i` lies on plane `p`, within `tol`.
#[inline(always)]
fn lies_on(p: &Prepared<'_>, rays: &Rays, i: usize, w: usize, z: f32, tol: f32) -> bool {
    plane_depth(p, rays, i, w).is_some_and(|zp| (z - zp).abs() <= tol)
}

/// Step 1: gives filled components to the plane that borders them, bounds them by image edges,
/// and unclaims those inside an occluder (see the module). `filled` lists the pixels claimed
/// without depth; `state` is scratch. Returns the pixels unclaimed.
pub(super) fn check_filled(
    out: &mut Claims,
    filled: &[u32],
    prepared: &[Prepared<'_>],
    maps: &FrameMaps,
    rays: &Rays,
    settings: &PropagateSettings,
    colours: Option<&Colours<'_>>,
    state: &mut Vec<u8>,
) -> usize {
    let (w, h) = (out.width, out.height);
    let depth = &maps.depth.0.data;
    let (rel, abs) = (settings.depth_rel as f32, settings.depth_abs_m as f32);
    let tau = settings.fill_colour_max as u8;
    state.clear();
    state.resize(w * h, 0);
    let (mut comp, mut stack, mut seeds): (Vec<u32>, Vec<u32>, Vec<u32>) = (Vec::new(), Vec::new(), Vec::new());
    let mut runs: Vec<(u32, u8)> = Vec::new();
    // Border pixels on their own plane, per other plane: (label, count).
    let mut others: Vec<(u8, usize)> = Vec::new();
    let mut undone = 0;
    for &s in filled {
        let s = s as usize;
        let l = out.labels[s];
        if state[s] != 0 || l == 0 || depth[s] > 0.0 {
            continue;
        }
        let p = &prepared[l as usize - 1];
        comp.clear();
        seeds.clear();
        others.clear();
        // Border pixels with depth: the plane's own on it (seeds of the colour test), others on it
        // or behind it (the hole is open there), and in front of it; other planes' own pixels on
        // their planes, by plane. Counted per pair of neighbours: hole pixel `i`, border pixel `j`.
        let (mut on_plane, mut open, mut in_front) = (0usize, 0usize, 0usize);
        let mut border = |i: usize, j: usize, rj: usize, cj: usize| {
            let z = depth[j];
            if !(z > 0.0) {
                return;
            }
            let (xs, ys) = rays.row(rj);
            let (x, y) = (xs[cj], ys.at(cj));
            let Some(zp) = ray_plane_depth(p, x, y) else { return };
            let tol = rel * z + abs;
            let m = out.labels[j];
            if m != 0 && m != l && lies_on(&prepared[m as usize - 1], rays, j, w, z, tol) {
                match others.iter_mut().find(|o| o.0 == m) {
                    Some(o) => o.1 += 1,
                    None => others.push((m, 1)),
                }
            }
            if z < zp - tol {
                in_front += 1;
            } else if m == l && z <= zp + tol {
                on_plane += 1;
                seeds.push(i as u32);
            } else {
                open += 1;
            }
        };
        // Not yet in the component, and of it: the plane's, without depth.
        let joins = |state: &[u8], j: usize| state[j] == 0 && out.labels[j] == l && !(depth[j] > 0.0);
        let step = |a: usize, b: usize| colours.map_or(0, |col| col.step(a, b));
        // The largest colour step along the flood's own steps (a spanning tree of the component):
        // when none exceeds the bound, the colour test below would reach the whole component from
        // any seed that passes it.
        let mut widest = 0u8;
        // Scanline flood: a queued pixel (with the step that reached it) grows to its run along the
        // row, and the rows above and below queue one pixel per run. It reads the maps row by row,
        // where a flood pixel by pixel turns to another row at most steps and waits on memory.
        runs.push((s as u32, 0));
        while let Some((j, reach)) = runs.pop() {
            let j = j as usize;
            if state[j] != 0 {
                continue;
            }
            widest = widest.max(reach);
            let (r, c) = super::claim::row_col(j, w);
            let row = r * w;
            let (mut a, mut b) = (c, c);
            while a > 0 && joins(state, row + a - 1) {
                a -= 1;
                widest = widest.max(step(row + a + 1, row + a));
            }
            while b + 1 < w && joins(state, row + b + 1) {
                b += 1;
                widest = widest.max(step(row + b - 1, row + b));
            }
            for x in a..=b {
                state[row + x] = IN_COMPONENT;
                comp.push((row + x) as u32);
            }
            if a > 0 {
                border(row + a, row + a - 1, r, a - 1);
            }
            if b + 1 < w {
                border(row + b, row + b + 1, r, b + 1);
            }
            for (rr, inside) in [(r.wrapping_sub(1), r > 0), (r + 1, r + 1 < h)] {
                if !inside {
                    continue;
                }
                let mut queued = false;
                for x in a..=b {
                    let (i, k) = (row + x, rr * w + x);
                    if joins(state, k) {
                        if !queued {
                            runs.push((k as u32, step(i, k)));
                            queued = true;
                        }
                    } else {
                        queued = false;
                        border(i, k, rr, x);
                    }
                }
            }
        }
        // Bordered more by another plane's own pixels than by its own: the part inside that
        // plane's extent is that plane's. With the image, each part keeps only what its plane's
        // own pixels reach across small colour steps, as for a hole of its own (the extents of
        // both may reach into the sky).
        if let Some(&(m, n)) = others.iter().max_by_key(|o| o.1) {
            if n >= 4 && n > on_plane {
                let q = &prepared[m as usize - 1];
                let mut moved = false;
                // The component comes in runs of a row: the row's extent spans are looked up once.
                let (mut last, mut spans): (usize, &[Span]) = (usize::MAX, &[]);
                for &i in &comp {
                    let i = i as usize;
                    let (r, c) = super::claim::row_col(i, w);
                    if r != last {
                        (last, spans) = (r, q.row_spans(r));
                    }
                    let (xs, ys) = rays.row(r);
                    let inside = spans.iter().any(|s| s.c0 as usize <= c && c < s.c1 as usize);
                    if inside && ray_plane_depth(q, xs[c], ys.at(c)).is_some() {
                        out.labels[i] = m;
                        out.inside[l as usize - 1] -= 1;
                        out.inside[m as usize - 1] += 1;
                        state[i] = MOVED;
                        moved = true;
                    }
                }
                if let (Some(col), true) = (colours, moved) {
                    undone += keep_reached(out, &comp, &comp, m, MOVED, depth, col, tau, &mut stack, state);
                    // What stays bordering the plane's own pixels is bounded by the image as below.
                    if on_plane > 0 {
                        undone += keep_reached(out, &seeds, &comp, l, IN_COMPONENT, depth, col, tau, &mut stack, state);
                    }
                }
                continue;
            }
        }
        let occluded = in_front >= 4 && in_front > 2 * (on_plane + open);
        // With the image, a hole that touches the plane's own pixels is bounded by image edges.
        if !(occluded || colours.is_some() && on_plane > 0) {
            continue;
        }
        // Keep what the plane's own pixels reach across small colour steps (nothing, inside an
        // occluder that they do not border).
        match colours {
            Some(col) => {
                if widest <= tau
                    && seeds.iter().any(|&i| looks_like_own(&out.labels, depth, col, tau, w, h, i as usize, l))
                {
                    continue;
                }
                undone += keep_reached(out, &seeds, &comp, l, IN_COMPONENT, depth, col, tau, &mut stack, state);
            }
            None => {
                for &i in &comp {
                    out.labels[i as usize] = 0;
                }
                out.inside[l as usize - 1] -= comp.len();
                undone += comp.len();
            }
        }
    }
    undone
}

// States of a filled pixel in [`check_filled`]'s scratch (0: not looked at yet).
/// In the component being looked at.
const IN_COMPONENT: u8 = 1;
/// Kept by the colour test.
const KEPT: u8 = 2;
/// Given to the plane that borders its component, not yet judged by the colour test.
const MOVED: u8 = 3;

/// Whether hole pixel `i` has a neighbour that is `lab`'s own pixel with depth and looks like it.
#[inline]
#[allow(clippy::too_many_arguments)]
fn looks_like_own(
    labels: &[u8],
    depth: &[f32],
    col: &Colours<'_>,
    tau: u8,
    w: usize,
    h: usize,
    i: usize,
    lab: u8,
) -> bool {
    neighbours(i, w, h).any(|j| labels[j] == lab && depth[j] > 0.0 && col.step(i, j) <= tau)
}

/// Of the pixels of `comp` in state `open` that plane `lab` holds, keeps those that `lab`'s own
/// pixels with depth reach across colour steps of at most `tau`, starting from the pixels of
/// `starts` that look like them, and unclaims the rest; returns how many it unclaimed.
#[allow(clippy::too_many_arguments)]
fn keep_reached(
    out: &mut Claims,
    starts: &[u32],
    comp: &[u32],
    lab: u8,
    open: u8,
    depth: &[f32],
    col: &Colours<'_>,
    tau: u8,
    stack: &mut Vec<u32>,
    state: &mut [u8],
) -> usize {
    let (w, h) = (out.width, out.height);
    for &s in starts {
        let s = s as usize;
        if state[s] != open || out.labels[s] != lab || !looks_like_own(&out.labels, depth, col, tau, w, h, s, lab) {
            continue;
        }
        state[s] = KEPT;
        stack.push(s as u32);
        while let Some(k) = stack.pop() {
            let k = k as usize;
            for j in neighbours(k, w, h) {
                if state[j] == open && out.labels[j] == lab && col.step(k, j) <= tau {
                    state[j] = KEPT;
                    stack.push(j as u32);
                }
            }
        }
    }
    let mut undone = 0;
    for &i in comp {
        let i = i as usize;
        if state[i] == open && out.labels[i] == lab {
            state[i] = KEPT;
            out.labels[i] = 0;
            out.inside[lab as usize - 1] -= 1;
            undone += 1;
        }
    }
    undone
}

/// Step 2, one step: the cost (1 + colour step / `fill_colour_max`, so that steps on depth, which
/// cost at most 1, go first) of giving unclaimed pixel `i` without depth the label `lab` of its
/// neighbour `from`, and the plane depth there; None when the step is not allowed (see the
/// module; the key frames' views are asked when the step is taken).
#[allow(clippy::too_many_arguments)]
#[inline]
pub(super) fn hole_cost(
    labels: &[u8],
    ext: &[u8],
    prepared: &[Prepared<'_>],
    rays: &Rays,
    colours: &Colours<'_>,
    tau: u8,
    zmax: f32,
    w: usize,
    i: usize,
    lab: u8,
    from: usize,
) -> Option<f32> {
    if labels[i] != 0 {
        return None;
    }
    let step = colours.step(i, from);
    if step > tau {
        return None;
    }
    let e = ext[i];
    if e != 0 && e != lab {
        return None;
    }
    let p = &prepared[lab as usize - 1];
    let zp = plane_depth(p, rays, i, w)?;
    if !(zp > 0.0 && zp <= zmax) {
        return None;
    }
    let (r, c) = (i / w, i % w);
    let (xs, ys) = rays.row(r);
    let x = Vector3::new(xs[c] as f64, ys.at(c) as f64, 1.0) * zp as f64;
    let q = x - p.o;
    let (uu, vv) = (q.dot(&p.u), q.dot(&p.v));
    if !(uu >= p.bounds[0] && uu <= p.bounds[1] && vv >= p.bounds[2] && vv <= p.bounds[3]) {
        return None;
    }
    Some(1.0 + step as f32 / tau.max(1) as f32)
}

/// Step 2, checked: a component of pixels grown into a hole (4-connected, one plane, no depth) is
/// kept only when the plane encloses it: its border pixels with depth on the plane outnumber the
/// rest of its border — depth off the plane, and holes that another plane or none claimed (its
/// own filled holes inside its extent count for neither). A scan-line gap across a road is
/// enclosed by road; growth that ran into a tree's canopy, the sky above a wall or the next
/// building stops `fill_run_px` in and leaves a band bordered by unclaimed holes. `grown` lists
/// the pixels grown without depth; `state` is scratch. Returns the pixels unclaimed.
pub(super) fn check_grown(
    out: &mut Claims,
    grown: &[u32],
    prepared: &[Prepared<'_>],
    maps: &FrameMaps,
    rays: &Rays,
    settings: &PropagateSettings,
    state: &mut Vec<u8>,
) -> usize {
    if grown.is_empty() {
        return 0;
    }
    let (w, h) = (out.width, out.height);
    let depth = &maps.depth.0.data;
    let (rel, abs) = (settings.depth_rel as f32, settings.depth_abs_m as f32);
    state.clear();
    state.resize(w * h, 0);
    for &i in grown {
        state[i as usize] = 1;
    }
    let (mut comp, mut stack) = (Vec::new(), Vec::new());
    let mut undone = 0;
    for &s in grown {
        let s = s as usize;
        if state[s] != 1 {
            continue;
        }
        let l = out.labels[s];
        let p = &prepared[l as usize - 1];
        comp.clear();
        stack.push(s as u32);
        state[s] = 2;
        let (mut on_plane, mut other) = (0usize, 0usize);
        while let Some(i) = stack.pop() {
            let i = i as usize;
            comp.push(i as u32);
            for j in neighbours(i, w, h) {
                if state[j] == 1 && out.labels[j] == l {
                    state[j] = 2;
                    stack.push(j as u32);
                    continue;
                }
                if state[j] == 2 && out.labels[j] == l {
                    continue;
                }
                let z = depth[j];
                if !(z > 0.0) {
                    // Filled by this plane inside its extent: neither for nor against.
                    if out.labels[j] != l {
                        other += 1;
                    }
                    continue;
                }
                if out.labels[j] == l && lies_on(p, rays, j, w, z, rel * z + abs) {
                    on_plane += 1;
                } else {
                    other += 1;
                }
            }
        }
        if on_plane >= other {
            continue;
        }
        for &i in &comp {
            let i = i as usize;
            out.labels[i] = 0;
            out.grown[l as usize - 1] -= 1;
            out.hole_grown[l as usize - 1] -= 1;
            undone += 1;
        }
    }
    undone
}
