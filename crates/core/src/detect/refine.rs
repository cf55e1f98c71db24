//! A depth-grown region's boundary moved onto the image's edges, and clicks that add parts to it
//! or take parts away, as interactive segmentation tools do, but with geometry as the judge: a
//! pixel whose depth is off the plane is never added.
//!
//! Everything happens on the grid of the full-resolution depth map (the image resampled to it
//! when the sizes differ):
//! 1. The region grown in the halved maps is upsampled.
//! 2. A positive click that depth could not grow from (no depth near it) adds the pixels reached
//!    from it through similar colour without crossing a strong image edge, none of them off the
//!    plane or labelled already. A negative click takes away the region's pixels reached the same
//!    way; they stay outside.
//! 3. Within `band_px` of the boundary a marker watershed on the image's gradient decides: the
//!    region's interior and the outside beyond the band are the markers, so the boundary settles
//!    on the strongest image edge near where depth put it, and pixels without depth along it (the
//!    fringe of a depth edge, gaps between scan lines) go with their side. Pixels off the plane
//!    farther than `soft_px` outside the depth boundary are outside markers; nearer ones are left
//!    to the image, because dense depth bleeds over object edges by a pixel or two.
use super::DetectSettings;
use crate::fit::camera_for_map;
use crate::labels::raster::Mask;
use crate::plane::Plane;
use image::RgbImage;
use nalgebra::{Vector2, Vector3};
use planeforge_colmap::{Camera, CameraModel, DepthMap};

/// Settings of the refinement (pixels of the full-resolution depth map).
#[derive(Clone, Debug, PartialEq)]
pub struct RefineSettings {
    /// Half-width of the band around the depth region's boundary where the image decides.
    /// Default 4 (two pixels of the halved maps).
    pub band_px: usize,
    /// Pixels off the plane within this distance outside the depth boundary are left to the
    /// image. Default 2.
    pub soft_px: usize,
    /// A pixel is off the plane when its depth is farther from it than this many tolerances
    /// (`threshold_rel`·depth + `threshold_abs_m`). Default 3.
    pub off_factor: f64,
    /// A click's flood stops at this many pixels. Default: a quarter of the frame.
    pub flood_max_share: f64,
    /// A region reaches the frame's edge through pixels without depth (or with depth on its
    /// plane: the scan lines of sparse LiDAR) over at most this share of the frame's height (top
    /// and bottom) or width (left and right). Default 0.1 (LiDAR leaves the bottom tenth of a
    /// street frame with scan lines far apart).
    pub edge_reach_share: f64,
}

impl Default for RefineSettings {
    fn default() -> Self {
        RefineSettings { band_px: 4, soft_px: 2, off_factor: 3.0, flood_max_share: 0.25, edge_reach_share: 0.1 }
    }
}

/// A frame's colours and gradient magnitude on a map's grid.
#[derive(Clone, Debug)]
pub struct ImageGrid {
    pub width: usize,
    pub height: usize,
    rgb: Vec<[u8; 3]>,
    /// Largest Sobel magnitude over the three channels, in colour levels (a step of k levels
    /// between flat areas gives about k), clamped to 255.
    grad: Vec<u8>,
}

impl ImageGrid {
    /// `image` sampled at the centres of a `width` × `height` grid (nearest pixel).
    pub fn new(image: &RgbImage, width: usize, height: usize) -> ImageGrid {
        let (iw, ih) = (image.width() as usize, image.height() as usize);
        let mut rgb = vec![[0u8; 3]; width * height];
        if iw > 0 && ih > 0 {
            for r in 0..height {
                let y = (((r as f64 + 0.5) * ih as f64 / height as f64) as usize).min(ih - 1);
                for c in 0..width {
                    let x = (((c as f64 + 0.5) * iw as f64 / width as f64) as usize).min(iw - 1);
                    rgb[r * width + c] = image.get_pixel(x as u32, y as u32).0;
                }
            }
        }
        // Sobel with the border pixels repeated outwards, so the frame's edge is not a valley.
        let mut grad = vec![0u8; width * height];
        if width > 0 && height > 0 {
            for r in 0..height {
                let rows = [r.saturating_sub(1), r, (r + 1).min(height - 1)];
                for c in 0..width {
                    let cols = [c.saturating_sub(1), c, (c + 1).min(width - 1)];
                    let at = |dr: usize, dc: usize, k: usize| rgb[rows[dr] * width + cols[dc]][k] as i32;
                    let mut best = 0i32;
                    for k in 0..3 {
                        let gx =
                            at(0, 2, k) + 2 * at(1, 2, k) + at(2, 2, k) - at(0, 0, k) - 2 * at(1, 0, k) - at(2, 0, k);
                        let gy =
                            at(2, 0, k) + 2 * at(2, 1, k) + at(2, 2, k) - at(0, 0, k) - 2 * at(0, 1, k) - at(0, 2, k);
                        best = best.max(gx * gx + gy * gy);
                    }
                    grad[r * width + c] = ((best as f64).sqrt() / 4.0).min(255.0) as u8;
                }
            }
        }
        ImageGrid { width, height, rgb, grad }
    }

