//! Polygon rasterisation with the pixel-centre rule: pixel (c, r) is inside when its centre
//! (c + 0.5, r + 0.5) is inside the polygon, so shared edges never double-count and a polygon's
//! pixel count approximates its area (the square (1,1)–(3,3) covers exactly 4 pixels, as in
//! pycocotools; LabelMe's PIL converter gives 9).
//!
//! Rules, fixed for the whole dataset:
//! - Each polygon is filled by the **even-odd** rule (a self-intersecting polygon such as a bow-tie
//!   fills each lobe once; a region wound over itself twice is empty there). The polygons of one
//!   plane are then **united**, and the plane's holes (each even-odd, united) are subtracted.
//! - Centre exactly on an edge: inside on left/top edges, outside on right/bottom edges
//!   (half-open spans), so two polygons sharing an edge split its pixels without overlap.
//! - Polygons may reach outside the image: they are clipped to it.
//!
//! This is our own scanline fill rather than imageproc's `draw_polygon_mut`: that one panics when
//! the first point is repeated as the last, and it draws boundary pixels (a different rule from the
//! centre test above).
use super::labelme::LabelFile;
use std::collections::BTreeMap;

/// A binary mask at some map resolution, row-major.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mask {
    pub width: usize,
    pub height: usize,
    pub data: Vec<bool>,
}

impl Mask {
    pub fn new(width: usize, height: usize) -> Mask {
        Mask { width, height, data: vec![false; width * height] }
    }
    #[inline]
    pub fn get(&self, row: usize, col: usize) -> bool {
        self.data[row * self.width + col]
    }
    #[inline]
    pub fn set(&mut self, row: usize, col: usize, v: bool) {
        self.data[row * self.width + col] = v;
    }
    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&b| b).count()
    }
}

/// One labelled plane of a key frame: its polygons (union) minus its holes.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelledPlane {
    pub plane_id: u32,
    pub class: String,
    /// Polygons in image pixel coordinates (image of the label file's size).
    pub regions: Vec<Vec<[f64; 2]>>,
    pub holes: Vec<Vec<[f64; 2]>>,
}

/// Something wrong with a label that did not stop the rest of the file from being used.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelIssue {
    /// Index of the shape in the label file, when the issue is about one shape.
    pub shape: Option<usize>,
    pub plane_id: Option<u32>,
    pub message: String,
}

impl std::fmt::Display for LabelIssue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if let Some(s) = self.shape {
            write!(f, "shape {s}: ")?;
        }
        if let Some(p) = self.plane_id {
            write!(f, "plane {p}: ")?;
        }
        f.write_str(&self.message)
    }
}

/// Groups a label file's polygon shapes by plane id (shapes without an id get fresh ids
/// above the largest one used).
pub fn labelled_planes(file: &LabelFile) -> Vec<LabelledPlane> {
    labelled_planes_checked(file).0
}

