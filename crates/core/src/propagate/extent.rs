//! A plane's extent: the key-frame label polygons lifted onto the plane (world frame, metres),
//! projected into any target camera and scan-converted there to row spans.
//!
//! Lifting keeps the polygons exact (no grid in the plane), so an extent boundary lands on the
//! same pixel boundary in every frame however near or far it is. Polygons are clipped to the part
//! of the plane nearer than the fit's `max_depth` in the key frame and, in a target, to the part in
//! front of the camera (z ≥ near).
//!
//! Scan conversion uses the same pixel-centre rule as [`crate::labels::raster`] (pixel (c, r) is
//! inside when (c + 0.5, r + 0.5) is; even-odd per polygon; regions united, holes subtracted), but
//! produces row spans instead of a full mask: the claim step walks spans, so an extent costs what
//! it covers, not the whole image.
use crate::error::Result;
use crate::plane::Plane;
use nalgebra::{Unit, Vector2, Vector3};
use planeforge_colmap::{Camera, CameraModel, Pose};
use std::cell::Cell;

/// Two orthonormal directions spanning a plane with unit normal `n`.
pub fn basis(n: &Unit<Vector3<f64>>) -> (Vector3<f64>, Vector3<f64>) {
    let a = if n.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let u = n.cross(&a).normalize();
    let v = n.cross(&u);
    (u, v)
}

/// One key frame's part of an extent: its polygons on the world plane.
#[derive(Clone, Debug, Default)]
pub struct ExtentPart {
    pub key_frame: usize,
    pub regions: Vec<Vec<Vector3<f64>>>,
    pub holes: Vec<Vec<Vector3<f64>>>,
    /// The holes that are openings in the plane: cut out of every part of the extent.
    pub openings: Vec<Vec<Vector3<f64>>>,
}

/// A horizontal run of pixels [c0, c1) of one row.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct Span {
    pub row: u32,
    pub c0: u32,
    pub c1: u32,
}

fn is_pinhole(camera: &Camera) -> bool {
    matches!(camera.model, CameraModel::Pinhole | CameraModel::SimplePinhole)
}

/// Lifts a polygon given in map pixel coordinates onto `plane_cam` (camera frame of `camera`),
/// keeping the part whose plane depth lies in (0, max_depth]. Returns camera-frame points; empty
/// when nothing is left.
pub fn lift_polygon(
    polygon: &[[f64; 2]],
    camera: &Camera,
    plane_cam: &Plane,
    max_depth: f64,
) -> Result<Vec<Vector3<f64>>> {
    let plane = plane_cam.facing_origin();
    if polygon.len() < 3 || !(plane.d > 1e-9) {
        return Ok(Vec::new());
    }
    // Lens distortion bends straight image edges on the plane: subdivide them first.
    let pts = if is_pinhole(camera) { polygon.to_vec() } else { densify_2d(polygon, 4.0) };
    let mut rays = Vec::with_capacity(pts.len());
    for p in &pts {
        let r = camera.unproject(&Vector2::new(p[0], p[1]))?;
        rays.push(r / r.z);
    }
    // Plane depth along ray r is −d / (n·r): inside when n·r ≤ −d / max_depth (which implies in front).
    let limit = -plane.d / max_depth.max(1e-6);
    let g: Vec<f64> = rays.iter().map(|r| limit - plane.n.dot(r)).collect();
    let clipped = clip_by(&rays, &g);
    Ok(clipped
        .into_iter()
        .filter_map(|r| {
            let a = plane.n.dot(&r);
            (a < 0.0).then(|| r * (-plane.d / a))
        })
        .collect())
}

/// Sutherland–Hodgman against g ≥ 0, with g linear along edges.
fn clip_by(pts: &[Vector3<f64>], g: &[f64]) -> Vec<Vector3<f64>> {
    let n = pts.len();
    let mut out = Vec::with_capacity(n + 4);
    for i in 0..n {
        let j = (i + 1) % n;
        let (a, b, ga, gb) = (pts[i], pts[j], g[i], g[j]);
        if ga >= 0.0 {
            out.push(a);
        }
        if (ga >= 0.0) != (gb >= 0.0) {
            let t = ga / (ga - gb);
            out.push(a + (b - a) * t);
        }
    }
    out
}