    pub fn gradient(&self, i: usize) -> u8 {
        self.grad[i]
    }

    /// The `w` × `h` part with its top-left corner at (x0, y0).
    fn crop(&self, x0: usize, y0: usize, w: usize, h: usize) -> ImageGrid {
        let mut rgb = Vec::with_capacity(w * h);
        let mut grad = Vec::with_capacity(w * h);
        for r in y0..y0 + h {
            let i = r * self.width + x0;
            rgb.extend_from_slice(&self.rgb[i..i + w]);
            grad.extend_from_slice(&self.grad[i..i + w]);
        }
        ImageGrid { width: w, height: h, rgb, grad }
    }
}

/// A click on the region being made, at the full map's pixel (col, row).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Click {
    pub col: usize,
    pub row: usize,
    pub positive: bool,
    /// The plane was grown from this click already (its depth is on the plane): no flood.
    pub grown: bool,
}

/// What a click did.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct ClickOutcome {
    /// Pixels the click's flood added (positive) or took away (negative).
    pub pixels: usize,
    /// The click's own pixel has depth off the plane (a positive click there adds nothing).
    pub off_plane: bool,
}

/// The refined region and what each click did.
#[derive(Clone, Debug)]
pub struct Refined {
    pub mask: Mask,
    pub clicks: Vec<ClickOutcome>,
}

const UNKNOWN: u8 = 0;
const IN: u8 = 1;
const OUT: u8 = 2;

/// Where a pixel lies with respect to the plane, judged by its depth.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Side {
    NoDepth,
    On,
    Near,
    Off,
}

struct Geometry<'a> {
    depth: &'a DepthMap,
    camera: Camera,
    /// (fx, fy, cx, cy) when rays need no undistortion.
    pinhole: Option<(f64, f64, f64, f64)>,
    plane: &'a Plane,
    rel: f64,
    abs: f64,
    max_depth: f64,
    off_factor: f64,
}

impl Geometry<'_> {
    fn side(&self, i: usize) -> Side {
        let w = self.depth.width();
        let (r, c) = (i / w, i % w);
        let z = self.depth.depth(r, c) as f64;
        if !(z > 0.0 && z.is_finite() && z <= self.max_depth) {
            return Side::NoDepth;
        }
        let (x, y) = (c as f64 + 0.5, r as f64 + 0.5);
        let ray = match self.pinhole {
            Some((fx, fy, cx, cy)) => Vector3::new((x - cx) / fx, (y - cy) / fy, 1.0),
            None => match self.camera.unproject(&Vector2::new(x, y)) {
                Ok(ray) => ray,
                Err(_) => return Side::NoDepth,
            },
        };
        let dist = (self.plane.n.dot(&(ray * z)) + self.plane.d).abs();
        let tol = self.rel * z + self.abs;
        if dist <= tol {
            Side::On
        } else if dist <= self.off_factor * tol {
            Side::Near
        } else {
            Side::Off
        }
    }
}

