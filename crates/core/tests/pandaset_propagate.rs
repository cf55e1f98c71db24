//! Propagation on a real street: PandaSet sequence 002, front camera (`../shared/data/
//! pandaset-002-front/gt`: 960×540, ground-truth metric poses, sparse LiDAR depth with holes, no
//! normal maps, per-pixel LiDAR classes).
//!
//! Frame 65 is labelled by hand (`tests/data/pandaset-002-front/65.json`: the road with the cars on
//! it cut out, and the right-hand brick facade around the tree) and propagated ±10 frames. Each
//! frame's road and facade are compared with the LiDAR classes on the pixels that have a class:
//! road = classes 7-10 (road and markings); facade = class 41 (building) on the right-hand side of
//! the street (LiDAR point more than 3 m right of the camera), i.e. the labelled building and not
//! the buildings across the street. The baseline copies the key-frame mask unchanged.
use planeforge_core::labels::raster::{labelled_planes, rasterise};
use planeforge_core::propagate::{self, load_key_labels, FrameSource, PropagateSettings, SceneSource};
use planeforge_core::scale::Metric;
use planeforge_core::scene::{Scene, SceneOptions};
use planeforge_core::sink::{FrameResult, Sink};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Plane ids of `65.json`: the carriageway and the left lane (which falls away from it towards the
/// left kerb, so it is its own plane) are both class "road"; the facade.
const ROAD: [u32; 2] = [1, 3];
const FACADE: u32 = 2;

fn shared() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/pandaset-002-front/gt")
}

struct Collect(Mutex<Vec<FrameResult>>);

impl Sink for Collect {
    fn accept(&self, r: &FrameResult) -> planeforge_core::Result<()> {
        self.0.lock().unwrap().push(r.clone());
        Ok(())
    }
}

/// Intersection and union over the pixels that have a class.
#[derive(Default, Clone, Copy, Debug)]
struct Iou {
    inter: usize,
    union: usize,
}

impl Iou {
    fn add(&mut self, pred: bool, truth: bool) {
        self.inter += (pred && truth) as usize;
        self.union += (pred || truth) as usize;
    }
    fn value(&self) -> f64 {
        self.inter as f64 / self.union.max(1) as f64
    }
}

#[test]
fn road_and_facade_follow_the_lidar_classes() {
    let root = shared();
    assert!(root.join("sparse/0").is_dir(), "{} is missing", root.display());
    let scene = Scene::open(&root, &SceneOptions::default()).expect("scene");
    // The ground-truth poses are metric.
    let source = SceneSource::new(&scene, Metric::factor(1.0, "metric workspace"));
    let labels_dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/pandaset-002-front");
    let (keys, msgs) = load_key_labels(&labels_dir, source.frames());
    assert!(msgs.is_empty(), "{msgs:?}");
    assert_eq!(keys.len(), 1);
    let key = keys[0].frame;
    assert_eq!(source.frames()[key].stem, "65");
    let settings = PropagateSettings { ahead: 10, behind: 10, ..PropagateSettings::default() };
    let fit = planeforge_core::fit::FitSettings::default();
    let sink = Collect(Mutex::new(Vec::new()));
    let report = propagate::propagate(&source, &keys, &fit, &settings, None, &sink, &|_| {}).expect("propagate");
    for m in &report.messages {
        eprintln!("note: {m}");
    }
    let results = sink.0.into_inner().unwrap();
    assert_eq!(results.len(), 21, "frames 55..=75");

    // The copy baseline: the key frame's rasterised polygons.
    let (w, h) = (960usize, 540usize);
    let planes = labelled_planes(&keys[0].file);
    let copy = |ids: &[u32]| {
        let mut m = planeforge_core::labels::raster::Mask::new(w, h);
        for id in ids {
            let p = planes.iter().find(|p| p.plane_id == *id).expect("plane");
            for (a, b) in m.data.iter_mut().zip(rasterise(p, 960, 540, w, h).data) {
                *a |= b;
            }
        }
        m
    };
    let (copy_road, copy_facade) = (copy(&ROAD), copy(&[FACADE]));

    let mut rows = Vec::new();
    for r in &results {
        let stem = &r.stem;
        let sem = image::open(root.join("semantic").join(format!("{stem}.png"))).expect("semantic").into_luma8();
        let maps = source.load(r.frame_index, false).unwrap().unwrap();
        let rays = planeforge_core::propagate::rays::Rays::new(&maps.camera).unwrap();
        let labels_of = |ids: &[u32]| -> Vec<u8> {
            r.planes.labels.iter().filter(|l| ids.contains(&l.plane_id)).map(|l| l.label as u8).collect()
        };
        let (lr, lf) = (labels_of(&ROAD), labels_of(&[FACADE]));
        let mut ious = [Iou::default(); 4]; // road ours, road copy, facade ours, facade copy
        for row in 0..h {
            for col in 0..w {
                let class = sem.get_pixel(col as u32, row as u32)[0] as u32;
                if class == 0 {
                    continue;
                }
                let z = maps.depth.depth(row, col) as f64;
                let x_cam = rays.ray(row, col).x * z;
                let road = (7..=10).contains(&class);
                let facade = class == 41 && x_cam > 3.0;
                let pred = r.labels.get_pixel(col as u32, row as u32)[0];
                ious[0].add(lr.contains(&pred), road);
                ious[1].add(copy_road.get(row, col), road);
                ious[2].add(lf.contains(&pred), facade);
                ious[3].add(copy_facade.get(row, col), facade);
            }
        }
        let d = r.planes.quality.key_distance;
        rows.push((d, ious.map(|i| i.value())));
    }
    rows.sort_by_key(|r| r.0);
    eprintln!("| Δ | road | road (copy) | facade | facade (copy) |");
    eprintln!("|---|---|---|---|---|");
    for (d, v) in &rows {
        eprintln!("| {d:+} | {:.3} | {:.3} | {:.3} | {:.3} |", v[0], v[1], v[2], v[3]);
    }
    let mean = |k: usize| rows.iter().filter(|r| r.0 != 0).map(|r| r.1[k]).sum::<f64>() / (rows.len() - 1) as f64;
    let at_key = rows.iter().find(|r| r.0 == 0).expect("key frame").1;
    let (road, road_copy, facade, facade_copy) = (mean(0), mean(1), mean(2), mean(3));
    eprintln!(
        "mean over ±10: road {road:.3} (copy {road_copy:.3}), facade {facade:.3} (copy {facade_copy:.3}); \
         key frame: road {:.3}, facade {:.3}",
        at_key[0], at_key[2]
    );
    assert!(road >= 0.85, "road IoU {road:.3}");
    assert!(road >= road_copy - 0.02, "road IoU {road:.3} below the copy baseline {road_copy:.3}");
    assert!(facade >= facade_copy + 0.15, "facade IoU {facade:.3} does not clearly beat the copy {facade_copy:.3}");
    assert!(facade >= at_key[2] - 0.1, "facade IoU {facade:.3} falls far below its key-frame IoU {:.3}", at_key[2]);
}
