//! The planar prior (ACMP): confident pixels and the sparse model's points, triangulated in the
//! image, give a plane per triangle; each pixel inside one gets that plane as a hypothesis and as
//! a soft preference. Streets are made of planes, and the prior carries the depth of textured
//! pixels across texture-less road and walls between them.
use crate::patchmatch::State;
use crate::view::Intrinsics;
use delaunator::{triangulate, Point};

/// Per-pixel prior plane: depth (0 = none) and unit normal in the camera frame.
#[derive(Clone, Debug)]
pub struct Prior {
    pub depth: Vec<f32>,
    pub normal: Vec<[f32; 3]>,
    /// Number of support points and triangles used.
    pub support: usize,
    pub triangles: usize,
}

/// A support point: pixel position and the camera-frame 3-D point.
#[derive(Clone, Copy, Debug)]
pub struct Support {
    pub x: f32,
    pub y: f32,
    pub point: [f32; 3],
}

/// Cell size for picking one confident pixel, and the cost below which a pixel is confident.
const CELL: usize = 5;
const MAX_SUPPORT_COST: f32 = 0.15;
/// Triangles whose corners differ in depth by more than this factor straddle an edge.
const MAX_DEPTH_RATIO: f32 = 1.6;

/// The lowest-cost pixel of each 5×5 cell, where that cost is below the confidence threshold.
pub fn confident(st: &State, k: &Intrinsics) -> Vec<Support> {
    let mut out = Vec::new();
    for cy in (0..st.height).step_by(CELL) {
        for cx in (0..st.width).step_by(CELL) {
            let mut best: Option<(f32, usize, usize)> = None;
            for row in cy..(cy + CELL).min(st.height) {
                for col in cx..(cx + CELL).min(st.width) {
                    let c = st.cost[row * st.width + col];
                    if c < MAX_SUPPORT_COST && best.is_none_or(|b| c < b.0) {
                        best = Some((c, col, row));
                    }
                }
            }
            if let Some((_, col, row)) = best {
                let d = st.depth[row * st.width + col];
                let r = k.ray(col, row);
                out.push(Support { x: col as f32 + 0.5, y: row as f32 + 0.5, point: [d * r[0], d * r[1], d] });
            }
        }
    }
    out
}

fn sub(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}
fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Triangulates the support points and rasterises each triangle's plane.
pub fn build(width: usize, height: usize, k: &Intrinsics, support: &[Support]) -> Prior {
    let mut depth = vec![0f32; width * height];
    let mut normal = vec![[0f32; 3]; width * height];
    let pts: Vec<Point> = support.iter().map(|s| Point { x: s.x as f64, y: s.y as f64 }).collect();
    let tri = triangulate(&pts);
    let mut used = 0;
    for t in tri.triangles.chunks_exact(3) {
        let (a, b, c) = (support[t[0]], support[t[1]], support[t[2]]);
        let zs = [a.point[2], b.point[2], c.point[2]];
        let (zmin, zmax) = (zs.iter().cloned().fold(f32::MAX, f32::min), zs.iter().cloned().fold(0.0, f32::max));
        if !(zmin > 0.0) || zmax > MAX_DEPTH_RATIO * zmin {
            continue;
        }
        let nrm = cross(sub(b.point, a.point), sub(c.point, a.point));
        let len = dot(nrm, nrm).sqrt();
        if !(len > 1e-12) {
            continue;
        }
        let mut n = [nrm[0] / len, nrm[1] / len, nrm[2] / len];
        if dot(n, a.point) > 0.0 {
            n = [-n[0], -n[1], -n[2]];
        }
        let p = -dot(n, a.point);
        // Image-space barycentric rasterisation of pixel centres.
        let (x0, x1) =
            (a.x.min(b.x).min(c.x).floor().max(0.0) as usize, (a.x.max(b.x).max(c.x).ceil() as usize).min(width));
        let (y0, y1) =
            (a.y.min(b.y).min(c.y).floor().max(0.0) as usize, (a.y.max(b.y).max(c.y).ceil() as usize).min(height));
        let area = (b.x - a.x) * (c.y - a.y) - (c.x - a.x) * (b.y - a.y);
        if area.abs() < 1e-3 {
            continue;
        }
        used += 1;
        for row in y0..y1 {
            for col in x0..x1 {
                let (px, py) = (col as f32 + 0.5, row as f32 + 0.5);
                let w0 = ((b.x - px) * (c.y - py) - (c.x - px) * (b.y - py)) / area;
                let w1 = ((c.x - px) * (a.y - py) - (a.x - px) * (c.y - py)) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                    continue;
                }
                let r = k.ray(col, row);
                let nr = dot(n, r);
                if nr > -0.05 * dot(r, r).sqrt() {
                    continue;
                }
                let d = -p / nr;
                if d > 0.0 {
                    depth[row * width + col] = d;
                    normal[row * width + col] = n;
                }
            }
        }
    }
    Prior { depth, normal, support: support.len(), triangles: used }
}
