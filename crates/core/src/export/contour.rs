//! Binary mask → polygons along pixel edges, exact under the pixel-centre rule: a pixel is inside
//! the result exactly when it is set in the mask (labels/raster.rs reads them back that way).
//!
//! Boundary edges run along pixel borders with the set pixel on their right (y down), so outer
//! rings are clockwise on screen (positive shoelace area) and hole rings negative. Where two set
//! pixels touch only at a corner the ring turns right, keeping them apart (4-connected regions,
//! 8-connected holes). A region lying inside a hole (an island) is joined to that hole's polygon
//! by a doubled bridge segment, so "regions minus holes" still gives the mask: the bridge is
//! crossed twice by any scanline and changes no pixel centre.
use crate::labels::raster::Mask;

pub type Ring = Vec<[f64; 2]>;

/// The polygons of one mask: outer boundaries and hole boundaries (islands bridged in).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Polygons {
    pub regions: Vec<Ring>,
    pub holes: Vec<Ring>,
}

struct Traced {
    pts: Vec<[i64; 2]>,
    area2: i64,
    /// Centre of a pixel just outside the ring, next to its first edge.
    outside: [f64; 2],
    bbox: [i64; 4],
}

/// Traces all rings of the mask (collinear points merged).
fn trace(mask: &Mask) -> Vec<Traced> {
    let (w, h) = (mask.width as i64, mask.height as i64);
    let at = |c: i64, r: i64| c >= 0 && r >= 0 && c < w && r < h && mask.get(r as usize, c as usize);
    let vw = w + 1;
    let vid = |x: i64, y: i64| (y * vw + x) as usize;
    // Edges as (from, to) vertex ids; two outgoing slots per vertex.
    let mut edges: Vec<(usize, usize)> = Vec::new();
    let mut out: std::collections::HashMap<usize, [usize; 2]> = std::collections::HashMap::new();
    let mut push = |a: usize, b: usize, edges: &mut Vec<(usize, usize)>| {
        let e = edges.len();
        edges.push((a, b));
        let slot = out.entry(a).or_insert([usize::MAX; 2]);
        if slot[0] == usize::MAX {
            slot[0] = e;
        } else {
            slot[1] = e;
        }
    };
    for r in 0..h {
        for c in 0..w {
            if !at(c, r) {
                continue;
            }
            if !at(c, r - 1) {
                push(vid(c, r), vid(c + 1, r), &mut edges);
            }
            if !at(c + 1, r) {
                push(vid(c + 1, r), vid(c + 1, r + 1), &mut edges);
            }
            if !at(c, r + 1) {
                push(vid(c + 1, r + 1), vid(c, r + 1), &mut edges);
            }
            if !at(c - 1, r) {
                push(vid(c, r + 1), vid(c, r), &mut edges);
            }
        }
    }
    let xy = |v: usize| [(v as i64) % vw, (v as i64) / vw];
    let dir = |e: (usize, usize)| {
        let (a, b) = (xy(e.0), xy(e.1));
        [b[0] - a[0], b[1] - a[1]]
    };
    let next = |e: usize| -> usize {
        let slot = out[&edges[e].1];
        if slot[1] == usize::MAX {
            return slot[0];
        }
        let d = dir(edges[e]);
        // Right turn on screen (y down): cross(d, d') > 0.
        let turn = |k: usize| {
            let d2 = dir(edges[k]);
            d[0] * d2[1] - d[1] * d2[0]
        };
        if turn(slot[0]) > 0 {
            slot[0]
        } else {
            slot[1]
        }
    };
    let mut used = vec![false; edges.len()];
    let mut rings = Vec::new();
    for start in 0..edges.len() {
        if used[start] {
            continue;
        }
        let mut pts: Vec<[i64; 2]> = Vec::new();
        let mut e = start;
        loop {
            used[e] = true;
            pts.push(xy(edges[e].0));
            e = next(e);
            if e == start {
                break;
            }
        }
        // Merge collinear points.
        let n = pts.len();
        let mut simple = Vec::with_capacity(n);
        for i in 0..n {
            let (p, q, s) = (pts[(i + n - 1) % n], pts[i], pts[(i + 1) % n]);
            let cross = (q[0] - p[0]) * (s[1] - q[1]) - (q[1] - p[1]) * (s[0] - q[0]);
            if cross != 0 {
                simple.push(q);
            }
        }
        let m = simple.len();
        let area2: i64 =
            (0..m).map(|i| simple[i][0] * simple[(i + 1) % m][1] - simple[(i + 1) % m][0] * simple[i][1]).sum();
        let d = dir(edges[start]);
        let a = xy(edges[start].0);
        // Left of the edge (outside a region, inside a hole's background): (dy, −dx).
        let mid = [a[0] as f64 + d[0] as f64 * 0.5, a[1] as f64 + d[1] as f64 * 0.5];
        let outside = [mid[0] + 0.5 * d[1] as f64, mid[1] - 0.5 * d[0] as f64];
        let bbox = simple.iter().fold([i64::MAX, i64::MAX, i64::MIN, i64::MIN], |b, p| {
            [b[0].min(p[0]), b[1].min(p[1]), b[2].max(p[0]), b[3].max(p[1])]
        });
        rings.push(Traced { pts: simple, area2, outside, bbox });
    }
    rings
}