/// [`labelled_planes`] plus the issues found: shapes that cannot be areas (points, lines), holes
/// without a plane id, points that are not finite. Planes come in ascending id order; a plane's
/// class is the label of its first region shape. Rectangles become 4-corner polygons and circles
/// 64-gons; `mask` shapes are not read (reported).
pub fn labelled_planes_checked(file: &LabelFile) -> (Vec<LabelledPlane>, Vec<LabelIssue>) {
    let mut issues = Vec::new();
    let mut next_id = file.shapes.iter().filter_map(|s| s.plane()).max().map_or(0, |m| m.saturating_add(1));
    let mut planes: BTreeMap<u32, LabelledPlane> = BTreeMap::new();
    for (k, shape) in file.shapes.iter().enumerate() {
        let issue = |msg: String| LabelIssue { shape: Some(k), plane_id: shape.plane(), message: msg };
        if shape.points.iter().any(|p| !p[0].is_finite() || !p[1].is_finite()) {
            issues.push(issue("a point is not a finite number; shape ignored".into()));
            continue;
        }
        let ring = match shape.shape_type.as_str() {
            "polygon" => shape.points.clone(),
            "rectangle" if shape.points.len() == 2 => {
                let [a, b] = [shape.points[0], shape.points[1]];
                vec![a, [b[0], a[1]], b, [a[0], b[1]]]
            }
            "circle" if shape.points.len() == 2 => {
                let [c, e] = [shape.points[0], shape.points[1]];
                let r = ((e[0] - c[0]).powi(2) + (e[1] - c[1]).powi(2)).sqrt();
                (0..64)
                    .map(|i| {
                        let t = i as f64 / 64.0 * std::f64::consts::TAU;
                        [c[0] + r * t.cos(), c[1] + r * t.sin()]
                    })
                    .collect()
            }
            other => {
                issues.push(issue(format!(
                    "shape_type \"{other}\" with {} points is not an area; shape ignored",
                    shape.points.len()
                )));
                continue;
            }
        };
        let id = match shape.plane() {
            Some(id) => id,
            None if shape.is_hole() => {
                issues.push(issue("hole without plane_id/group_id: no plane to cut it from; ignored".into()));
                continue;
            }
            None => {
                if shape.group_id.is_some() {
                    issues.push(issue(format!(
                        "group_id {:?} is not a valid plane id; given fresh id {next_id}",
                        shape.group_id
                    )));
                }
                let id = next_id;
                next_id = next_id.saturating_add(1);
                id
            }
        };
        let entry = planes.entry(id).or_insert_with(|| LabelledPlane {
            plane_id: id,
            class: String::new(),
            regions: Vec::new(),
            holes: Vec::new(),
        });
        if shape.is_hole() {
            entry.holes.push(ring);
        } else {
            if entry.regions.is_empty() {
                entry.class = shape.label.clone();
            } else if entry.class != shape.label {
                issues.push(issue(format!(
                    "label \"{}\" differs from the plane's class \"{}\"; the first region's label is kept",
                    shape.label, entry.class
                )));
            }
            entry.regions.push(ring);
        }
    }
    let planes: Vec<LabelledPlane> = planes.into_values().collect();
    for p in planes.iter().filter(|p| p.regions.is_empty()) {
        issues.push(LabelIssue { shape: None, plane_id: Some(p.plane_id), message: "only holes, no region".into() });
    }
    (planes, issues)
}

/// Rasterises a plane's regions minus holes into a `width`×`height` mask. Polygon coordinates are
/// in the label file's image size (`image_width`×`image_height`) and are scaled to the mask.
pub fn rasterise(plane: &LabelledPlane, image_width: u32, image_height: u32, width: usize, height: usize) -> Mask {
    rasterise_checked(plane, image_width, image_height, width, height).0
}