fn densify_2d(polygon: &[[f64; 2]], max_len: f64) -> Vec<[f64; 2]> {
    let n = polygon.len();
    let mut out = Vec::with_capacity(n * 2);
    for i in 0..n {
        let (a, b) = (polygon[i], polygon[(i + 1) % n]);
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        let k = ((len / max_len).ceil() as usize).clamp(1, 256);
        for s in 0..k {
            let t = s as f64 / k as f64;
            out.push([a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t]);
        }
    }
    out
}

/// Projects a world polygon into a target camera: clipped to z ≥ `near`, projected, in map pixel
/// coordinates. Empty when nothing is in front.
pub fn project_polygon(
    polygon_world: &[Vector3<f64>],
    cam_from_world: &Pose,
    camera: &Camera,
    near: f64,
) -> Result<Vec<[f64; 2]>> {
    if polygon_world.len() < 3 {
        return Ok(Vec::new());
    }
    let cam: Vec<Vector3<f64>> =
        polygon_world.iter().map(|x| cam_from_world.rotation * x + cam_from_world.translation).collect();
    let g: Vec<f64> = cam.iter().map(|x| x.z - near).collect();
    if g.iter().all(|&v| v < 0.0) {
        return Ok(Vec::new());
    }
    let mut pts = clip_by(&cam, &g);
    if !is_pinhole(camera) {
        pts = densify_3d(&pts, camera)?;
    }
    let mut out = Vec::with_capacity(pts.len());
    for x in &pts {
        let p = camera.project(x)?;
        out.push([p.x, p.y]);
    }
    Ok(out)
}

/// Subdivides 3-D edges so that each piece projects to at most ~8 pixels (distortion bends them).
fn densify_3d(pts: &[Vector3<f64>], camera: &Camera) -> Result<Vec<Vector3<f64>>> {
    let n = pts.len();
    let mut proj = Vec::with_capacity(n);
    for x in pts {
        proj.push(camera.project(x)?);
    }
    let mut out = Vec::with_capacity(n * 2);
    for i in 0..n {
        let j = (i + 1) % n;
        let len = (proj[j] - proj[i]).norm();
        let k = ((len / 8.0).ceil() as usize).clamp(1, 128);
        for s in 0..k {
            out.push(pts[i] + (pts[j] - pts[i]) * (s as f64 / k as f64));
        }
    }
    Ok(out)
}

#[derive(Default)]
struct SpanBuffers {
    edges: Vec<(u32, u32, [f64; 2], f64)>,
    start: Vec<usize>,
    xs: Vec<f64>,
    fill: Vec<usize>,
}

thread_local! {
    static SPAN_BUFFERS: Cell<SpanBuffers> = Cell::new(SpanBuffers::default());
}