/// Even-odd point-in-ring test (the point is never on an edge: pixel centres vs integer rings).
fn contains(ring: &Traced, p: [f64; 2]) -> bool {
    if p[0] < ring.bbox[0] as f64
        || p[0] > ring.bbox[2] as f64
        || p[1] < ring.bbox[1] as f64
        || p[1] > ring.bbox[3] as f64
    {
        return false;
    }
    let n = ring.pts.len();
    let mut inside = false;
    for i in 0..n {
        let (a, b) = (ring.pts[i], ring.pts[(i + 1) % n]);
        let (ay, by) = (a[1] as f64, b[1] as f64);
        if (ay > p[1]) != (by > p[1]) {
            let x = a[0] as f64 + (p[1] - ay) / (by - ay) * (b[0] - a[0]) as f64;
            if x > p[0] {
                inside = !inside;
            }
        }
    }
    inside
}

/// The mask as region and hole polygons.
pub fn polygons(mask: &Mask) -> Polygons {
    let rings = trace(mask);
    assemble(&rings, |r| r.pts.iter().map(|p| [p[0] as f64, p[1] as f64]).collect())
}

/// Regions and holes from traced rings, each ring turned into points by `to_f` (islands inside a
/// hole are bridged into it).
fn assemble(rings: &[Traced], to_f: impl Fn(&Traced) -> Ring) -> Polygons {
    let mut holes: Vec<(usize, Ring)> = Vec::new();
    let mut hole_index = std::collections::HashMap::new();
    for (i, r) in rings.iter().enumerate() {
        if r.area2 < 0 {
            hole_index.insert(i, holes.len());
            holes.push((i, to_f(r)));
        }
    }
    let mut regions = Vec::new();
    for r in rings.iter().filter(|r| r.area2 > 0) {
        // The smallest ring around the island's outside point: a hole when the region is an island.
        let parent = rings
            .iter()
            .enumerate()
            .filter(|(_, o)| o.area2.abs() > r.area2.abs() && contains(o, r.outside))
            .min_by_key(|(_, o)| o.area2.abs());
        match parent {
            Some((pi, p)) if p.area2 < 0 => {
                let hole = &mut holes[hole_index[&pi]].1;
                let pts = to_f(r);
                let (Some(&h0), Some(&p0)) = (hole.first(), pts.first()) else { continue };
                hole.push(h0);
                hole.extend_from_slice(&pts);
                hole.push(p0);
            }
            _ => regions.push(to_f(r)),
        }
    }
    Polygons { regions, holes: holes.into_iter().map(|h| h.1).collect() }
}

/// How a mask becomes polygons a person edits: specks dropped, pinholes filled, each ring
/// simplified by Douglas–Peucker within a pixel tolerance, and few enough vertices to drag.
/// (Dataset exports keep the exact [`polygons`].)
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Outline {
    /// Largest distance of a dropped boundary corner from the simplified ring, mask pixels
    /// (0 keeps every corner).
    pub tolerance_px: f64,
    /// Regions smaller than this (pixels) are dropped and holes smaller than this are filled.
    pub min_area_px: usize,
    /// Regions smaller than this share of the mask's largest region are dropped, and holes
    /// smaller than it are filled.
    pub min_share: f64,
    /// At most this many regions, the largest.
    pub max_regions: usize,
    /// A ring left with more vertices is simplified again with a tolerance 1.5 times larger,
    /// until it fits or the tolerance reaches 8 times the asked one.
    pub max_vertices: usize,
}