/// Refines `coarse` (the plane's region at any resolution that divides the depth map's) on the
/// grid of `depth`; see the module notes. `taken` (on the same grid) marks pixels that belong to
/// other planes already: they never join.
#[allow(clippy::too_many_arguments)]
pub fn refine(
    coarse: &Mask,
    plane: &Plane,
    depth: &DepthMap,
    camera: &Camera,
    image: &ImageGrid,
    clicks: &[Click],
    taken: Option<&Mask>,
    detect: &DetectSettings,
    s: &RefineSettings,
) -> Refined {
    let (w, h) = (depth.width(), depth.height());
    let n = w * h;
    let mut outcomes = vec![ClickOutcome::default(); clicks.len()];
    if image.width != w || image.height != h || depth.0.data.len() < n || coarse.width == 0 || coarse.height == 0 {
        return Refined { mask: upsample(coarse, w, h), clicks: outcomes };
    }
    let scale = if detect.scale > 0.0 && detect.scale.is_finite() { detect.scale } else { 1.0 };
    let camera = camera_for_map(camera, w, h);
    let pinhole = matches!(camera.model, CameraModel::Pinhole | CameraModel::SimplePinhole)
        .then(|| camera.focal_principal().ok())
        .flatten();
    let geo = Geometry {
        depth,
        camera,
        pinhole,
        plane,
        rel: detect.threshold_rel,
        abs: detect.threshold_abs_m / scale,
        max_depth: detect.max_depth_m / scale,
        off_factor: s.off_factor,
    };
    let taken = taken.filter(|t| t.width == w && t.height == h && t.data.len() == n);
    let is_taken = |i: usize| taken.is_some_and(|t| t.data[i]);
    let mut mask = upsample(coarse, w, h);
    let mut bbox = Bbox::of(&mask);
    let flood_max = ((n as f64 * s.flood_max_share) as usize).max(1);
    // Negative floods are outside for good.
    let mut forced_out = vec![false; n];
    for (k, cl) in clicks.iter().enumerate() {
        if cl.col >= w || cl.row >= h {
            continue;
        }
        let i = cl.row * w + cl.col;
        let side = geo.side(i);
        outcomes[k].off_plane = side == Side::Off;
        if cl.positive {
            if cl.grown || side == Side::Off || is_taken(i) {
                continue;
            }
            let got = flood(image, i, flood_max, |j| !mask.data[j] && !is_taken(j) && geo.side(j) != Side::Off);
            outcomes[k].pixels = got.len();
            for j in got {
                mask.data[j] = true;
                bbox.add(j % w, j / w);
            }
        } else {
            let got = flood(image, i, flood_max, |j| mask.data[j]);
            outcomes[k].pixels = got.len();
            for j in got {
                mask.data[j] = false;
                forced_out[j] = true;
            }
        }
    }
    if bbox.is_empty() {
        return Refined { mask, clicks: outcomes };
    }
    // A region that stops short of the frame's edge only because the depth runs out there (the
    // sensor's lowest scan line, the top of the field of view) reaches the edge.
    let free = |i: usize| !forced_out[i] && !is_taken(i) && geo.side(i) != Side::Off;
    reach_edges(&mut mask, &mut bbox, s.edge_reach_share, free);
    // The band and the watershed only in the box around the region.
    let win = bbox.widened(s.band_px + 2, w, h);
    let (ww, wh) = (win.x1 - win.x0, win.y1 - win.y0);
    let global = |li: usize| (win.y0 + li / ww) * w + win.x0 + li % ww;
    let mut local = Mask { width: ww, height: wh, data: Vec::with_capacity(ww * wh) };
    for r in win.y0..win.y1 {
        local.data.extend_from_slice(&mask.data[r * w + win.x0..r * w + win.x1]);
    }
    let dist = boundary_distance(&local, s.band_px);
    let band = s.band_px as u8;
    let mut label = vec![UNKNOWN; ww * wh];
    for (li, l) in label.iter_mut().enumerate() {
        let i = global(li);
        *l = if forced_out[i] || is_taken(i) {
            OUT
        } else if dist[li] > band {
            if local.data[li] {
                IN
            } else {
                OUT
            }
        } else if dist[li] > s.soft_px as u8 {
            // Depth decides where it is clear; the image decides the rest of the band.
            match (local.data[li], geo.side(i)) {
                (true, Side::On) => IN,
                (false, Side::Off) => OUT,
                _ => UNKNOWN,
            }
        } else {
            UNKNOWN
        };
    }
    watershed(&mut label, &image.crop(win.x0, win.y0, ww, wh), ww, wh);
    let mut out = Mask::new(w, h);
    for (lr, row) in label.chunks(ww).enumerate() {
        let i = (win.y0 + lr) * w + win.x0;
        for (o, &l) in out.data[i..i + ww].iter_mut().zip(row) {
            *o = l == IN;
        }
    }
    Refined { mask: out, clicks: outcomes }
}

