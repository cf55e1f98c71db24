//! A uniform 2-D grid over the street's ground plan: each cell lists the primitives whose bounds
//! overlap it, and rays walk the cells front to back (Amanatides–Woo), stopping at the first
//! cell that ends beyond the nearest hit so far. The road plane z = 0 bounds every downward ray.
use super::layout::Street;
use super::prim::Hit;
use super::texture::{Material, RoadCoords};
use nalgebra::{Point3, Vector3};

const CELL: f64 = 4.0;

/// The primitives a ray tested most recently. A facade spans many cells; testing it again in
/// the next cell, with a limit that can only have shrunk, cannot find anything new, so a
/// repeat is skipped (the image is the same, bit for bit).
struct Mailbox {
    ids: [u32; 16],
    next: usize,
}

impl Default for Mailbox {
    fn default() -> Mailbox {
        Mailbox { ids: [u32::MAX; 16], next: 0 }
    }
}

impl Mailbox {
    #[inline]
    fn first_visit(&mut self, id: u32) -> bool {
        if self.ids.contains(&id) {
            return false;
        }
        self.ids[self.next % 16] = id;
        self.next += 1;
        true
    }
}

pub struct Grid {
    x0: f64,
    y0: f64,
    nx: usize,
    ny: usize,
    /// Primitive ids per cell: start offsets into `items` (len nx·ny + 1).
    offsets: Vec<u32>,
    items: Vec<u32>,
    /// Block whose frame gives road markings, per cell.
    block_of: Vec<u16>,
    n_panels: u32,
    top: f64,
}