impl Default for Outline {
    fn default() -> Self {
        Outline { tolerance_px: 1.0, min_area_px: 24, min_share: 0.005, max_regions: 10, max_vertices: 200 }
    }
}

/// What [`outline`] dropped or filled, pixels, so a caller can say how far the polygons are
/// from the mask.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct OutlineCleanup {
    pub regions_dropped: usize,
    pub pixels_dropped: usize,
    pub holes_filled: usize,
    pub pixels_filled: usize,
}

/// The mask's regions and holes as simplified polygons (see [`Outline`]). Vertices lie on pixel
/// corners; where a ring passes a corner twice (two of its pixels touching only there) the two
/// passes are moved 0.05 px apart, into their own pixels, so the ring does not touch itself and
/// no pixel centre changes side.
pub fn outline(mask: &Mask, o: &Outline) -> (Polygons, OutlineCleanup) {
    // Worked out in the box around the mask with a pixel of margin where the frame allows: the
    // same rings, without walking the whole frame.
    let (w, h) = (mask.width, mask.height);
    if mask.data.len() != w * h {
        return (Polygons::default(), OutlineCleanup::default());
    }
    let rows: Vec<usize> = (0..h).filter(|&r| mask.data[r * w..(r + 1) * w].iter().any(|&v| v)).collect();
    let (Some(&r0), Some(&r1)) = (rows.first(), rows.last()) else {
        return (Polygons::default(), OutlineCleanup::default());
    };
    let row = |r: usize| &mask.data[r * w..(r + 1) * w];
    let c0 = (r0..=r1).filter_map(|r| row(r).iter().position(|&v| v)).min().unwrap_or(0);
    let c1 = (r0..=r1).filter_map(|r| row(r).iter().rposition(|&v| v)).max().unwrap_or(w - 1);
    let (x0, y0) = (c0.saturating_sub(1), r0.saturating_sub(1));
    let (x1, y1) = ((c1 + 2).min(w), (r1 + 2).min(h));
    let mut crop = Mask { width: x1 - x0, height: y1 - y0, data: Vec::with_capacity((x1 - x0) * (y1 - y0)) };
    for r in y0..y1 {
        crop.data.extend_from_slice(&row(r)[x0..x1]);
    }
    let (clean, stats) = despeckle(&crop, o);
    let rings = trace(&clean);
    let (ox, oy) = (x0 as f64, y0 as f64);
    let polys = assemble(&rings, |r| {
        let mut ring = simplify_ring(&separate_pinches(&r.pts), o.tolerance_px, o.max_vertices);
        for p in &mut ring {
            p[0] += ox;
            p[1] += oy;
        }
        ring
    });
    (polys, stats)
}

/// The mask without the regions [`Outline`] drops and with the holes it fills.
pub fn despeckle(mask: &Mask, o: &Outline) -> (Mask, OutlineCleanup) {
    let (w, h) = (mask.width, mask.height);
    let mut out = mask.clone();
    let mut stats = OutlineCleanup::default();
    if mask.data.len() != w * h || w == 0 || h == 0 {
        return (out, stats);
    }
    // Regions: 4-connected, as the rings trace them.
    let (label, sizes) = components(w, h, |i| mask.data[i], false);
    let largest = sizes.iter().copied().max().unwrap_or(0);
    let mut order: Vec<usize> = (0..sizes.len()).collect();
    order.sort_by_key(|&k| std::cmp::Reverse(sizes[k]));
    let mut keep = vec![false; sizes.len()];
    for (rank, &k) in order.iter().enumerate() {
        let s = sizes[k];
        keep[k] = rank < o.max_regions && s >= o.min_area_px && s as f64 >= o.min_share * largest as f64;
        if !keep[k] {
            stats.regions_dropped += 1;
            stats.pixels_dropped += s;
        }
    }
    for (v, &l) in out.data.iter_mut().zip(&label) {
        if l != u32::MAX && !keep[l as usize] {
            *v = false;
        }
    }
    // Holes: 8-connected background not touching the border.
    let (label, sizes) = components(w, h, |i| !out.data[i], true);
    let mut border = vec![false; sizes.len()];
    let edge = (0..w).flat_map(|c| [c, (h - 1) * w + c]).chain((0..h).flat_map(|r| [r * w, r * w + w - 1]));
    for i in edge {
        if label[i] != u32::MAX {
            border[label[i] as usize] = true;
        }
    }
    let small = (o.min_area_px as f64).max(o.min_share * largest as f64);
    let fill: Vec<bool> = sizes.iter().zip(&border).map(|(&s, &b)| !b && (s as f64) < small).collect();
    stats.holes_filled = fill.iter().filter(|&&f| f).count();
    for (v, &l) in out.data.iter_mut().zip(&label) {
        if l != u32::MAX && fill[l as usize] {
            *v = true;
            stats.pixels_filled += 1;
        }
    }
    (out, stats)
}