/// Intervals [c0, c1) of each row whose pixel centres lie inside one polygon (even-odd).
fn polygon_spans(polygon: &[[f64; 2]], width: usize, height: usize, out: &mut Vec<Span>) {
    let n = polygon.len();
    if n < 3 || width == 0 || height == 0 {
        return;
    }
    // Crossings of each row's centre line with the edges, gathered row by row (a counting sort:
    // most rows cross a polygon twice, so only their few crossings need ordering).
    let hf = height as f64;
    // Buffers of the thread, kept between polygons (a facade brings dozens of window holes).
    let mut buf = SPAN_BUFFERS.with(Cell::take);
    let SpanBuffers { edges, start, xs, fill } = &mut buf;
    edges.clear();
    let (mut rmin, mut rmax) = (u32::MAX, 0u32);
    for i in 0..n {
        let (p, q) = (polygon[i], polygon[(i + 1) % n]);
        if !(p[0].is_finite() && p[1].is_finite() && q[0].is_finite() && q[1].is_finite()) || p[1] == q[1] {
            continue;
        }
        let (lo, hi) = if p[1] < q[1] { (p, q) } else { (q, p) };
        // Rows with centre y = r + 0.5 in [lo.y, hi.y).
        let ra = (lo[1] - 0.5).ceil().clamp(0.0, hf) as u32;
        let rb = (hi[1] - 0.5).ceil().clamp(0.0, hf) as u32;
        if ra < rb {
            rmin = rmin.min(ra);
            rmax = rmax.max(rb);
            edges.push((ra, rb, lo, (hi[0] - lo[0]) / (hi[1] - lo[1])));
        }
    }
    let rows = (rmax.saturating_sub(rmin)) as usize;
    start.clear();
    start.resize(rows + 1, 0);
    for &(ra, rb, _, _) in edges.iter() {
        for r in ra..rb {
            start[(r - rmin) as usize + 1] += 1;
        }
    }
    for r in 0..rows {
        start[r + 1] += start[r];
    }
    xs.clear();
    xs.resize(start[rows], 0.0);
    fill.clear();
    fill.extend_from_slice(start);
    for &(ra, rb, lo, slope) in edges.iter() {
        for r in ra..rb {
            let y = r as f64 + 0.5;
            let k = (r - rmin) as usize;
            xs[fill[k]] = lo[0] + (y - lo[1]) * slope;
            fill[k] += 1;
        }
    }
    let wf = width as f64;
    for k in 0..rows {
        let row_xs = &mut xs[start[k]..start[k + 1]];
        row_xs.sort_unstable_by(f64::total_cmp);
        let row = rmin + k as u32;
        for pair in row_xs.chunks_exact(2) {
            let c0 = (pair[0] - 0.5).ceil().clamp(0.0, wf) as u32;
            let c1 = (pair[1] - 0.5).ceil().clamp(0.0, wf) as u32;
            if c1 > c0 {
                out.push(Span { row, c0, c1 });
            }
        }
    }
    SPAN_BUFFERS.with(|c| c.set(buf));
}

/// Sorts spans and merges overlapping or touching ones of the same row.
pub fn union(mut spans: Vec<Span>) -> Vec<Span> {
    // Stable sort: spans arrive as a few runs already in order (one per polygon), which it merges.
    spans.sort();
    let mut out: Vec<Span> = Vec::with_capacity(spans.len());
    for s in spans {
        match out.last_mut() {
            Some(last) if last.row == s.row && s.c0 <= last.c1 => last.c1 = last.c1.max(s.c1),
            _ => out.push(s),
        }
    }
    out
}

/// `a` minus `b`, both sorted and merged.
pub fn subtract(a: &[Span], b: &[Span]) -> Vec<Span> {
    let mut out = Vec::with_capacity(a.len());
    let mut j = 0;
    for s in a {
        while j < b.len() && (b[j].row < s.row || (b[j].row == s.row && b[j].c1 <= s.c0)) {
            j += 1;
        }
        let mut start = s.c0;
        let mut k = j;
        while k < b.len() && b[k].row == s.row && b[k].c0 < s.c1 {
            if b[k].c0 > start {
                out.push(Span { row: s.row, c0: start, c1: b[k].c0 });
            }
            start = start.max(b[k].c1);
            k += 1;
        }
        if start < s.c1 {
            out.push(Span { row: s.row, c0: start, c1: s.c1 });
        }
    }
    out
}

/// Scan-converts regions minus holes (pixel coordinates of a `width`×`height` map).
pub fn spans_of(regions: &[Vec<[f64; 2]>], holes: &[Vec<[f64; 2]>], width: usize, height: usize) -> Vec<Span> {
    let mut r = Vec::new();
    for p in regions {
        polygon_spans(p, width, height, &mut r);
    }
    let r = union(r);
    if holes.is_empty() || r.is_empty() {
        return r;
    }
    let mut h = Vec::new();
    for p in holes {
        polygon_spans(p, width, height, &mut h);
    }
    subtract(&r, &union(h))
}

/// The pixels of a target map whose rays meet the plane inside these extent parts.
pub fn project_extent(parts: &[ExtentPart], cam_from_world: &Pose, camera: &Camera, near: f64) -> Result<Vec<Span>> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut all = Vec::new();
    let mut cut = Vec::new();
    for part in parts {
        for p in &part.openings {
            let q = project_polygon(p, cam_from_world, camera, near)?;
            if q.len() >= 3 {
                polygon_spans(&q, w, h, &mut cut);
            }
        }
        let mut regions = Vec::with_capacity(part.regions.len());
        for p in &part.regions {
            let q = project_polygon(p, cam_from_world, camera, near)?;
            if q.len() >= 3 {
                regions.push(q);
            }
        }
        if regions.is_empty() {
            continue;
        }
        let mut holes = Vec::with_capacity(part.holes.len());
        for p in &part.holes {
            let q = project_polygon(p, cam_from_world, camera, near)?;
            if q.len() >= 3 {
                holes.push(q);
            }
        }
        all.extend(spans_of(&regions, &holes, w, h));
    }
    let all = union(all);
    if cut.is_empty() {
        return Ok(all);
    }
    Ok(subtract(&all, &union(cut)))
}