impl Grid {
    pub fn new(street: &Street) -> Grid {
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        let mut bounds = Vec::with_capacity(street.panels.len() + street.solids.len());
        for p in &street.panels {
            bounds.push(p.bounds());
        }
        for s in &street.solids {
            bounds.push(s.bounds());
        }
        for (l, h) in &bounds {
            lo = [lo[0].min(l.x), lo[1].min(l.y)];
            hi = [hi[0].max(h.x), hi[1].max(h.y)];
        }
        let x0 = lo[0] - CELL;
        let y0 = lo[1] - CELL;
        let nx = ((hi[0] - x0) / CELL).ceil() as usize + 2;
        let ny = ((hi[1] - y0) / CELL).ceil() as usize + 2;
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); nx * ny];
        for (i, (l, h)) in bounds.iter().enumerate() {
            let cx0 = ((l.x - x0) / CELL).floor().max(0.0) as usize;
            let cy0 = ((l.y - y0) / CELL).floor().max(0.0) as usize;
            let cx1 = (((h.x - x0) / CELL).floor() as usize).min(nx - 1);
            let cy1 = (((h.y - y0) / CELL).floor() as usize).min(ny - 1);
            for cy in cy0..=cy1 {
                for cx in cx0..=cx1 {
                    lists[cy * nx + cx].push(i as u32);
                }
            }
        }
        let mut offsets = Vec::with_capacity(nx * ny + 1);
        let mut items = Vec::new();
        for l in &lists {
            offsets.push(items.len() as u32);
            items.extend_from_slice(l);
        }
        offsets.push(items.len() as u32);
        // Road markings follow the block nearest to each cell's centre.
        let mut block_of = vec![0u16; nx * ny];
        for cy in 0..ny {
            for cx in 0..nx {
                let (x, y) = (x0 + (cx as f64 + 0.5) * CELL, y0 + (cy as f64 + 0.5) * CELL);
                let mut best = (f64::INFINITY, 0usize);
                for (k, b) in street.centreline.blocks.iter().enumerate() {
                    let (a, across) = b.local(x, y);
                    let outside = if a < 0.0 {
                        -a
                    } else if a > b.length {
                        a - b.length
                    } else {
                        0.0
                    };
                    let dist = outside.max(across.abs() * 0.25);
                    if dist < best.0 {
                        best = (dist, k);
                    }
                }
                block_of[cy * nx + cx] = best.1 as u16;
            }
        }
        Grid { x0, y0, nx, ny, offsets, items, block_of, n_panels: street.panels.len() as u32, top: street.top + 0.5 }
    }

    #[inline]
    fn test(&self, street: &Street, id: u32, o: &Point3<f64>, dir: &Vector3<f64>, t_max: f64) -> Option<Hit> {
        if id < self.n_panels {
            street.panels[id as usize].intersect(o, dir, t_max, id)
        } else {
            street.solids[(id - self.n_panels) as usize].intersect(o, dir, t_max, id)
        }
    }

    /// Nearest hit along o + t·dir with t < t_far, including the road.
    pub fn trace(&self, street: &Street, o: &Point3<f64>, dir: &Vector3<f64>, t_far: f64) -> Option<Hit> {
        let mut t_end = t_far;
        let mut road = None;
        if dir.z < 0.0 {
            let t = -o.z / dir.z;
            if t > 1e-6 && t < t_end {
                t_end = t;
                road = Some(t);
            }
        }
        if dir.z > 0.0 {
            t_end = t_end.min(((self.top - o.z) / dir.z).max(0.0));
        }
        let mut best: Option<Hit> = None;
        let mut tested = Mailbox::default();
        self.walk(o, dir, t_end, |ids, t_exit| {
            let limit = best.map_or(t_end, |h| h.t);
            let mut limit = limit;
            for &id in ids {
                if !tested.first_visit(id) {
                    continue;
                }
                if let Some(h) = self.test(street, id, o, dir, limit) {
                    limit = h.t;
                    best = Some(h);
                }
            }
            best.is_some_and(|h| h.t <= t_exit)
        });
        if best.is_none() {
            if let Some(t) = road {
                let p = o + dir * t;
                return Some(Hit {
                    t,
                    normal: Vector3::z(),
                    plane: 0,
                    material: Material::Asphalt,
                    uv: [p.x, p.y],
                    object: u32::MAX,
                });
            }
        }
        best
    }

    /// Whether anything blocks o + t·dir for 0 < t < t_far (shadow rays; the road never does).
    pub fn occluded(&self, street: &Street, o: &Point3<f64>, dir: &Vector3<f64>, t_far: f64) -> bool {
        let mut t_end = t_far;
        if dir.z > 0.0 {
            t_end = t_end.min(((self.top - o.z) / dir.z).max(0.0));
        }
        let mut hit = false;
        let mut tested = Mailbox::default();
        self.walk(o, dir, t_end, |ids, _| {
            hit = ids.iter().any(|&id| tested.first_visit(id) && self.test(street, id, o, dir, t_end).is_some());
            hit
        });
        hit
    }

    /// Road coordinates for markings at a road point.
    pub fn road_coords(&self, street: &Street, x: f64, y: f64) -> RoadCoords {
        let cx = (((x - self.x0) / CELL).floor().max(0.0) as usize).min(self.nx - 1);
        let cy = (((y - self.y0) / CELL).floor().max(0.0) as usize).min(self.ny - 1);
        let b = &street.centreline.blocks[self.block_of[cy * self.nx + cx] as usize];
        let (along, across) = b.local(x, y);
        RoadCoords { along, across, length: b.length, half_width: street.half_width, parking: street.parking }
    }

    /// Visits the cells the ray crosses for t in [0, t_end], front to back; `visit(ids, t_exit)`
    /// returns true to stop.
    fn walk(&self, o: &Point3<f64>, dir: &Vector3<f64>, t_end: f64, mut visit: impl FnMut(&[u32], f64) -> bool) {
        let (w, h) = (self.nx as f64 * CELL, self.ny as f64 * CELL);
        let (px, py) = (o.x - self.x0, o.y - self.y0);
        // Clip the ray to the grid rectangle.
        let mut t0: f64 = 0.0;
        let mut t1 = t_end;
        for (p, d, size) in [(px, dir.x, w), (py, dir.y, h)] {
            if d.abs() < 1e-15 {
                if p < 0.0 || p >= size {
                    return;
                }
            } else {
                let (a, b) = ((0.0 - p) / d, (size - p) / d);
                let (a, b) = if a < b { (a, b) } else { (b, a) };
                t0 = t0.max(a);
                t1 = t1.min(b);
            }
        }
        if t0 > t1 {
            return;
        }
        let sx = px + dir.x * t0;
        let sy = py + dir.y * t0;
        let mut cx = ((sx / CELL).floor() as i64).clamp(0, self.nx as i64 - 1);
        let mut cy = ((sy / CELL).floor() as i64).clamp(0, self.ny as i64 - 1);
        let step_x = if dir.x > 0.0 { 1 } else { -1 };
        let step_y = if dir.y > 0.0 { 1 } else { -1 };
        let next = |c: i64, d: f64, p: f64, step: i64| -> f64 {
            if d.abs() < 1e-15 {
                return f64::INFINITY;
            }
            let edge = (c + if step > 0 { 1 } else { 0 }) as f64 * CELL;
            (edge - p) / d
        };
        let mut t_x = next(cx, dir.x, px, step_x);
        let mut t_y = next(cy, dir.y, py, step_y);
        let dt_x = if dir.x.abs() < 1e-15 { f64::INFINITY } else { CELL / dir.x.abs() };
        let dt_y = if dir.y.abs() < 1e-15 { f64::INFINITY } else { CELL / dir.y.abs() };
        loop {
            let i = cy as usize * self.nx + cx as usize;
            let ids = &self.items[self.offsets[i] as usize..self.offsets[i + 1] as usize];
            let t_exit = t_x.min(t_y).min(t1);
            if !ids.is_empty() && visit(ids, t_exit) {
                return;
            }
            if t_exit >= t1 {
                return;
            }
            if t_x < t_y {
                cx += step_x;
                t_x += dt_x;
                if cx < 0 || cx >= self.nx as i64 {
                    return;
                }
            } else {
                cy += step_y;
                t_y += dt_y;
                if cy < 0 || cy >= self.ny as i64 {
                    return;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::layout::{build, Extent};
    use super::*;

    /// The grid must find exactly the hit a brute-force test of every primitive finds.
    #[test]
    fn grid_trace_matches_brute_force() {
        let street = build(3, Extent { s_min: -40.0, s_max: 120.0 });
        let grid = Grid::new(&street);
        let mut checked = 0;
        for i in 0..4000 {
            let u = super::super::hash::unit3(5, i, 0, 0);
            let v = super::super::hash::unit3(5, i, 1, 0);
            let w = super::super::hash::unit3(5, i, 2, 0);
            let o = Point3::new(-20.0 + 100.0 * u, -3.0 + 6.0 * v, 0.5 + 2.0 * w);
            let az = super::super::hash::unit3(6, i, 0, 0) * std::f64::consts::TAU;
            let el = super::super::hash::unit3(6, i, 1, 0) * 1.2 - 0.5;
            let dir = Vector3::new(az.cos() * el.cos(), az.sin() * el.cos(), el.sin());
            let fast = grid.trace(&street, &o, &dir, 300.0);
            let mut best: Option<Hit> = None;
            let mut limit = 300.0;
            let n = street.panels.len() as u32;
            for id in 0..(street.panels.len() + street.solids.len()) as u32 {
                if let Some(h) = grid.test(&street, id, &o, &dir, limit) {
                    limit = h.t;
                    best = Some(h);
                }
            }
            let _ = n;
            if best.is_none() && dir.z < 0.0 {
                let t = -o.z / dir.z;
                if t < 300.0 {
                    best = Some(Hit {
                        t,
                        normal: Vector3::z(),
                        plane: 0,
                        material: Material::Asphalt,
                        uv: [0.0; 2],
                        object: 0,
                    });
                }
            }
            match (fast, best) {
                (None, None) => {}
                (Some(a), Some(b)) => {
                    assert!((a.t - b.t).abs() < 1e-9, "ray {i}: {} vs {}", a.t, b.t);
                    assert_eq!(a.plane, b.plane, "ray {i}");
                    checked += 1;
                }
                (a, b) => panic!("ray {i}: grid {:?} brute {:?}", a.map(|h| h.t), b.map(|h| h.t)),
            }
        }
        assert!(checked > 2000);
    }
}