/// [`rasterise`] plus the issues found: degenerate polygons (fewer than 3 distinct points, all
/// points collinear, non-finite points) which give no pixels, self-intersecting polygons (filled
/// even-odd), polygons entirely outside the image, and a plane that covers no pixel centre.
pub fn rasterise_checked(
    plane: &LabelledPlane,
    image_width: u32,
    image_height: u32,
    width: usize,
    height: usize,
) -> (Mask, Vec<LabelIssue>) {
    let mut issues = Vec::new();
    let mut mask = Mask::new(width, height);
    let issue = |msg: String| LabelIssue { shape: None, plane_id: Some(plane.plane_id), message: msg };
    if image_width == 0 || image_height == 0 {
        issues.push(issue(format!("label image size {image_width}×{image_height} is empty; nothing rasterised")));
        return (mask, issues);
    }
    let sx = width as f64 / image_width as f64;
    let sy = height as f64 / image_height as f64;
    let mut holes = Mask::new(width, height);
    for (what, rings, target) in [("region", &plane.regions, &mut mask), ("hole", &plane.holes, &mut holes)] {
        for (k, ring) in rings.iter().enumerate() {
            let pts: Vec<[f64; 2]> = ring.iter().map(|p| [p[0] * sx, p[1] * sy]).collect();
            match polygon_problem(&pts) {
                Some(Problem::Degenerate(why)) => {
                    issues.push(issue(format!("{what} {k} is degenerate ({why}); it covers no pixels")));
                    continue;
                }
                Some(Problem::SelfIntersecting) => {
                    issues.push(issue(format!("{what} {k} intersects itself; filled by the even-odd rule")));
                }
                None => {}
            }
            if fill_even_odd(&pts, target) == 0 {
                let (lo, hi) = pts.iter().fold(([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]), |(lo, hi), p| {
                    ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])])
                });
                let outside = hi[0] <= 0.0 || hi[1] <= 0.0 || lo[0] >= width as f64 || lo[1] >= height as f64;
                let why = if outside { "lies outside the image" } else { "covers no pixel centre" };
                issues.push(issue(format!("{what} {k} {why}")));
            }
        }
    }
    for (m, h) in mask.data.iter_mut().zip(&holes.data) {
        *m &= !*h;
    }
    if !plane.regions.is_empty() && mask.data.iter().all(|&b| !b) {
        issues.push(issue("the plane covers no pixels".into()));
    }
    (mask, issues)
}

enum Problem {
    Degenerate(&'static str),
    SelfIntersecting,
}

/// Degeneracy and self-intersection checks (the latter O(n²), skipped above 4096 vertices).
fn polygon_problem(pts: &[[f64; 2]]) -> Option<Problem> {
    if pts.iter().any(|p| !p[0].is_finite() || !p[1].is_finite()) {
        return Some(Problem::Degenerate("a point is not finite"));
    }
    let ring = distinct_ring(pts);
    if ring.len() < 3 {
        return Some(Problem::Degenerate("fewer than 3 distinct points"));
    }
    // Collinear: every point within a tiny distance of the line through p0 and the farthest point.
    let p0 = ring[0];
    let far = ring.iter().copied().max_by(|a, b| dist2(*a, p0).total_cmp(&dist2(*b, p0))).unwrap_or(p0);
    let len = dist2(far, p0).sqrt();
    let off = ring.iter().map(|&p| cross(sub(far, p0), sub(p, p0)).abs() / len).fold(0.0, f64::max);
    if !(off > 1e-9 * len.max(1.0)) {
        return Some(Problem::Degenerate("all points are collinear"));
    }
    let n = ring.len();
    if n <= 4096 {
        for i in 0..n {
            let (a, b) = (ring[i], ring[(i + 1) % n]);
            for j in i + 2..n {
                if i == 0 && j == n - 1 {
                    continue; // adjacent through the closing edge
                }
                let (c, d) = (ring[j], ring[(j + 1) % n]);
                if segments_cross(a, b, c, d) {
                    return Some(Problem::SelfIntersecting);
                }
            }
        }
    }
    None
}

/// The ring without consecutive repeats (including a closing point equal to the first).
fn distinct_ring(pts: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut ring: Vec<[f64; 2]> = Vec::with_capacity(pts.len());
    for &p in pts {
        if ring.last() != Some(&p) {
            ring.push(p);
        }
    }
    while ring.len() > 1 && ring.first() == ring.last() {
        ring.pop();
    }
    ring
}

fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}
fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}
fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