/// A pixel box [x0, x1) × [y0, y1).
#[derive(Clone, Copy, Debug)]
struct Bbox {
    x0: usize,
    y0: usize,
    x1: usize,
    y1: usize,
}

impl Bbox {
    fn empty() -> Bbox {
        Bbox { x0: usize::MAX, y0: usize::MAX, x1: 0, y1: 0 }
    }
    fn of(m: &Mask) -> Bbox {
        let mut b = Bbox::empty();
        for r in 0..m.height {
            let row = &m.data[r * m.width..(r + 1) * m.width];
            if let (Some(first), Some(last)) = (row.iter().position(|&v| v), row.iter().rposition(|&v| v)) {
                b.add(first, r);
                b.add(last, r);
            }
        }
        b
    }
    fn is_empty(&self) -> bool {
        self.x1 <= self.x0 || self.y1 <= self.y0
    }
    fn add(&mut self, x: usize, y: usize) {
        self.x0 = self.x0.min(x);
        self.y0 = self.y0.min(y);
        self.x1 = self.x1.max(x + 1);
        self.y1 = self.y1.max(y + 1);
    }
    fn widened(&self, by: usize, w: usize, h: usize) -> Bbox {
        Bbox {
            x0: self.x0.saturating_sub(by),
            y0: self.y0.saturating_sub(by),
            x1: (self.x1 + by).min(w),
            y1: (self.y1 + by).min(h),
        }
    }
}

/// Extends the region to each edge of the frame along rows and columns where at most
/// `share`·(that side's length) pixels, all `free`, separate it from the edge.
fn reach_edges(mask: &mut Mask, bbox: &mut Bbox, share: f64, free: impl Fn(usize) -> bool) {
    let (w, h) = (mask.width, mask.height);
    let reach_v = ((share * h as f64) as usize).max(1);
    let reach_h = ((share * w as f64) as usize).max(1);
    // (line count, gap limit, pixel at (line, k) where k counts from the edge inwards)
    let sides: [(usize, usize, Box<dyn Fn(usize, usize) -> usize>); 4] = [
        (w, reach_v, Box::new(move |c, k| (h - 1 - k) * w + c)),
        (w, reach_v, Box::new(move |c, k| k * w + c)),
        (h, reach_h, Box::new(move |r, k| r * w + k)),
        (h, reach_h, Box::new(move |r, k| r * w + w - 1 - k)),
    ];
    let mut filled = Vec::new();
    for (lines, reach, at) in &sides {
        for line in 0..*lines {
            let len = if *lines == w { h } else { w };
            for k in 0..=(*reach).min(len - 1) {
                let i = at(line, k);
                if mask.data[i] {
                    filled.extend((0..k).map(|j| at(line, j)));
                    break;
                }
                if !free(i) {
                    break;
                }
            }
        }
    }
    for i in filled {
        mask.data[i] = true;
        bbox.add(i % w, i / w);
    }
}

/// Nearest-neighbour upsampling to `w` × `h`.
pub fn upsample(m: &Mask, w: usize, h: usize) -> Mask {
    let mut out = Mask::new(w, h);
    if m.width == 0 || m.height == 0 || m.data.len() != m.width * m.height {
        return out;
    }
    let b = Bbox::of(m);
    if b.is_empty() {
        return out;
    }
    // Full rows and columns whose source lies in the box.
    let (r0, r1) = (b.y0 * h / m.height, (b.y1 * h).div_ceil(m.height).min(h));
    let (c0, c1) = (b.x0 * w / m.width, (b.x1 * w).div_ceil(m.width).min(w));
    for r in r0..r1 {
        let rr = (r * m.height / h).min(m.height - 1);
        for c in c0..c1 {
            let cc = (c * m.width / w).min(m.width - 1);
            out.data[r * w + c] = m.data[rr * m.width + cc];
        }
    }
    out
}