/// Number of pixels in sorted, merged spans.
pub fn area(spans: &[Span]) -> usize {
    spans.iter().map(|s| (s.c1 - s.c0) as usize).sum()
}

/// Pixels in both span sets (each sorted and merged).
pub fn intersection_area(a: &[Span], b: &[Span]) -> usize {
    let (mut i, mut j, mut n) = (0, 0, 0usize);
    while i < a.len() && j < b.len() {
        let (x, y) = (a[i], b[j]);
        if x.row != y.row {
            if x.row < y.row {
                i += 1;
            } else {
                j += 1;
            }
            continue;
        }
        let lo = x.c0.max(y.c0);
        let hi = x.c1.min(y.c1);
        if hi > lo {
            n += (hi - lo) as usize;
        }
        if x.c1 < y.c1 {
            i += 1;
        } else {
            j += 1;
        }
    }
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spans_follow_the_pixel_centre_rule() {
        // The square (1,1)–(3,3) covers exactly the 4 pixels (1..3) × (1..3).
        let sq = vec![[1.0, 1.0], [3.0, 1.0], [3.0, 3.0], [1.0, 3.0]];
        let s = spans_of(&[sq.clone()], &[], 5, 5);
        assert_eq!(s, vec![Span { row: 1, c0: 1, c1: 3 }, Span { row: 2, c0: 1, c1: 3 }]);
        // A hole in the middle of a 6×6 square, and a second region overlapping the first (union).
        let big = vec![[0.0, 0.0], [6.0, 0.0], [6.0, 6.0], [0.0, 6.0]];
        let hole = vec![[2.0, 2.0], [4.0, 2.0], [4.0, 4.0], [2.0, 4.0]];
        let over = vec![[5.0, 0.0], [8.0, 0.0], [8.0, 1.0], [5.0, 1.0]];
        let s = spans_of(&[big, over], &[hole], 10, 10);
        assert_eq!(area(&s), 36 - 4 + 2);
        assert_eq!(s[0], Span { row: 0, c0: 0, c1: 8 });
        assert_eq!(s[2], Span { row: 2, c0: 0, c1: 2 });
        assert_eq!(s[3], Span { row: 2, c0: 4, c1: 6 });
        // Clipped to the map.
        let off = vec![[-5.0, -5.0], [2.0, -5.0], [2.0, 2.0], [-5.0, 2.0]];
        assert_eq!(area(&spans_of(&[off], &[], 10, 10)), 4);
    }

    #[test]
    fn intersection_of_spans() {
        let a =
            union(vec![Span { row: 0, c0: 0, c1: 5 }, Span { row: 1, c0: 2, c1: 4 }, Span { row: 3, c0: 0, c1: 9 }]);
        let b =
            union(vec![Span { row: 0, c0: 3, c1: 9 }, Span { row: 1, c0: 0, c1: 1 }, Span { row: 3, c0: 1, c1: 2 }]);
        assert_eq!(intersection_area(&a, &b), 2 + 1);
        assert_eq!(area(&subtract(&a, &b)), area(&a) - 3);
    }

    #[test]
    fn basis_is_orthonormal_and_in_the_plane() {
        for n in [Vector3::new(0.0, -1.0, 0.0), Vector3::new(1.0, 0.0, 0.0), Vector3::new(0.3, 0.4, -0.8)] {
            let n = Unit::new_normalize(n);
            let (u, v) = basis(&n);
            assert!(u.dot(&n).abs() < 1e-12 && v.dot(&n).abs() < 1e-12 && u.dot(&v).abs() < 1e-12);
            assert!((u.norm() - 1.0).abs() < 1e-12 && (v.norm() - 1.0).abs() < 1e-12);
        }
    }
}