/// Connected components of the pixels where `on` holds (4- or 8-connected): a label per pixel
/// (u32::MAX where `on` does not hold) and each component's size.
fn components(w: usize, h: usize, on: impl Fn(usize) -> bool, eight: bool) -> (Vec<u32>, Vec<usize>) {
    let mut label = vec![u32::MAX; w * h];
    let mut sizes = Vec::new();
    let mut stack = Vec::new();
    const STEPS: [(isize, isize); 8] = [(0, 1), (1, 0), (0, -1), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1)];
    let steps = if eight { &STEPS[..] } else { &STEPS[..4] };
    for start in 0..w * h {
        if label[start] != u32::MAX || !on(start) {
            continue;
        }
        let id = sizes.len() as u32;
        label[start] = id;
        stack.push(start);
        let mut n = 0usize;
        while let Some(i) = stack.pop() {
            n += 1;
            let (r, c) = (i / w, i % w);
            // Interior pixels skip the bounds checks.
            let inner = r > 0 && c > 0 && r + 1 < h && c + 1 < w;
            for &(dr, dc) in steps {
                let j = if inner {
                    (i as isize + dr * w as isize + dc) as usize
                } else {
                    let (rr, cc) = (r as isize + dr, c as isize + dc);
                    if rr < 0 || cc < 0 || rr >= h as isize || cc >= w as isize {
                        continue;
                    }
                    rr as usize * w + cc as usize
                };
                if label[j] == u32::MAX && on(j) {
                    label[j] = id;
                    stack.push(j);
                }
            }
        }
        sizes.push(n);
    }
    (label, sizes)
}

/// The ring in floating point with corners visited twice moved 0.05 px into the pixel of each
/// pass: rings run along pixel edges, so no edge near the corner comes closer than 0.5 px to a
/// pixel centre and none changes side.
fn separate_pinches(pts: &[[i64; 2]]) -> Ring {
    let n = pts.len();
    let mut seen: std::collections::HashMap<[i64; 2], u32> = std::collections::HashMap::new();
    for p in pts {
        *seen.entry(*p).or_insert(0) += 1;
    }
    (0..n)
        .map(|i| {
            let p = pts[i];
            let f = [p[0] as f64, p[1] as f64];
            if seen[&p] < 2 || n < 3 {
                return f;
            }
            let (a, b) = (pts[(i + n - 1) % n], pts[(i + 1) % n]);
            let din = [(p[0] - a[0]).signum() as f64, (p[1] - a[1]).signum() as f64];
            let dout = [(b[0] - p[0]).signum() as f64, (b[1] - p[1]).signum() as f64];
            // The ring turns right at a pinch: its own pixel lies towards d_out − d_in.
            let v = [dout[0] - din[0], dout[1] - din[1]];
            let len = (v[0] * v[0] + v[1] * v[1]).sqrt();
            if len == 0.0 {
                return f;
            }
            [f[0] + 0.05 * v[0] / len, f[1] + 0.05 * v[1] / len]
        })
        .collect()
}

/// Douglas–Peucker on a closed ring within `tol`, the tolerance raised (×1.5, up to 8×) while
/// more than `max_vertices` remain. Where the simplified ring would touch or cross itself, the
/// two edges involved get back the original corner farthest from each, until it does not.
pub fn simplify_ring(ring: &[[f64; 2]], tol: f64, max_vertices: usize) -> Ring {
    let n = ring.len();
    if tol <= 0.0 || n <= 4 {
        return ring.to_vec();
    }
    let mut t = tol;
    let mut kept = dp_closed(ring, t);
    while kept.len() > max_vertices.max(3) && t < 8.0 * tol {
        t *= 1.5;
        kept = dp_closed(ring, t);
    }
    let pick = |kept: &[usize]| -> Ring { kept.iter().map(|&i| ring[i]).collect() };
    for _ in 0..n {
        let pts = pick(&kept);
        let Some((a, b)) = first_crossing(&pts) else { return pts };
        let mut added = Vec::new();
        for e in [a, b] {
            let (i, j) = (kept[e], kept[(e + 1) % kept.len()]);
            let span = if j > i { j - i } else { j + n - i };
            let (p, q) = (ring[i], ring[j]);
            let far = (1..span)
                .map(|k| (i + k) % n)
                .max_by(|&x, &y| seg_dist(ring[x], p, q).total_cmp(&seg_dist(ring[y], p, q)));
            if let Some(f) = far {
                added.push(f);
            }
        }
        if added.is_empty() {
            break;
        }
        kept.extend(added);
        kept.sort_unstable();
        kept.dedup();
    }
    ring.to_vec()
}

