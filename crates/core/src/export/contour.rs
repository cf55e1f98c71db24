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
    let to_f = |r: &Traced| -> Ring { r.pts.iter().map(|p| [p[0] as f64, p[1] as f64]).collect() };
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
                let h0 = hole[0];
                let pts = to_f(r);
                hole.push(h0);
                hole.extend_from_slice(&pts);
                hole.push(pts[0]);
            }
            _ => regions.push(to_f(r)),
        }
    }
    Polygons { regions, holes: holes.into_iter().map(|h| h.1).collect() }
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
}
