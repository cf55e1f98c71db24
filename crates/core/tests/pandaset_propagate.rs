//! Propagation on a real street: PandaSet sequence 002, front camera (`../shared/data/
//! pandaset-002-front/gt`: 960×540, ground-truth metric poses, sparse LiDAR depth with holes, no
//! normal maps, per-pixel LiDAR classes).
//!
//! Frames 56, 65 and 74 are labelled by hand, each on its own from the image
//! (`tests/data/pandaset-002-front/*.json`: the road with the cars on it cut out, and the right-hand
//! brick facade around the trees; 56 and 65 split the road at the centre line into two planes of
//! class road, 74 labels it as one). Each key frame is propagated alone with the default window (4
//! behind, 5 ahead). Each frame's road and facade are compared with the LiDAR classes on the pixels
//! that have a class:
//! road = classes 7-10 (road and markings); facade = class 41 (building) on the right-hand side of
//! the street (LiDAR point more than 3 m right of the camera), i.e. the labelled building and not
//! the buildings across the street. The baseline copies the key-frame mask unchanged.
//!
//! Hole filling is measured on the bottom quarter of the image, where the LiDAR leaves whole rows
//! without a point: there a pixel without a class takes the class of the nearest classed pixels
//! above and below it in its column when they agree and are at most 8 rows apart, and the share of
//! those road pixels labelled road is reported with the image-judged fill on and off
//! (`propagate.fill_colour_max` 12 and 0).
use planeforge_core::labels::raster::{labelled_planes, rasterise};
use planeforge_core::propagate::{self, load_key_labels, FrameSource, PropagateSettings, SceneSource};
use planeforge_core::scale::Metric;
use planeforge_core::scene::{Scene, SceneOptions};
use planeforge_core::sink::{FrameResult, Sink};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// Plane ids of the label files: the carriageway and (56, 65) the left lane, which falls away from
/// it towards the left kerb, are class "road"; the facade.
const ROAD: [u32; 2] = [1, 3];
const FACADE: u32 = 2;
/// The key frames, by image stem.
const KEYS: [&str; 3] = ["56", "65", "74"];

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

/// Per frame: key distance, [road, road copy, facade, facade copy] IoU, bottom-quarter road share.
type Row = (i64, [f64; 4], f64);

