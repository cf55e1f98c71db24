//! Holes judged by what encloses them, on small exact scenes (camera at the origin looking down +z,
//! key frame and target frame at the same pose, the key frame with depth everywhere):
//! - A wall whose key-frame polygon overshoots its top into the sky. In the target frame the wall
//!   is texture-less (depth only on a small patch) and the sky has no depth: the filled extent
//!   borders the wall's own pixels on the patch, so the image bounds it, and the wall keeps its
//!   grey pixels and not the sky's.
//! - Two walls, the left one nearer, its polygon reaching past its edge over the right one. The
//!   right wall has a texture-less hole there: the nearer wall's extent covers part of it, but
//!   the right wall's own pixels border it, so the hole is the right wall's.
//! - The same two walls, the farther one lower with sky above it, and both polygons reaching into
//!   the sky. The hole in the farther wall now opens into the sky: the part of it that goes to the
//!   farther wall, and the part that stays with the nearer one, are both bounded by the image, so
//!   neither wall takes the sky.
//! - A road labelled near the camera, grown outward in the target frame. A scan-line gap across the
//!   road is enclosed by road and is claimed; a texture-less strip beside the road with no depth,
//!   as grey as the road, is not: growth into it stops `fill_run_px` from the road and leaves a
//!   band bordered by unclaimed holes.
mod small_scene;

use image::Rgb;
use planeforge_core::fit::FitSettings;
use planeforge_core::labels::labelme::{LabelFile, Shape};
use planeforge_core::propagate::{self, KeyFrameLabels, PropagateSettings};
use planeforge_core::sink::FrameResult;
use small_scene::{Collect, Painted, Rect};

const W: usize = 640;
const H: usize = 480;
const F: f64 = 600.0;
const GREY: Rgb<u8> = Rgb([120, 120, 120]);
const SKY: Rgb<u8> = Rgb([150, 190, 240]);

/// Depth and image of frame `index` at pixel (column, row).
type Paint = (fn(usize, usize, usize) -> f32, fn(usize, usize, usize) -> Rgb<u8>);

/// Propagates the key frame's `shapes` to frame 1; returns frame 1's answer and the label of
/// plane 1 in it.
fn target(paint: Paint, shapes: Vec<Shape>) -> (FrameResult, u8) {
    let result = answer(paint, shapes, 1);
    let label = label_of(&result, 1);
    (result, label)
}

/// The label of plane `id` in a frame's answer.
fn label_of(result: &FrameResult, id: u32) -> u8 {
    result.planes.labels.iter().find(|l| l.plane_id == id).unwrap_or_else(|| panic!("plane {id} in frame 1")).label
        as u8
}

/// Frame 1's answer when the key frame's `shapes` are propagated; plane `fitted` must be fitted.
fn answer(paint: Paint, shapes: Vec<Shape>, fitted: u32) -> FrameResult {
    let source = Painted { image: Some(paint.1), ..Painted::new(2, (W, H, F), paint.0) };
    let mut file = LabelFile::new("000000.png", W as u32, H as u32);
    file.shapes = shapes;
    let keys = vec![KeyFrameLabels { frame: 0, path: "000000.json".into(), file }];
    let sink = Collect::default();
    let settings = PropagateSettings::default();
    let report = propagate::propagate(&source, &keys, &FitSettings::default(), &settings, None, &sink, &|_| {})
        .expect("propagate");
    assert!(report.plane_map.planes.iter().any(|p| p.id == fitted), "plane not fitted: {:?}", report.messages);
    sink.0.into_inner().unwrap().into_iter().find(|r| r.frame_index == 1).expect("frame 1 written")
}

/// Share of the pixels `which` selects that `label` holds, and their number.
fn claimed(result: &FrameResult, label: u8, which: impl Fn(usize, usize) -> bool) -> (f64, usize) {
    let labels = result.labels.as_raw();
    let (mut n, mut hit) = (0usize, 0usize);
    for r in 0..H {
        for c in 0..W {
            if which(c, r) {
                n += 1;
                hit += (labels[r * W + c] == label) as usize;
            }
        }
    }
    (hit as f64 / n.max(1) as f64, n)
}

/// The wall: fronto-parallel at 10 m below row `WALL_TOP`, sky above it.
const WALL_TOP: usize = 100;
/// The polygon reaches 20 rows above the wall's top.
const POLYGON: Rect = Rect([100, 540, 80, H]);
/// Where the target frame has the wall's depth.
const PATCH: Rect = Rect([300, 320, 300, 320]);

const WALL: Paint = (wall_depth, wall_image);

fn wall_depth(index: usize, c: usize, r: usize) -> f32 {
    if r >= WALL_TOP && (index == 0 || PATCH.holds(c, r)) {
        10.0
    } else {
        0.0
    }
}

fn wall_image(_: usize, _: usize, r: usize) -> Rgb<u8> {
    if r < WALL_TOP {
        SKY
    } else {
        GREY
    }
}

#[test]
fn an_extent_past_a_walls_top_fills_the_wall_and_not_the_sky() {
    let [c0, c1, r0, r1] = POLYGON.0.map(|v| v as f64);
    let (result, label) = target(WALL, vec![Shape::region("facade", 1, vec![[c0, r0], [c1, r0], [c1, r1], [c0, r1]])]);
    let (wall_share, wall_n) = claimed(&result, label, |c, r| POLYGON.holds(c, r) && r >= WALL_TOP);
    let (sky_share, sky_n) = claimed(&result, label, |c, r| POLYGON.holds(c, r) && r < WALL_TOP);
    assert!(wall_share >= 0.95, "wall without depth: {wall_share:.3} of {wall_n} pixels claimed");
    assert!(sky_share <= 0.01, "sky inside the extent: {sky_share:.3} of {sky_n} pixels claimed");
}