/// Per pixel, its 4-step distance to the nearest pixel on the other side of the mask's boundary
/// (1 for pixels next to it), up to `limit`; `limit + 1` beyond (255 caps it).
fn boundary_distance(mask: &Mask, limit: usize) -> Vec<u8> {
    let (w, h) = (mask.width, mask.height);
    let far = (limit + 1).min(255) as u8;
    let mut dist = vec![far; w * h];
    let mut frontier = Vec::new();
    for r in 0..h {
        for c in 0..w {
            let i = r * w + c;
            let v = mask.data[i];
            let differs = (c + 1 < w && mask.data[i + 1] != v)
                || (c > 0 && mask.data[i - 1] != v)
                || (r + 1 < h && mask.data[i + w] != v)
                || (r > 0 && mask.data[i - w] != v);
            if differs {
                dist[i] = 1;
                frontier.push(i);
            }
        }
    }
    let mut d = 1u8;
    while !frontier.is_empty() && (d as usize) < limit.min(254) {
        d += 1;
        let mut next = Vec::new();
        for &i in &frontier {
            let (r, c) = (i / w, i % w);
            let mut visit = |j: usize| {
                if dist[j] > d {
                    dist[j] = d;
                    next.push(j);
                }
            };
            if c + 1 < w {
                visit(i + 1);
            }
            if c > 0 {
                visit(i - 1);
            }
            if r + 1 < h {
                visit(i + w);
            }
            if r > 0 {
                visit(i - w);
            }
        }
        frontier = next;
    }
    dist
}

/// Pixels reached from `start` (4-connected) where `allowed` holds, through colour within the
/// tolerance of the start's neighbourhood and without passing a strong edge; at most `max`.
fn flood(image: &ImageGrid, start: usize, max: usize, allowed: impl Fn(usize) -> bool) -> Vec<usize> {
    let (w, h) = (image.width, image.height);
    if !allowed(start) {
        return Vec::new();
    }
    // Reference colour and spread: the 5×5 patch around the click.
    let (r0, c0) = (start / w, start % w);
    let mut sum = [0f64; 3];
    let mut sq = [0f64; 3];
    let mut cnt = 0f64;
    for r in r0.saturating_sub(2)..(r0 + 3).min(h) {
        for c in c0.saturating_sub(2)..(c0 + 3).min(w) {
            let p = image.rgb[r * w + c];
            for k in 0..3 {
                sum[k] += p[k] as f64;
                sq[k] += (p[k] as f64).powi(2);
            }
            cnt += 1.0;
        }
    }
    let mean = sum.map(|v| v / cnt);
    let spread = (0..3).map(|k| (sq[k] / cnt - mean[k] * mean[k]).max(0.0).sqrt()).fold(0.0, f64::max);
    let tol = (2.5 * spread).clamp(10.0, 40.0);
    let edge = (2.0 * tol).max(24.0) as u8;
    let similar = |j: usize| {
        let p = image.rgb[j];
        (0..3).all(|k| (p[k] as f64 - mean[k]).abs() <= tol)
    };
    // Pixels on a strong edge join when their colour is close but are not flooded from: the
    // flood takes an object's rim and stops there.
    let mut seen = vec![false; w * h];
    seen[start] = true;
    let mut out = vec![start];
    let mut k = 0;
    while k < out.len() && out.len() < max {
        let i = out[k];
        k += 1;
        if i != start && image.grad[i] >= edge {
            continue;
        }
        let (r, c) = (i / w, i % w);
        let mut near = [usize::MAX; 4];
        if c + 1 < w {
            near[0] = i + 1;
        }
        if c > 0 {
            near[1] = i - 1;
        }
        if r + 1 < h {
            near[2] = i + w;
        }
        if r > 0 {
            near[3] = i - w;
        }
        for j in near {
            if j == usize::MAX || seen[j] {
                continue;
            }
            seen[j] = true;
            if similar(j) && allowed(j) {
                out.push(j);
            }
        }
    }
    out
}

fn colour_distance(a: [u8; 3], b: [u8; 3]) -> u32 {
    (0..3).map(|k| (a[k] as i32 - b[k] as i32).unsigned_abs()).sum()
}

