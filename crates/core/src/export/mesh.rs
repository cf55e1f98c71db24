//! The piecewise-planar reconstruction as a mesh: each global plane becomes one coloured patch
//! covering its extent, plus a frustum per camera.
//!
//! Extent: every `stride`-th labelled pixel of every frame is lifted onto its frame's camera plane
//! (ray through the pixel centre, up to `max_depth_m`), moved to the world frame and projected
//! into 2-D coordinates on the plane. `Extent::Cells` marks the `cell_m`-sized squares those points
//! fall in, closes one-cell gaps, and meshes the cells (the shape with its holes: windows stay
//! open); `Extent::Hull` triangulates the convex hull as a fan.
use super::colour::plane_colour;
use super::ply::{Face, Mesh};
use super::project::Propagated;
use super::Progress;
use crate::error::{Error, Result};
use nalgebra::{Point3, Vector2, Vector3};
use rayon::prelude::*;
use std::collections::{BTreeMap, HashMap, HashSet};

#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Extent {
    Cells,
    Hull,
}

impl std::str::FromStr for Extent {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Extent, String> {
        match s {
            "cells" => Ok(Extent::Cells),
            "hull" => Ok(Extent::Hull),
            _ => Err(format!("unknown extent {s:?}: expected cells or hull")),
        }
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct MeshOptions {
    pub extent: Extent,
    /// Cell size on the plane, metres.
    pub cell_m: f64,
    /// Pixels farther than this are not lifted (the far road would swamp the mesh).
    pub max_depth_m: f64,
    /// Lift every `stride`-th pixel in x and y.
    pub stride: usize,
    pub frusta: bool,
    /// Depth of the drawn frusta, metres.
    pub frustum_m: f64,
}

impl Default for MeshOptions {
    fn default() -> Self {
        MeshOptions { extent: Extent::Cells, cell_m: 0.25, max_depth_m: 40.0, stride: 2, frusta: true, frustum_m: 0.6 }
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct PlanePatch {
    pub plane_id: u32,
    pub class: Option<String>,
    /// World plane [nx, ny, nz, d], metres.
    pub plane: [f64; 4],
    pub frames: usize,
    pub triangles: usize,
    /// Area of the patch, m².
    pub area_m2: f64,
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct MeshReport {
    pub planes: Vec<PlanePatch>,
    pub cameras: usize,
    pub vertices: usize,
    pub faces: usize,
}

struct Basis {
    origin: Vector3<f64>,
    u: Vector3<f64>,
    v: Vector3<f64>,
}

impl Basis {
    fn new(n: Vector3<f64>, d: f64) -> Basis {
        let n = n.normalize();
        let a = if n.x.abs() < 0.6 { Vector3::x() } else { Vector3::y() };
        let u = n.cross(&a).normalize();
        let v = n.cross(&u);
        Basis { origin: -d * n, u, v }
    }
    fn to2(&self, x: &Vector3<f64>) -> Vector2<f64> {
        let r = x - self.origin;
        Vector2::new(r.dot(&self.u), r.dot(&self.v))
    }
    fn to3(&self, p: Vector2<f64>) -> [f32; 3] {
        let x = self.origin + self.u * p.x + self.v * p.y;
        [x.x as f32, x.y as f32, x.z as f32]
    }
}

/// Per plane: occupied cells or hull points, and how many frames contributed.
#[derive(Default)]
struct Acc {
    cells: HashSet<(i64, i64)>,
    points: Vec<Vector2<f64>>,
    frames: usize,
}

pub fn build(p: &Propagated, opts: &MeshOptions, progress: &dyn Progress) -> Result<(Mesh, MeshReport)> {
    if !(opts.cell_m > 0.0) || opts.stride == 0 || !(opts.max_depth_m > 0.0) {
        return Err(Error::Invalid("cell size, stride and max depth must be positive".into()));
    }
    // One world plane per id: the record of the frame that sees most of it.
    let mut planes: BTreeMap<u32, (u64, [f64; 3], f64, Option<String>)> = BTreeMap::new();
    for f in &p.frames {
        for l in &f.planes.labels {
            let e = planes.entry(l.plane_id).or_insert((0, l.n_world, l.d_world, l.class.clone()));
            if l.pixels > e.0 {
                *e = (l.pixels, l.n_world, l.d_world, l.class.clone());
            }
        }
    }
    let bases: BTreeMap<u32, Basis> =
        planes.iter().map(|(id, (_, n, d, _))| (*id, Basis::new(Vector3::from(*n), *d))).collect();
    progress.start(p.frames.len() as u64, "mesh");
    let per_frame: Vec<HashMap<u32, Acc>> = p
        .frames
        .par_iter()
        .map(|f| {
            let r = lift_frame(p, f, &bases, opts);
            progress.advance(1);
            r
        })
        .collect::<Result<_>>()?;
    progress.finish();
    let mut acc: BTreeMap<u32, Acc> = BTreeMap::new();
    for fr in per_frame {
        for (id, a) in fr {
            let e = acc.entry(id).or_default();
            e.cells.extend(a.cells);
            e.points.extend(a.points);
            e.points = convex_hull(&e.points);
            e.frames += 1;
        }
    }
    let mut mesh = Mesh::default();
    let mut report = Vec::new();
    for (id, a) in &acc {
        let b = &bases[id];
        let colour = plane_colour(*id);
        let before = mesh.faces.len();
        let area = match opts.extent {
            Extent::Cells => mesh_cells(&mut mesh, b, &close_cells(&a.cells), opts.cell_m, *id as i32, colour),
            Extent::Hull => mesh_hull(&mut mesh, b, &a.points, *id as i32, colour),
        };
        let (_, n, d, class) = &planes[id];
        report.push(PlanePatch {
            plane_id: *id,
            class: class.clone(),
            plane: [n[0], n[1], n[2], *d],
            frames: a.frames,
            triangles: mesh.faces.len() - before,
            area_m2: area,
        });
    }
    let mut cameras = 0;
    if opts.frusta {
        for f in &p.frames {
            add_frustum(&mut mesh, p, f, opts.frustum_m)?;
            cameras += 1;
        }
    }
    let (vertices, faces) = (mesh.vertices.len(), mesh.faces.len());
    Ok((mesh, MeshReport { planes: report, cameras, vertices, faces }))
}

fn lift_frame(
    p: &Propagated,
    f: &super::project::PropagatedFrame,
    bases: &BTreeMap<u32, Basis>,
    opts: &MeshOptions,
) -> Result<HashMap<u32, Acc>> {
    let labels = p.labels(f)?;
    let cam = p.camera(f);
    let world_from_cam = p.pose_metres(f).inverse();
    let mut by_label: [Option<(u32, Vector3<f64>, f64)>; 256] = [None; 256];
    for l in &f.planes.labels {
        by_label[l.label as usize] = Some((l.plane_id, Vector3::from(l.n_cam), l.d_cam));
    }
    let mut out: HashMap<u32, Acc> = HashMap::new();
    let (w, h) = (labels.width() as usize, labels.height() as usize);
    for r in (opts.stride / 2..h).step_by(opts.stride) {
        for c in (opts.stride / 2..w).step_by(opts.stride) {
            let Some((id, n, d)) = by_label[labels.as_raw()[r * w + c] as usize] else { continue };
            let Ok(ray) = cam.unproject(&Vector2::new(c as f64 + 0.5, r as f64 + 0.5)) else { continue };
            let den = n.dot(&ray);
            if den.abs() < 1e-12 {
                continue;
            }
            let z = -d / den;
            if !(z > 0.0 && z <= opts.max_depth_m) {
                continue;
            }
            let xw = world_from_cam.transform(&Point3::from(ray * z)).coords;
            let Some(b) = bases.get(&id) else { continue };
            let q = b.to2(&xw);
            let a = out.entry(id).or_default();
            match opts.extent {
                Extent::Cells => {
                    a.cells.insert(((q.x / opts.cell_m).floor() as i64, (q.y / opts.cell_m).floor() as i64));
                }
                Extent::Hull => a.points.push(q),
            }
        }
    }
    for a in out.values_mut() {
        a.points = convex_hull(&a.points);
    }
    Ok(out)
}

/// Morphological closing by one cell (dilate, then erode) to fill sampling gaps.
fn close_cells(cells: &HashSet<(i64, i64)>) -> Vec<(i64, i64)> {
    let n8 = |(x, y): (i64, i64)| (-1..=1).flat_map(move |dx| (-1..=1).map(move |dy| (x + dx, y + dy)));
    let dilated: HashSet<(i64, i64)> = cells.iter().flat_map(|&c| n8(c)).collect();
    let mut closed: Vec<(i64, i64)> =
        dilated.iter().copied().filter(|&c| n8(c).all(|q| dilated.contains(&q))).collect();
    closed.sort_unstable();
    closed
}

fn mesh_cells(mesh: &mut Mesh, b: &Basis, cells: &[(i64, i64)], s: f64, id: i32, colour: [u8; 3]) -> f64 {
    let mut index: HashMap<(i64, i64), u32> = HashMap::new();
    let mut vid = |mesh: &mut Mesh, k: (i64, i64)| -> u32 {
        *index.entry(k).or_insert_with(|| mesh.add_vertex(b.to3(Vector2::new(k.0 as f64 * s, k.1 as f64 * s)), colour))
    };
    for &(x, y) in cells {
        let q = [vid(mesh, (x, y)), vid(mesh, (x + 1, y)), vid(mesh, (x + 1, y + 1)), vid(mesh, (x, y + 1))];
        mesh.faces.push(Face { v: [q[0], q[1], q[2]], plane_id: id, camera: -1 });
        mesh.faces.push(Face { v: [q[0], q[2], q[3]], plane_id: id, camera: -1 });
    }
    cells.len() as f64 * s * s
}

fn mesh_hull(mesh: &mut Mesh, b: &Basis, hull: &[Vector2<f64>], id: i32, colour: [u8; 3]) -> f64 {
    if hull.len() < 3 {
        return 0.0;
    }
    let ids: Vec<u32> = hull.iter().map(|&q| mesh.add_vertex(b.to3(q), colour)).collect();
    let mut area = 0.0;
    for i in 1..hull.len() - 1 {
        mesh.faces.push(Face { v: [ids[0], ids[i], ids[i + 1]], plane_id: id, camera: -1 });
        let (e1, e2) = (hull[i] - hull[0], hull[i + 1] - hull[0]);
        area += 0.5 * (e1.x * e2.y - e1.y * e2.x);
    }
    area
}

/// Counter-clockwise convex hull (Andrew's monotone chain), no collinear points.
pub fn convex_hull(points: &[Vector2<f64>]) -> Vec<Vector2<f64>> {
    let mut pts: Vec<Vector2<f64>> = points.iter().copied().filter(|p| p.x.is_finite() && p.y.is_finite()).collect();
    pts.sort_by(|a, b| a.x.total_cmp(&b.x).then(a.y.total_cmp(&b.y)));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let cross =
        |o: Vector2<f64>, a: Vector2<f64>, b: Vector2<f64>| (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x);
    let mut hull: Vec<Vector2<f64>> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &Vector2<f64>>> =
            if pass == 0 { Box::new(pts.iter()) } else { Box::new(pts.iter().rev()) };
        for &p in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

fn add_frustum(mesh: &mut Mesh, p: &Propagated, f: &super::project::PropagatedFrame, depth: f64) -> Result<()> {
    let cam = p.camera(f);
    let world_from_cam = p.pose_metres(f).inverse();
    let (w, h) = (cam.width as f64, cam.height as f64);
    let (fx, fy, cx, cy) = cam.focal_principal()?;
    let key = f.planes.quality.source_key_frames == [f.stem.clone()];
    let colour = if key { [255, 140, 0] } else { [150, 150, 160] };
    let apex = world_from_cam.translation;
    let a = mesh.add_vertex([apex.x as f32, apex.y as f32, apex.z as f32], colour);
    let corners: Vec<u32> = [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)]
        .iter()
        .map(|&(u, v)| {
            let ray =
                cam.unproject(&Vector2::new(u, v)).unwrap_or_else(|_| Vector3::new((u - cx) / fx, (v - cy) / fy, 1.0));
            let x = world_from_cam.transform(&Point3::from(ray * depth));
            mesh.add_vertex([x.x as f32, x.y as f32, x.z as f32], colour)
        })
        .collect();
    for i in 0..4 {
        mesh.faces.push(Face { v: [a, corners[i], corners[(i + 1) % 4]], plane_id: -1, camera: f.index as i32 });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hull_of_square_with_inner_points() {
        let pts: Vec<Vector2<f64>> = [(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0), (1.0, 1.0), (1.0, 0.0)]
            .iter()
            .map(|&(x, y)| Vector2::new(x, y))
            .collect();
        let h = convex_hull(&pts);
        assert_eq!(h.len(), 4);
        let area: f64 = (0..4).map(|i| h[i].x * h[(i + 1) % 4].y - h[(i + 1) % 4].x * h[i].y).sum::<f64>() / 2.0;
        assert!((area - 4.0).abs() < 1e-12);
    }

    #[test]
    fn closing_fills_a_one_cell_gap_but_keeps_a_big_hole() {
        let mut cells = HashSet::new();
        for x in 0..10 {
            for y in 0..10 {
                let in_hole = (3..7).contains(&x) && (3..7).contains(&y);
                if !in_hole && (x, y) != (1, 1) {
                    cells.insert((x, y));
                }
            }
        }
        let closed: HashSet<_> = close_cells(&cells).into_iter().collect();
        assert!(closed.contains(&(1, 1)));
        assert!(!closed.contains(&(5, 5)));
        assert_eq!(closed.len(), 100 - 16);
    }
}