/// Proper or touching intersection of two segments (collinear overlap included).
fn segments_cross(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> bool {
    let d1 = cross(sub(b, a), sub(c, a));
    let d2 = cross(sub(b, a), sub(d, a));
    let d3 = cross(sub(d, c), sub(a, c));
    let d4 = cross(sub(d, c), sub(b, c));
    if ((d1 > 0.0 && d2 < 0.0) || (d1 < 0.0 && d2 > 0.0)) && ((d3 > 0.0 && d4 < 0.0) || (d3 < 0.0 && d4 > 0.0)) {
        return true;
    }
    let on = |p: [f64; 2], q: [f64; 2], r: [f64; 2]| {
        r[0] >= p[0].min(q[0]) && r[0] <= p[0].max(q[0]) && r[1] >= p[1].min(q[1]) && r[1] <= p[1].max(q[1])
    };
    (d1 == 0.0 && on(a, b, c)) || (d2 == 0.0 && on(a, b, d)) || (d3 == 0.0 && on(c, d, a)) || (d4 == 0.0 && on(c, d, b))
}

/// Fills the polygon (even-odd, pixel-centre rule) into `mask` (OR), clipped to the mask;
/// returns the number of pixel centres inside the polygon.
///
/// Each edge toggles, on every pixel-centre row it crosses, the parity of the columns from its
/// crossing to the right edge; a prefix XOR along each row then gives the even-odd inside test.
/// Cost is O(vertices + crossings + bounding-box pixels) and memory one byte per bounding-box
/// pixel: no per-row lists, no sort, whatever the polygon's shape.
fn fill_even_odd(pts: &[[f64; 2]], mask: &mut Mask) -> usize {
    let ring = distinct_ring(pts);
    if ring.len() < 3 || mask.width == 0 || mask.height == 0 {
        return 0;
    }
    let (ymin, ymax) = ring.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p[1]), hi.max(p[1])));
    // Rows whose centre r + 0.5 lies in [ymin, ymax).
    let r0 = ((ymin - 0.5).ceil().max(0.0)) as usize;
    let r1 = ((ymax - 0.5).ceil().min(mask.height as f64)).max(0.0) as usize; // exclusive
    if r0 >= r1 {
        return 0;
    }
    let w = mask.width;
    // Columns that can be inside: centres within the polygon's x-range. Every row has an even
    // number of crossings, so parity is back to 0 past the last one.
    let (xmin, xmax) = ring.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p[0]), hi.max(p[0])));
    let c0 = (xmin - 0.5).ceil().clamp(0.0, w as f64) as usize;
    let c1 = (xmax - 0.5).ceil().clamp(0.0, w as f64) as usize;
    if c0 >= c1 {
        return 0;
    }
    // Toggle marks: row k of the box, column c0 + j for j in 0..=(c1 - c0).
    let stride = c1 - c0 + 1;
    let mut toggles = vec![0u8; (r1 - r0) * stride];
    let n = ring.len();
    for i in 0..n {
        let (p, q) = (ring[i], ring[(i + 1) % n]);
        if p[1] == q[1] {
            continue;
        }
        // An edge covers the rows with centre in [min(y0, y1), max(y0, y1)), so a vertex on a
        // centre line is counted once.
        let (lo, hi) = if p[1] < q[1] { (p, q) } else { (q, p) };
        let ra = ((lo[1] - 0.5).ceil().max(r0 as f64)) as usize;
        let rb = ((hi[1] - 0.5).ceil().min(r1 as f64)).max(ra as f64) as usize;
        let slope = (hi[0] - lo[0]) / (hi[1] - lo[1]);
        for r in ra..rb {
            let x = lo[0] + (r as f64 + 0.5 - lo[1]) * slope;
            // Columns with centre c + 0.5 >= x, i.e. c >= ceil(x - 0.5), flip.
            let c = (x - 0.5).ceil().clamp(c0 as f64, c1 as f64) as usize;
            toggles[(r - r0) * stride + (c - c0)] ^= 1;
        }
    }
    let mut inside = 0usize;
    for (k, row) in toggles.chunks_exact(stride).enumerate() {
        let base = (r0 + k) * w + c0;
        let mut parity = 0u8;
        for (j, t) in row[..stride - 1].iter().enumerate() {
            parity ^= t;
            if parity != 0 {
                inside += 1;
                mask.data[base + j] = true;
            }
        }
    }
    inside
}