/// Distance of `p` from the segment `a`–`b`.
fn seg_dist(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (vx, vy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = vx * vx + vy * vy;
    let t = if l2 == 0.0 { 0.0 } else { (((p[0] - a[0]) * vx + (p[1] - a[1]) * vy) / l2).clamp(0.0, 1.0) };
    ((p[0] - a[0] - t * vx).powi(2) + (p[1] - a[1] - t * vy).powi(2)).sqrt()
}

/// Douglas–Peucker on a closed ring, split at the vertex farthest from the first one: the indices
/// kept, ascending.
fn dp_closed(ring: &[[f64; 2]], tol: f64) -> Vec<usize> {
    let n = ring.len();
    let d2 = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
    let far = (0..n).max_by(|&i, &j| d2(ring[i], ring[0]).total_cmp(&d2(ring[j], ring[0]))).unwrap_or(0);
    if far == 0 {
        return (0..n).collect();
    }
    let mut keep = vec![false; n + 1];
    let chain: Vec<[f64; 2]> = ring.iter().copied().chain(std::iter::once(ring[0])).collect();
    dp_open(&chain, 0, far, tol, &mut keep);
    dp_open(&chain, far, n, tol, &mut keep);
    let kept: Vec<usize> = (0..n).filter(|&i| keep[i]).collect();
    if kept.len() < 3 {
        return (0..n).collect();
    }
    kept
}

/// Douglas–Peucker on `pts[i0..=i1]`, marking the kept indices (iterative: boundaries can have
/// many thousand corners).
fn dp_open(pts: &[[f64; 2]], i0: usize, i1: usize, tol: f64, keep: &mut [bool]) {
    keep[i0] = true;
    keep[i1] = true;
    let mut stack = vec![(i0, i1)];
    while let Some((i, j)) = stack.pop() {
        if j <= i + 1 {
            continue;
        }
        let (a, b) = (pts[i], pts[j]);
        let (vx, vy) = (b[0] - a[0], b[1] - a[1]);
        let len = (vx * vx + vy * vy).sqrt();
        let mut far = (i, -1.0f64);
        for (k, p) in pts.iter().enumerate().take(j).skip(i + 1) {
            let d = if len == 0.0 {
                ((p[0] - a[0]).powi(2) + (p[1] - a[1]).powi(2)).sqrt()
            } else {
                ((p[0] - a[0]) * vy - (p[1] - a[1]) * vx).abs() / len
            };
            if d > far.1 {
                far = (k, d);
            }
        }
        if far.1 > tol {
            keep[far.0] = true;
            stack.push((i, far.0));
            stack.push((far.0, j));
        }
    }
}

/// Whether two edges of the closed ring that do not share a vertex touch or cross (the rule
/// labels/raster.rs warns about).
pub fn crosses_itself(ring: &[[f64; 2]]) -> bool {
    first_crossing(ring).is_some()
}

/// The first pair of edges (edge k runs from vertex k to k + 1) that touch or cross without being
/// neighbours. Edges are bucketed by rows of their bounding boxes.
fn first_crossing(ring: &[[f64; 2]]) -> Option<(usize, usize)> {
    let n = ring.len();
    if n < 4 {
        return None;
    }
    let seg = |i: usize| (ring[i], ring[(i + 1) % n]);
    let (y0, y1) = ring.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p[1]), hi.max(p[1])));
    let rows = ((n as f64).sqrt().ceil() as usize).clamp(1, 256);
    let cell = ((y1 - y0) / rows as f64).max(1e-9);
    let mut buckets: Vec<Vec<usize>> = vec![Vec::new(); rows];
    for i in 0..n {
        let (a, b) = seg(i);
        let lo = (((a[1].min(b[1]) - y0) / cell).floor().max(0.0) as usize).min(rows - 1);
        let hi = (((a[1].max(b[1]) - y0) / cell).floor().max(0.0) as usize).min(rows - 1);
        for bucket in &mut buckets[lo..=hi] {
            bucket.push(i);
        }
    }
    for bucket in &buckets {
        for (x, &i) in bucket.iter().enumerate() {
            for &j in &bucket[x + 1..] {
                let adjacent = j == i + 1 || i == j + 1 || (i == 0 && j == n - 1) || (j == 0 && i == n - 1);
                if adjacent {
                    continue;
                }
                let (a, b) = seg(i);
                let (c, d) = seg(j);
                if touch_or_cross(a, b, c, d) {
                    return Some((i, j));
                }
            }
        }
    }
    None
}

