//! Key-frame labels traced from the ground-truth segmentation the way a careful person draws
//! them: one polygon per connected part of each plane large enough to bother with, its outline
//! simplified (Douglas–Peucker) and drawn along pixel edges rather than through pixel centres;
//! holes (windows in a facade, a tree in front of it) as separate subtractive shapes. Optional
//! jitter moves every vertex like a hurried person's clicks.
use super::hash::{stream, unit3};
use crate::labels::{LabelFile, Shape};
use image::GrayImage;
use imageproc::contours::{find_contours, BorderType};
use imageproc::geometry::approximate_polygon_dp;
use imageproc::point::Point;
use serde_json::{Map, Value};

/// How labels are traced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TraceOptions {
    /// Smallest plane part (pixels) that gets a polygon.
    pub min_area: usize,
    /// Smallest hole (pixels) that gets its own hole shape.
    pub min_hole: usize,
    /// Douglas–Peucker tolerance, pixels.
    pub simplify: f64,
    /// Uniform vertex jitter amplitude, pixels (0 = none).
    pub jitter: f64,
}

/// The class of each plane id (index = plane id).
pub type Classes<'a> = &'a [&'a str];

/// Signed area (shoelace) of a closed polygon; positive for clockwise order on screen (y down).
pub fn signed_area(poly: &[[f64; 2]]) -> f64 {
    let mut a = 0.0;
    for i in 0..poly.len() {
        let p = poly[i];
        let q = poly[(i + 1) % poly.len()];
        a += p[0] * q[1] - q[0] * p[1];
    }
    a / 2.0
}

/// Moves every edge of a closed polygon outwards by `delta` (inwards when negative), joining
/// edges at their offset lines' intersection with the miter clamped to 2·|delta|.
pub fn offset(poly: &[[f64; 2]], delta: f64) -> Vec<[f64; 2]> {
    let n = poly.len();
    if n < 3 {
        return poly.to_vec();
    }
    let s = signed_area(poly).signum();
    let normal = |a: [f64; 2], b: [f64; 2]| {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let l = (dx * dx + dy * dy).sqrt().max(1e-12);
        [s * dy / l, -s * dx / l]
    };
    (0..n)
        .map(|i| {
            let prev = poly[(i + n - 1) % n];
            let cur = poly[i];
            let next = poly[(i + 1) % n];
            let n1 = normal(prev, cur);
            let n2 = normal(cur, next);
            let dot = n1[0] * n2[0] + n1[1] * n2[1];
            let sum = [n1[0] + n2[0], n1[1] + n2[1]];
            let k = if 1.0 + dot > 1e-6 { delta / (1.0 + dot) } else { 0.0 };
            let mut m = [sum[0] * k, sum[1] * k];
            let len = (m[0] * m[0] + m[1] * m[1]).sqrt();
            if len > 2.0 * delta.abs() {
                m = [m[0] * 2.0 * delta.abs() / len, m[1] * 2.0 * delta.abs() / len];
            }
            [cur[0] + m[0], cur[1] + m[1]]
        })
        .collect()
}

struct PlanePixels {
    count: usize,
    bbox: [usize; 4],
}

/// Traces the labels of one frame from its segmentation (plane id + 1, 0 = none).
pub fn trace(
    plane_map: &[u16],
    width: usize,
    height: usize,
    classes: Classes,
    opts: &TraceOptions,
    key: u64,
) -> Vec<Shape> {
    let mut planes: std::collections::BTreeMap<u16, PlanePixels> = std::collections::BTreeMap::new();
    for r in 0..height {
        for c in 0..width {
            let v = plane_map[r * width + c];
            if v == 0 {
                continue;
            }
            let e = planes.entry(v).or_insert(PlanePixels { count: 0, bbox: [c, r, c, r] });
            e.count += 1;
            e.bbox = [e.bbox[0].min(c), e.bbox[1].min(r), e.bbox[2].max(c), e.bbox[3].max(r)];
        }
    }
    let mut shapes = Vec::new();
    let (wf, hf) = (width as f64, height as f64);
    let mut vertex = 0i64;
    for (&value, info) in &planes {
        if info.count < opts.min_area {
            continue;
        }
        let id = value as u32 - 1;
        let class = classes.get(id as usize).copied().unwrap_or("plane");
        let [c0, r0, c1, r1] = info.bbox;
        // Binary crop with a one-pixel empty border so every contour is closed.
        let (bw, bh) = (c1 - c0 + 3, r1 - r0 + 3);
        let mut img = GrayImage::new(bw as u32, bh as u32);
        for r in r0..=r1 {
            for c in c0..=c1 {
                if plane_map[r * width + c] == value {
                    img.put_pixel((c - c0 + 1) as u32, (r - r0 + 1) as u32, image::Luma([255]));
                }
            }
        }
        // Holes are the background the outside cannot reach; traced as blobs of their own so
        // their corners stay square.
        let holes = enclosed_background(&img);
        let mut outlines: Vec<(bool, Vec<Point<i32>>)> = Vec::new();
        for c in find_contours::<i32>(&img) {
            if c.border_type == BorderType::Outer {
                outlines.push((false, c.points));
            }
        }
        for c in find_contours::<i32>(&holes) {
            if c.border_type == BorderType::Outer {
                outlines.push((true, c.points));
            }
        }
        for (hole, pts) in outlines {
            if pts.len() < 3 {
                continue;
            }
            let simple = approximate_polygon_dp(&pts, opts.simplify, true);
            if simple.len() < 3 {
                continue;
            }
            // Pixel centres in image coordinates.
            let poly: Vec<[f64; 2]> = simple
                .iter()
                .map(|p| [(p.x as usize + c0) as f64 - 1.0 + 0.5, (p.y as usize + r0) as f64 - 1.0 + 0.5])
                .collect();
            // Contours run through the outermost pixels of a region or hole: the true outline
            // lies half a pixel further out.
            let poly = offset(&poly, 0.5);
            let area = signed_area(&poly).abs();
            if area < if hole { opts.min_hole as f64 } else { opts.min_area as f64 } {
                continue;
            }
            let points: Vec<[f64; 2]> = poly
                .iter()
                .map(|p| {
                    let mut q = *p;
                    if opts.jitter > 0.0 {
                        q[0] += (unit3(key, vertex, 0, 0) * 2.0 - 1.0) * opts.jitter;
                        q[1] += (unit3(key, vertex, 1, 0) * 2.0 - 1.0) * opts.jitter;
                        vertex += 1;
                    }
                    [q[0].clamp(0.0, wf), q[1].clamp(0.0, hf)]
                })
                .collect();
            shapes.push(Shape {
                label: class.to_string(),
                points,
                group_id: Some(id as i64),
                description: Some(String::new()),
                shape_type: "polygon".to_string(),
                flags: Map::new(),
                mask: None,
                plane_id: Some(id),
                plane: None,
                plane_frame: None,
                role: Some(if hole { "hole" } else { "region" }.to_string()),
                source: Some("key".to_string()),
                extra: Map::new(),
            });
        }
    }
    shapes
}

/// Background pixels of a binary crop not 4-connected to its border.
fn enclosed_background(img: &GrayImage) -> GrayImage {
    let (w, h) = (img.width() as usize, img.height() as usize);
    let fg: Vec<bool> = img.pixels().map(|p| p.0[0] > 0).collect();
    let mut outside = vec![false; w * h];
    let mut stack: Vec<usize> = Vec::new();
    for x in 0..w {
        stack.push(x);
        stack.push((h - 1) * w + x);
    }
    for y in 0..h {
        stack.push(y * w);
        stack.push(y * w + w - 1);
    }
    while let Some(i) = stack.pop() {
        if outside[i] || fg[i] {
            continue;
        }
        outside[i] = true;
        let (x, y) = (i % w, i / w);
        if x > 0 {
            stack.push(i - 1);
        }
        if x + 1 < w {
            stack.push(i + 1);
        }
        if y > 0 {
            stack.push(i - w);
        }
        if y + 1 < h {
            stack.push(i + w);
        }
    }
    let mut out = GrayImage::new(w as u32, h as u32);
    for (i, p) in out.pixels_mut().enumerate() {
        if !fg[i] && !outside[i] {
            p.0[0] = 255;
        }
    }
    out
}

/// A LabelMe file for key frame `frame` with its traced shapes. `image_path` is relative to the
/// label file.
pub fn label_file(image_path: &str, width: usize, height: usize, frame: usize, shapes: Vec<Shape>) -> LabelFile {
    let mut file = LabelFile::new(image_path, width as u32, height as u32);
    file.shapes = shapes;
    let mut pf = Map::new();
    pf.insert("schema".into(), Value::from(1));
    pf.insert("frame".into(), Value::from(frame as u64));
    file.extra.insert("planeforge".into(), Value::Object(pf));
    file
}

/// Jitter stream of a key frame.
pub fn key(seed: u64, frame: usize) -> u64 {
    stream(seed, 0x1abe, frame as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offset_moves_square_edges_outwards() {
        let sq = [[1.5, 1.5], [3.5, 1.5], [3.5, 3.5], [1.5, 3.5]];
        let out = offset(&sq, 0.5);
        assert!((signed_area(&out).abs() - 9.0).abs() < 1e-9);
        let rev: Vec<[f64; 2]> = sq.iter().rev().copied().collect();
        assert!((signed_area(&offset(&rev, 0.5)).abs() - 9.0).abs() < 1e-9);
        assert!((signed_area(&offset(&sq, -0.5)).abs() - 1.0).abs() < 1e-9);
    }

    #[test]
    fn traced_rectangle_with_hole_matches_its_pixels() {
        let (w, h) = (40, 30);
        let mut map = vec![0u16; w * h];
        for r in 5..25 {
            for c in 4..36 {
                map[r * w + c] = 3;
            }
        }
        for r in 10..16 {
            for c in 10..20 {
                map[r * w + c] = 0;
            }
        }
        let opts = TraceOptions { min_area: 10, min_hole: 10, simplify: 1.0, jitter: 0.0 };
        let shapes = trace(&map, w, h, &["road", "kerb", "facade"], &opts, 0);
        assert_eq!(shapes.len(), 2);
        let region = shapes.iter().find(|s| s.role.as_deref() == Some("region")).unwrap();
        let hole = shapes.iter().find(|s| s.role.as_deref() == Some("hole")).unwrap();
        assert_eq!(region.label, "facade");
        assert_eq!(region.plane_id, Some(2));
        assert!((signed_area(&region.points).abs() - (20.0 * 32.0)).abs() < 1e-6);
        assert!((signed_area(&hole.points).abs() - 60.0).abs() < 1e-6);
    }
}