fn run_key(
    source: &SceneSource<'_>,
    root: &Path,
    keys: &[propagate::KeyFrameLabels],
    stem: &str,
    fill_colour_max: f64,
) -> Vec<Row> {
    let key = keys.iter().find(|k| source.frames()[k.frame].stem == stem).expect("key frame").clone();
    let settings = PropagateSettings { fill_colour_max, ..PropagateSettings::default() };
    let fit = planeforge_core::fit::FitSettings::default();
    let sink = Collect(Mutex::new(Vec::new()));
    let keys = [key];
    let report = propagate::propagate(source, &keys, &fit, &settings, None, &sink, &|_| {}).expect("propagate");
    for m in &report.messages {
        eprintln!("note ({stem}): {m}");
    }
    let results = sink.0.into_inner().unwrap();
    assert!(results.len() >= 9, "{stem}: {} frames written", results.len());

    // The copy baseline: the key frame's rasterised polygons.
    let (w, h) = (960usize, 540usize);
    let planes = labelled_planes(&keys[0].file);
    let copy = |ids: &[u32]| {
        let mut m = planeforge_core::labels::raster::Mask::new(w, h);
        for p in planes.iter().filter(|p| ids.contains(&p.plane_id)) {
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
        // Bottom quarter: classes carried across rows without a point (see the module).
        let (mut road_px, mut labelled) = (0usize, 0usize);
        for col in 0..w {
            let class_at = |row: usize| sem.get_pixel(col as u32, row as u32)[0] as u32;
            for row in 3 * h / 4..h {
                let mut class = class_at(row);
                if class == 0 {
                    let up = (row.saturating_sub(8)..row).rev().find(|&q| class_at(q) != 0);
                    let down = (row + 1..(row + 9).min(h)).find(|&q| class_at(q) != 0);
                    if let (Some(a), Some(b)) = (up, down) {
                        if b - a <= 8 && class_at(a) == class_at(b) {
                            class = class_at(a);
                        }
                    }
                }
                if (7..=10).contains(&class) {
                    road_px += 1;
                    labelled += lr.contains(&r.labels.get_pixel(col as u32, row as u32)[0]) as usize;
                }
            }
        }
        let d = r.planes.quality.key_distance;
        rows.push((d, ious.map(|i| i.value()), labelled as f64 / road_px.max(1) as f64));
    }
    rows.sort_by_key(|r| r.0);
    rows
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
    assert_eq!(keys.len(), KEYS.len());

    let mut all = Vec::new();
    for stem in KEYS {
        let rows = run_key(&source, &root, &keys, stem, PropagateSettings::default().fill_colour_max);
        let unfilled = run_key(&source, &root, &keys, stem, 0.0);
        eprintln!("key frame {stem}:");
        eprintln!("| Δ | road | road (copy) | facade | facade (copy) | bottom-quarter road labelled (fill off → on) |");
        eprintln!("|---|---|---|---|---|---|");
        for ((d, v, b), (_, _, b0)) in rows.iter().zip(&unfilled) {
            eprintln!("| {d:+} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} → {:.3} |", v[0], v[1], v[2], v[3], b0, b);
        }
        all.extend(rows.into_iter().zip(unfilled).map(|(r, u)| (r, u.2)));
    }
    // Over the three key frames, by key distance.
    let mean = |f: &dyn Fn(&(Row, f64)) -> f64, sel: &dyn Fn(i64) -> bool| {
        let v: Vec<f64> = all.iter().filter(|r| sel(r.0 .0)).map(f).collect();
        v.iter().sum::<f64>() / v.len().max(1) as f64
    };
    eprintln!("all three key frames, mean by key distance:");
    eprintln!("| Δ | road | road (copy) | facade | facade (copy) | bottom-quarter road labelled (fill off → on) |");
    eprintln!("|---|---|---|---|---|---|");
    let mut worst_road = f64::INFINITY;
    for d in -4..=5i64 {
        let at = |x: i64| x == d;
        worst_road = worst_road.min(mean(&|r| r.0 .1[0], &at));
        eprintln!(
            "| {d:+} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} → {:.3} |",
            mean(&|r| r.0 .1[0], &at),
            mean(&|r| r.0 .1[1], &at),
            mean(&|r| r.0 .1[2], &at),
            mean(&|r| r.0 .1[3], &at),
            mean(&|r| r.1, &at),
            mean(&|r| r.0 .2, &at)
        );
    }
    let off = |x: i64| x != 0;
    let (road, road_copy) = (mean(&|r| r.0 .1[0], &off), mean(&|r| r.0 .1[1], &off));
    let (facade, facade_copy) = (mean(&|r| r.0 .1[2], &off), mean(&|r| r.0 .1[3], &off));
    let (bottom_off, bottom_on) = (mean(&|r| r.1, &off), mean(&|r| r.0 .2, &off));
    let key_facade = mean(&|r| r.0 .1[2], &|x| x == 0);
    eprintln!(
        "mean over the other frames: road {road:.3} (copy {road_copy:.3}), facade {facade:.3} (copy {facade_copy:.3}); \
         bottom-quarter road labelled {bottom_off:.3} → {bottom_on:.3}; key frames' facade {key_facade:.3}"
    );
    // Key frame 74 labels its road as one polygon over a road that is two planes (its crown):
    // without the second piece its road falls to 0.86-0.91 and the mean at +4 and +5 below 0.93.
    assert!(worst_road >= 0.93, "road IoU {worst_road:.3} at some key distance");
    assert!(road >= road_copy + 0.03, "road IoU {road:.3} not clearly above the copy baseline {road_copy:.3}");
    assert!(facade >= facade_copy + 0.15, "facade IoU {facade:.3} does not clearly beat the copy {facade_copy:.3}");
    // The LiDAR's building class holds what it saw through the windows; without `see_through`
    // the facade is 0.889.
    assert!(facade >= 0.90, "facade IoU {facade:.3}");
    assert!(facade >= key_facade - 0.1, "facade IoU {facade:.3} falls far below its key-frame IoU {key_facade:.3}");
    assert!(
        bottom_on > bottom_off,
        "hole filling adds no road in the bottom quarter: {bottom_off:.3} → {bottom_on:.3}"
    );
}
