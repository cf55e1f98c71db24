//! Holes in the depth, judged against what borders them: a small scene with exact geometry (camera
//! at the origin looking down +z, 1.5 m above a road, a sidewalk 15 cm higher right of x = 1 m
//! with its kerb face), labelled in a key frame that has depth everywhere; the target frame, at the
//! same pose, has no depth on the sidewalk (texture-less, as stereo leaves it) and a car parked
//! across the kerb line in front of it, with a window stereo found no depth in.
//! - The sidewalk's hole is bordered by the kerb face (behind its plane) as much as by the car (in
//!   front): it is open, and the sidewalk fills it.
//! - The window is enclosed by its car: it lies inside an occluder and stays unclaimed.
mod small_scene;

use nalgebra::Vector3;
use planeforge_core::fit::FitSettings;
use planeforge_core::labels::labelme::{LabelFile, Shape};
use planeforge_core::propagate::{self, KeyFrameLabels, PropagateSettings};
use small_scene::{Collect, Painted, Rect};

const W: usize = 640;
const H: usize = 480;
const F: f64 = 600.0;
/// Camera height above the road, and above the sidewalk.
const ROAD: f64 = 1.5;
const WALK: f64 = 1.35;
/// The kerb line, metres right of the camera.
const KERB: f64 = 1.0;

fn ray(c: usize, r: usize) -> Vector3<f64> {
    Vector3::new((c as f64 + 0.5 - W as f64 / 2.0) / F, (r as f64 + 0.5 - H as f64 / 2.0) / F, 1.0)
}

/// What the ray of pixel (c, r) meets first, and its depth.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Hit {
    Road,
    Walk,
    KerbFace,
    Sky,
}

fn hit(c: usize, r: usize) -> (Hit, f64) {
    let d = ray(c, r);
    if d.y <= 0.0 {
        return (Hit::Sky, 0.0);
    }
    let z_walk = WALK / d.y;
    if d.x * z_walk >= KERB {
        return (Hit::Walk, z_walk);
    }
    let z_road = ROAD / d.y;
    if d.x * z_road >= KERB {
        return (Hit::KerbFace, KERB / d.x);
    }
    (Hit::Road, z_road)
}

/// A car across the kerb line, 4 m away, and its window, seen where the sidewalk is behind it.
const CAR: Rect = Rect([400, 520, 300, 400]);
const WINDOW: Rect = Rect([450, 510, 310, 340]);

fn depth(index: usize, c: usize, r: usize) -> f32 {
    let (what, z) = hit(c, r);
    if index == 0 {
        z as f32
    } else if WINDOW.holds(c, r) || what == Hit::Walk && !CAR.holds(c, r) {
        0.0
    } else if CAR.holds(c, r) {
        4.0
    } else {
        z as f32
    }
}

/// The image position of a point on the sidewalk's kerb edge at depth `z`, and on the road's.
fn kerb_point(height: f64, z: f64) -> [f64; 2] {
    [W as f64 / 2.0 + F * KERB / z, H as f64 / 2.0 + F * height / z]
}

#[test]
fn an_open_hole_is_filled_and_a_hole_inside_an_occluder_is_not() {
    let source = Painted::new(2, (W, H, F), depth);
    // The key frame's polygons, from 30 m to the image bottom.
    let (w, h) = (W as f64, H as f64);
    let bottom = |height: f64| F * height / (h / 2.0);
    let walk = vec![kerb_point(WALK, 30.0), [w, kerb_point(WALK, 30.0)[1]], [w, h], kerb_point(WALK, bottom(WALK))];
    let road = vec![[0.0, kerb_point(ROAD, 30.0)[1]], kerb_point(ROAD, 30.0), kerb_point(ROAD, bottom(ROAD)), [0.0, h]];
    let mut file = LabelFile::new("000000.png", W as u32, H as u32);
    file.shapes.push(Shape::region("road", 1, road));
    file.shapes.push(Shape::region("sidewalk", 2, walk));
    let keys = vec![KeyFrameLabels { frame: 0, path: "000000.json".into(), file }];
    let sink = Collect::default();
    let report = propagate::propagate(
        &source,
        &keys,
        &FitSettings::default(),
        &PropagateSettings::default(),
        None,
        &sink,
        &|_| {},
    )
    .expect("propagate");
    assert!(report.plane_map.planes.iter().any(|p| p.id == 2), "sidewalk not fitted: {:?}", report.messages);
    let results = sink.0.into_inner().unwrap();
    let target = results.iter().find(|r| r.frame_index == 1).expect("target frame written");
    let label = target.planes.labels.iter().find(|l| l.plane_id == 2).map(|l| l.label as u8);
    let labels = target.labels.as_raw();
    // The sidewalk's visible pixels nearer than 30 m, outside the car, and the window's.
    let (mut visible, mut claimed, mut window, mut window_claimed) = (0, 0, 0, 0);
    for r in 0..H {
        for c in 0..W {
            let (what, z) = hit(c, r);
            let is_walk = Some(labels[r * W + c]) == label;
            if WINDOW.holds(c, r) {
                window += 1;
                window_claimed += is_walk as usize;
            } else if what == Hit::Walk && z <= 30.0 && !CAR.holds(c, r) {
                visible += 1;
                claimed += is_walk as usize;
            }
        }
    }
    let share = claimed as f64 / visible as f64;
    assert!(share >= 0.95, "sidewalk without depth: {claimed} of {visible} visible pixels claimed ({share:.3})");
    assert_eq!(window_claimed, 0, "{window_claimed} of the window's {window} pixels claimed by the sidewalk");
}
