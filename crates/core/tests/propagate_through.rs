//! Pixels seen through a labelled wall: a wall 10 m ahead (camera at the origin looking down +z),
//! the street 30 m away around it, labelled in a key frame where the wall is whole. In the target
//! frame (same pose) the depth behind a window inside the wall is the room 4 m behind the glass, and
//! the wall ends 40 columns short of the labelled polygon's right edge (the street shows there).
//! - The window is enclosed by the wall's own pixels: the person drew the wall over it, so it is
//!   the wall's (`seen_through` in the record), unless `see_through` is off.
//! - The strip past the wall's end borders the wall on one side only: it stays unclaimed.
mod small_scene;

use planeforge_core::fit::FitSettings;
use planeforge_core::labels::labelme::{LabelFile, Shape};
use planeforge_core::propagate::{self, KeyFrameLabels, PropagateSettings};
use small_scene::{Collect, Painted, Rect};

const W: usize = 640;
const H: usize = 480;
const F: f64 = 600.0;

/// The labelled wall, the window in it, and the strip where the target's wall has ended.
const WALL: Rect = Rect([100, 540, 80, 400]);
const WINDOW: Rect = Rect([250, 350, 150, 250]);
const GONE: Rect = Rect([500, 540, 80, 400]);

fn depth(index: usize, c: usize, r: usize) -> f32 {
    if WALL.holds(c, r) && (index == 0 || !GONE.holds(c, r)) {
        if index == 1 && WINDOW.holds(c, r) {
            14.0
        } else {
            10.0
        }
    } else {
        30.0
    }
}

/// (window pixels claimed by the wall, strip pixels claimed, the record's `seen_through`).
fn run(settings: &PropagateSettings) -> (usize, usize, u64) {
    let source = Painted::new(2, (W, H, F), depth);
    let [c0, c1, r0, r1] = WALL.0.map(|v| v as f64);
    let mut file = LabelFile::new("000000.png", W as u32, H as u32);
    file.shapes.push(Shape::region("facade", 1, vec![[c0, r0], [c1, r0], [c1, r1], [c0, r1]]));
    let keys = vec![KeyFrameLabels { frame: 0, path: "000000.json".into(), file }];
    let sink = Collect::default();
    let report = propagate::propagate(&source, &keys, &FitSettings::default(), settings, None, &sink, &|_| {})
        .expect("propagate");
    assert!(report.plane_map.planes.iter().any(|p| p.id == 1), "wall not fitted: {:?}", report.messages);
    let results = sink.0.into_inner().unwrap();
    let target = results.iter().find(|r| r.frame_index == 1).expect("target frame written");
    let label = target.planes.labels.iter().find(|l| l.plane_id == 1).map(|l| l.label as u8);
    let labels = target.labels.as_raw();
    let (mut window, mut strip) = (0, 0);
    for r in 0..H {
        for c in 0..W {
            let wall = Some(labels[r * W + c]) == label;
            window += (WINDOW.holds(c, r) && wall) as usize;
            strip += (GONE.holds(c, r) && wall) as usize;
        }
    }
    (window, strip, target.planes.quality.seen_through.get(&1).copied().unwrap_or(0))
}

#[test]
fn a_window_the_wall_encloses_is_the_walls_and_the_street_past_its_end_is_not() {
    let n = 100 * 100;
    let (window, strip, through) = run(&PropagateSettings::default());
    assert!(window as f64 >= 0.99 * n as f64, "{window} of the window's {n} pixels claimed by the wall");
    assert_eq!(strip, 0, "{strip} pixels past the wall's end claimed");
    assert!(through as usize >= window && through as usize <= window + 400, "record says {through}, claimed {window}");
    let off = run(&PropagateSettings { see_through: false, ..PropagateSettings::default() });
    assert_eq!(off, (0, 0, 0), "with see_through off");
}