/// The road, 1.5 m below the camera; labelled from `ROAD_FROM` down, right of `STRIP`.
const CAM_HEIGHT: f64 = 1.5;
const ROAD_FROM: usize = 330;
/// The texture-less strip left of the road (no depth in the target frame).
const STRIP: Rect = Rect([0, 150, 270, H]);
/// A scan-line gap across the road, outside the labelled polygon.
const GAP: Rect = Rect([200, W, 300, 303]);

const ROAD: Paint = (road_depth, road_image);

/// The ray's downward slope at row `r` (≤ 0: above the horizon).
fn slope(r: usize) -> f64 {
    (r as f64 + 0.5 - H as f64 / 2.0) / F
}

fn road_depth(index: usize, c: usize, r: usize) -> f32 {
    let hole = index == 1 && (STRIP.holds(c, r) || GAP.holds(c, r));
    if slope(r) <= 0.0 || hole {
        0.0
    } else {
        (CAM_HEIGHT / slope(r)) as f32
    }
}

fn road_image(_: usize, _: usize, r: usize) -> Rgb<u8> {
    if slope(r) <= 0.0 {
        SKY
    } else {
        GREY
    }
}

#[test]
fn growth_keeps_a_gap_the_road_encloses_and_drops_a_band_it_does_not() {
    let (c0, r0, w, h) = (STRIP.0[1] as f64, ROAD_FROM as f64, W as f64, H as f64);
    let (result, label) = target(ROAD, vec![Shape::region("road", 1, vec![[c0, r0], [w, r0], [w, h], [c0, h]])]);
    let (gap, gap_n) = claimed(&result, label, |c, r| GAP.holds(c, r));
    let (strip, strip_n) = claimed(&result, label, |c, r| STRIP.holds(c, r));
    assert!(gap >= 0.95, "scan-line gap: {gap:.3} of {gap_n} pixels claimed");
    assert!(strip <= 0.01, "strip beside the road: {strip:.3} of {strip_n} pixels claimed");
}

/// The left wall at 8 m ends at column `EDGE`; the right wall at 10 m is seen beyond it.
const EDGE: usize = 300;
/// The left wall's polygon reaches this far right.
const LEFT_POLYGON_END: usize = 340;
/// The right wall's texture-less hole in the target frame.
const HOLE: Rect = Rect([310, 400, 100, 300]);

const WALLS: Paint = (walls_depth, |_, _, _| GREY);

fn walls_depth(index: usize, c: usize, r: usize) -> f32 {
    if index == 1 && HOLE.holds(c, r) {
        0.0
    } else if c < EDGE {
        8.0
    } else {
        10.0
    }
}

#[test]
fn a_hole_bordered_by_the_farther_wall_is_the_farther_walls() {
    let (h, w) = (H as f64, W as f64);
    let left = vec![[0.0, 0.0], [LEFT_POLYGON_END as f64, 0.0], [LEFT_POLYGON_END as f64, h], [0.0, h]];
    let right = vec![[EDGE as f64, 0.0], [w, 0.0], [w, h], [EDGE as f64, h]];
    let shapes = vec![Shape::region("facade", 1, left), Shape::region("facade", 2, right)];
    let result = answer(WALLS, shapes, 2);
    let far = label_of(&result, 2);
    let under = |c: usize, r: usize| HOLE.holds(c, r) && c < LEFT_POLYGON_END;
    let (share, n) = claimed(&result, far, under);
    assert!(share >= 0.95, "hole under the nearer wall's extent: {share:.3} of {n} pixels given the farther wall");
}

/// The farther wall's top: sky above it, right of `EDGE`.
const LOW_TOP: usize = 100;
/// The farther wall's polygon reaches this many rows above its top.
const OVERSHOOT: usize = 20;

const LOW_WALLS: Paint = (low_walls_depth, low_walls_image);

fn sky_right(c: usize, r: usize) -> bool {
    c >= EDGE && r < LOW_TOP
}

fn low_walls_depth(index: usize, c: usize, r: usize) -> f32 {
    if sky_right(c, r) {
        0.0
    } else {
        walls_depth(index, c, r)
    }
}

fn low_walls_image(_: usize, c: usize, r: usize) -> Rgb<u8> {
    if sky_right(c, r) {
        SKY
    } else {
        GREY
    }
}

#[test]
fn a_hole_given_to_the_farther_wall_does_not_take_the_sky() {
    let (h, w) = (H as f64, W as f64);
    let top = (LOW_TOP - OVERSHOOT) as f64;
    let left = vec![[0.0, 0.0], [LEFT_POLYGON_END as f64, 0.0], [LEFT_POLYGON_END as f64, h], [0.0, h]];
    let right = vec![[EDGE as f64, top], [w, top], [w, h], [EDGE as f64, h]];
    let shapes = vec![Shape::region("facade", 1, left), Shape::region("facade", 2, right)];
    let result = answer(LOW_WALLS, shapes, 2);
    let far = label_of(&result, 2);
    let under = |c: usize, r: usize| HOLE.holds(c, r) && c < LEFT_POLYGON_END;
    let (share, n) = claimed(&result, far, under);
    assert!(share >= 0.95, "hole under the nearer wall's extent: {share:.3} of {n} pixels given the farther wall");
    let in_polygons = |c: usize, r: usize| sky_right(c, r) && (c < LEFT_POLYGON_END || r + OVERSHOOT >= LOW_TOP);
    let (sky, sky_n) = claimed(&result, 0, in_polygons);
    assert!(sky >= 0.99, "sky inside the polygons: {:.3} of {sky_n} pixels claimed", 1.0 - sky);
}