fn touch_or_cross(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let cross = |o: [f64; 2], p: [f64; 2], q: [f64; 2]| (p[0] - o[0]) * (q[1] - o[1]) - (p[1] - o[1]) * (q[0] - o[0]);
    let (d1, d2, d3, d4) = (cross(a, b, c), cross(a, b, d), cross(c, d, a), cross(c, d, b));
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0)) && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0)) {
        return true;
    }
    let on = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| {
        r[0] >= p[0].min(q[0]) && r[0] <= p[0].max(q[0]) && r[1] >= p[1].min(q[1]) && r[1] <= p[1].max(q[1])
    };
    (d1 == 0.0 && on(a, b, c)) || (d2 == 0.0 && on(a, b, d)) || (d3 == 0.0 && on(c, d, a)) || (d4 == 0.0 && on(c, d, b))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Independent even-odd fill of regions minus holes at pixel centres.
    fn fill(p: &Polygons, w: usize, h: usize) -> Mask {
        let inside = |ring: &Ring, x: f64, y: f64| {
            let n = ring.len();
            let mut c = false;
            for i in 0..n {
                let (a, b) = (ring[i], ring[(i + 1) % n]);
                if (a[1] > y) != (b[1] > y) && a[0] + (y - a[1]) / (b[1] - a[1]) * (b[0] - a[0]) > x {
                    c = !c;
                }
            }
            c
        };
        let mut m = Mask::new(w, h);
        for r in 0..h {
            for c in 0..w {
                let (x, y) = (c as f64 + 0.5, r as f64 + 0.5);
                let v = p.regions.iter().any(|g| inside(g, x, y)) && !p.holes.iter().any(|g| inside(g, x, y));
                m.set(r, c, v);
            }
        }
        m
    }

    fn mask_of(rows: &[&str]) -> Mask {
        let mut m = Mask::new(rows[0].len(), rows.len());
        for (r, row) in rows.iter().enumerate() {
            for (c, ch) in row.chars().enumerate() {
                m.set(r, c, ch == '#');
            }
        }
        m
    }

    #[test]
    fn square_with_hole_and_island() {
        let m = mask_of(&[
            "#########",
            "#.......#",
            "#.#####.#",
            "#.#...#.#",
            "#.#.#.#.#",
            "#.#...#.#",
            "#.#####.#",
            "#.......#",
            "#########",
        ]);
        let p = polygons(&m);
        assert_eq!(p.regions.len(), 1, "{p:?}");
        assert_eq!(p.holes.len(), 2, "outer hole with the island bridged in, and the island's hole");
        assert_eq!(p.regions[0], vec![[0.0, 0.0], [9.0, 0.0], [9.0, 9.0], [0.0, 9.0]]);
        assert_eq!(fill(&p, 9, 9), m);
    }

    #[test]
    fn diagonal_touch_and_random_masks_round_trip() {
        let m = mask_of(&["#.", ".#"]);
        let p = polygons(&m);
        assert_eq!((p.regions.len(), p.holes.len()), (2, 0));
        assert_eq!(fill(&p, 2, 2), m);
        let ring = mask_of(&["###", "#.#", "###"]);
        assert_eq!(polygons(&ring).holes.len(), 1);
        // A hole touching its region's border only at a corner stays a hole (8-connected).
        let pinch = mask_of(&["####", "#..#", "#.##", "###."]);
        assert_eq!(fill(&polygons(&pinch), 4, 4), pinch);
        let mut state = 0x9e3779b97f4a7c15u64;
        for trial in 0..200 {
            let (w, h) = (1 + trial % 13, 1 + (trial * 7) % 11);
            let mut m = Mask::new(w, h);
            for v in &mut m.data {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                *v = state % 100 < 45 + (trial as u64 % 3) * 10;
            }
            assert_eq!(fill(&polygons(&m), w, h), m, "trial {trial}");
        }
    }

    fn xorshift(state: &mut u64) -> u64 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        *state
    }

    #[test]
    fn exact_outline_round_trips_and_never_touches_itself() {
        let exact = Outline {
            tolerance_px: 0.0,
            min_area_px: 0,
            min_share: 0.0,
            max_regions: usize::MAX,
            max_vertices: usize::MAX,
        };
        let mut state = 0x2545f4914f6cdd1du64;
        for trial in 0..200 {
            let (w, h) = (1 + trial % 13, 1 + (trial * 5) % 11);
            let mut m = Mask::new(w, h);
            for v in &mut m.data {
                *v = xorshift(&mut state) % 100 < 40 + (trial as u64 % 4) * 10;
            }
            let (p, stats) = outline(&m, &exact);
            assert_eq!(stats, OutlineCleanup::default());
            assert_eq!(fill(&p, w, h), m, "trial {trial}");
            for ring in &p.regions {
                assert!(!crosses_itself(ring), "trial {trial}: {ring:?}");
            }
        }
    }

    #[test]
    fn a_ragged_speckled_disc_becomes_one_short_polygon_with_its_hole() {
        // A disc of radius 60 with a ragged rim (±2 px), a 20 px hole, a pinhole and specks around.
        let (w, h) = (160usize, 160usize);
        let mut state = 7u64;
        let mut m = Mask::new(w, h);
        let mut truth = Mask::new(w, h);
        for r in 0..h {
            for c in 0..w {
                let (x, y) = (c as f64 + 0.5 - 80.0, r as f64 + 0.5 - 80.0);
                let d = (x * x + y * y).sqrt();
                let rim = 60.0 + (xorshift(&mut state) % 5) as f64 - 2.0;
                let in_hole = ((x - 15.0).powi(2) + y * y).sqrt() < 10.0;
                let speck = xorshift(&mut state) % 400 == 0;
                m.set(r, c, (d < rim && !in_hole) || speck);
                truth.set(r, c, d < 60.0 && !in_hole);
            }
        }
        m.set(80, 50, false); // a pinhole
        let (p, stats) = outline(&m, &Outline::default());
        assert_eq!(p.regions.len(), 1, "{} regions", p.regions.len());
        assert_eq!(p.holes.len(), 1, "{} holes", p.holes.len());
        assert!(stats.regions_dropped > 10 && stats.holes_filled >= 1, "{stats:?}");
        assert!(p.regions[0].len() <= 200, "{} vertices", p.regions[0].len());
        assert!(!crosses_itself(&p.regions[0]) && !crosses_itself(&p.holes[0]));
        let got = fill(&p, w, h);
        let iou = |a: &Mask, b: &Mask| {
            let inter = a.data.iter().zip(&b.data).filter(|(x, y)| **x && **y).count();
            let union = a.data.iter().zip(&b.data).filter(|(x, y)| **x || **y).count();
            inter as f64 / union as f64
        };
        // The rim's ±2 px teeth are what the tolerance is for: the outline stays within them.
        let (clean, _) = despeckle(&m, &Outline::default());
        assert!(iou(&got, &clean) > 0.97, "IoU with the mask {}", iou(&got, &clean));
        assert!(iou(&got, &truth) > 0.95, "IoU with the disc {}", iou(&got, &truth));
    }

    #[test]
    fn the_vertex_cap_raises_the_tolerance() {
        // A comb: 60 teeth of 2 px, far more corners than the cap at 1 px.
        let mut m = Mask::new(250, 20);
        for r in 0..20 {
            for c in 0..250 {
                m.set(r, c, r < 10 || (c / 2) % 2 == 0);
            }
        }
        let o = Outline { max_vertices: 40, ..Outline::default() };
        let (p, _) = outline(&m, &o);
        assert_eq!(p.regions.len(), 1);
        assert!(p.regions[0].len() <= 40, "{} vertices", p.regions[0].len());
        let (loose, _) = outline(&m, &Outline { max_vertices: usize::MAX, ..Outline::default() });
        assert!(loose.regions[0].len() > 200);
    }
}