/// Marker watershed (Meyer's flooding) of the unknown pixels on the gradient: pixels are taken
/// in order of gradient from the markers' borders and join the side of a labelled neighbour.
fn watershed(label: &mut [u8], image: &ImageGrid, w: usize, h: usize) {
    // First in, first out within a level: across a flat stretch both sides advance alike and
    // meet in its middle.
    let mut buckets: Vec<std::collections::VecDeque<u32>> = vec![std::collections::VecDeque::new(); 256];
    let mut queued = vec![false; w * h];
    let neighbours = |i: usize| {
        let (r, c) = (i / w, i % w);
        let mut near = [usize::MAX; 4];
        if c + 1 < w {
            near[0] = i + 1;
        }
        if c > 0 {
            near[1] = i - 1;
        }
        if r + 1 < h {
            near[2] = i + w;
        }
        if r > 0 {
            near[3] = i - w;
        }
        near
    };
    for i in 0..w * h {
        if label[i] != UNKNOWN {
            continue;
        }
        if neighbours(i).iter().any(|&j| j != usize::MAX && label[j] != UNKNOWN) {
            queued[i] = true;
            buckets[image.grad[i] as usize].push_back(i as u32);
        }
    }
    let mut level = 0usize;
    while level < 256 {
        let Some(i) = buckets[level].pop_front() else {
            level += 1;
            continue;
        };
        let i = i as usize;
        // The side of the labelled neighbour nearest in colour (on a watershed line both sides
        // reach the pixel).
        let near = neighbours(i);
        let mut side = UNKNOWN;
        let mut best = u32::MAX;
        for &j in &near {
            if j != usize::MAX && label[j] != UNKNOWN {
                let d = colour_distance(image.rgb[i], image.rgb[j]);
                if d < best {
                    best = d;
                    side = label[j];
                }
            }
        }
        if side == UNKNOWN {
            continue;
        }
        label[i] = side;
        for &j in &near {
            if j != usize::MAX && label[j] == UNKNOWN && !queued[j] {
                queued[j] = true;
                buckets[(image.grad[j] as usize).max(level)].push_back(j as u32);
            }
        }
    }
    // Unknown pixels no marker reached (none in practice) stay outside.
    for v in label.iter_mut() {
        if *v == UNKNOWN {
            *v = OUT;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera(w: usize, h: usize) -> Camera {
        Camera {
            id: 1,
            model: CameraModel::Pinhole,
            width: w as u64,
            height: h as u64,
            params: vec![100.0, 100.0, w as f64 / 2.0, h as f64 / 2.0],
        }
    }

    /// A wall at z = 5 whose left part (c < edge) is light and right part dark; depth everywhere.
    fn wall(w: usize, h: usize, edge: usize) -> (DepthMap, RgbImage, Plane) {
        let depth = DepthMap::new(w, h, vec![5.0; w * h]);
        let img = RgbImage::from_fn(w as u32, h as u32, |x, _| {
            if (x as usize) < edge {
                image::Rgb([200, 190, 180])
            } else {
                image::Rgb([60, 70, 80])
            }
        });
        (depth, img, Plane::new(Vector3::new(0.0, 0.0, -1.0), 5.0).expect("plane"))
    }

    #[test]
    fn the_boundary_moves_to_the_image_edge_within_the_band() {
        // Depth says the region ends at column 20 (blocky, from halved maps); the image at 23.
        let (w, h) = (64, 32);
        let (depth, img, plane) = wall(w, h, 23);
        let grid = ImageGrid::new(&img, w, h);
        let mut coarse = Mask::new(w / 2, h / 2);
        for r in 0..h / 2 {
            for c in 0..10 {
                coarse.set(r, c, true);
            }
        }
        let out = refine(
            &coarse,
            &plane,
            &depth,
            &camera(w, h),
            &grid,
            &[],
            None,
            &DetectSettings::default(),
            &RefineSettings::default(),
        );
        for r in 0..h {
            let last = (0..w).filter(|&c| out.mask.get(r, c)).max().unwrap();
            assert_eq!(last, 22, "row {r}");
        }
    }

    #[test]
    fn off_plane_depth_stops_the_region_and_clicks_add_and_take_away() {
        let (w, h) = (64, 32);
        let (mut depth, mut img, plane) = wall(w, h, 40);
        // Columns 30.. are a box 1 m in front of the wall.
        for r in 0..h {
            for c in 30..w {
                depth.0.data[r * w + c] = 4.0;
            }
        }
        // Rows 0..8 of columns 0..20 have no depth (beyond the sensor's reach).
        for r in 0..8 {
            for c in 0..20 {
                depth.0.data[r * w + c] = 0.0;
            }
        }
        // A dark window in the wall, rows 12..22, columns 4..16.
        for r in 12..22 {
            for c in 4..16 {
                img.put_pixel(c, r, image::Rgb([40, 40, 50]));
            }
        }
        let grid = ImageGrid::new(&img, w, h);
        let mut coarse = Mask::new(w / 2, h / 2);
        for r in 4..h / 2 {
            for c in 0..15 {
                coarse.set(r, c, true);
            }
        }
        let s = DetectSettings::default();
        let run = |clicks: &[Click]| {
            refine(&coarse, &plane, &depth, &camera(w, h), &grid, clicks, None, &s, &RefineSettings::default())
        };
        // No image edge before column 40, but depth is off the plane from column 30: beyond the
        // soft zone nothing joins.
        let off_box = |m: &Mask| (0..h).all(|r| (32..w).all(|c| !m.get(r, c)));
        let base = run(&[]);
        assert!(off_box(&base.mask));
        assert!(base.mask.get(16, 8), "the window is part of the depth region");
        // A positive click in the rows without depth adds them, never the box.
        let added = run(&[Click { col: 25, row: 2, positive: true, grown: false }]);
        assert!(added.clicks[0].pixels > 100, "{:?}", added.clicks);
        assert!(added.mask.get(0, 5) && added.mask.get(3, 25));
        assert!(off_box(&added.mask), "the flood crossed onto the box");
        // A negative click in the window takes it away, and only it.
        let cut = run(&[Click { col: 8, row: 16, positive: false, grown: false }]);
        assert!((100..=120).contains(&cut.clicks[0].pixels), "{:?}", cut.clicks);
        assert!((12..22).all(|r| (4..16).all(|c| !cut.mask.get(r, c))), "part of the window is left");
        assert!(cut.mask.get(11, 8) && cut.mask.get(22, 8) && cut.mask.get(16, 3) && cut.mask.get(16, 16));
        assert!(cut.mask.get(25, 8) && cut.mask.get(16, 20));
        // A positive click on the box is off the plane and adds nothing.
        let boxed = run(&[Click { col: 35, row: 20, positive: true, grown: false }]);
        assert!(boxed.clicks[0].off_plane && boxed.clicks[0].pixels == 0);
    }

    #[test]
    fn a_region_reaches_the_frame_edge_across_missing_depth() {
        // 200 × 100 wall; the bottom 4 rows have no depth but for a scan line on the wall (row
        // 97), and an off-plane pixel in column 50.
        let (w, h) = (200, 100);
        let (mut depth, img, plane) = wall(w, h, 1000);
        for r in [96, 98, 99] {
            for c in 0..w {
                depth.0.data[r * w + c] = 0.0;
            }
        }
        depth.0.data[98 * w + 50] = 3.0;
        let grid = ImageGrid::new(&img, w, h);
        let mut coarse = Mask::new(w / 2, h / 2);
        for r in 20..48 {
            for c in 10..90 {
                coarse.set(r, c, true);
            }
        }
        let s = RefineSettings { band_px: 0, soft_px: 0, edge_reach_share: 0.05, ..RefineSettings::default() };
        let out = refine(&coarse, &plane, &depth, &camera(w, h), &grid, &[], None, &DetectSettings::default(), &s);
        assert!(out.mask.get(99, 100) && out.mask.get(96, 30), "the gap to the bottom edge is filled");
        assert!(!out.mask.get(99, 50) && !out.mask.get(96, 50), "not past a pixel off the plane");
        let near = RefineSettings { edge_reach_share: 0.03, ..s };
        let out = refine(&coarse, &plane, &depth, &camera(w, h), &grid, &[], None, &DetectSettings::default(), &near);
        assert!(!out.mask.get(99, 100), "a gap wider than the reach stays");
        assert!(!out.mask.get(99, 10), "only below the region");
    }
}
