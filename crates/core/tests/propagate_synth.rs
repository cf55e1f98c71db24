//! Propagation measured against the exact ground truth of a synthetic street (`colmap` noise, a key
//! frame every 10th): per-plane DICE by distance to the key frame, normal and offset errors of the
//! camera-frame planes, and the default method against the dissertation's.
//!
//! The full-size numbers of the README come from `cargo test -p planeforge-core --test
//! propagate_synth full_size_numbers -- --ignored --nocapture` (about 3 minutes; the default `planeforge synth` street: 100 frames at
//! 1280×720, on which the acceptance numbers are defined); the CI test runs the same measurement on
//! a smaller street.
//!
//! Which planes count, the same rule for both methods: in each non-key frame, every plane that a
//! key frame reaching the frame labelled and that the key-frame fit kept (the dissertation's rules
//! drop planes mostly beyond `max_depth_m`, and planes no key frame fits), whose ground truth nearer
//! than `max_depth_m` covers at least `w·h/2500` pixels of the frame — the size below which the
//! label tracer draws no polygon, i.e. a part of a plane nobody would label. A plane is matched to
//! ground truth by its id (ids are stable across the sequence); pixels the method gives another
//! plane count as misses, a missing plane scores 0.
//!
//! Why the CI street is 640×360 and not smaller: DICE is a boundary measure, and the key-frame
//! polygons are drawn to about a pixel. At 480×270 the windows, reveals and doors that pass the
//! size rule are mostly under 200 pixels, and there the key frames' own polygons only reach a DICE
//! of 0.946 against the ground truth — the acceptance bound could not be met by any propagation of
//! those labels. At 640×360 the key frames' own polygons reach about 0.96, closer to the full-size
//! street.
use planeforge_core::colmap::Reconstruction;
use planeforge_core::project::{Overrides, Project, ScaleState};
use planeforge_core::propagate::{self, KeyFrameLabels, Method, PropagateSettings, SceneSource};
use planeforge_core::records::GtPlanes;
use planeforge_core::sink::{FrameResult, Sink};
use planeforge_core::synth::{self, NoisePreset, SynthConfig};
use planeforge_core::Plane;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::Path;
use std::sync::Mutex;

struct Collect(Mutex<Vec<FrameResult>>);

impl Sink for Collect {
    fn accept(&self, r: &FrameResult) -> planeforge_core::Result<()> {
        self.0.lock().unwrap().push(r.clone());
        Ok(())
    }
}

fn make_street(dir: &Path, frames: usize, width: usize, height: usize, seed: u64) {
    let config = SynthConfig {
        seed,
        frames,
        width,
        height,
        noise: NoisePreset::Colmap,
        keyframe_every: 10,
        shadows: false,
        ..SynthConfig::default()
    };
    synth::generate(&config, dir, &mut |_| {}).expect("synthetic street");
}

fn open(dir: &Path) -> Project {
    Project::open(dir, &Overrides::none()).expect("project")
}

/// Frame results, and the plane ids the key-frame fits kept (the fit drops planes mostly beyond
/// `max_depth_m`, by the 60 % rule).
fn run(p: &Project, keys: &[KeyFrameLabels], settings: &PropagateSettings) -> (Vec<FrameResult>, BTreeSet<u32>) {
    // The scale for these key frames (a subset of the project's in the reach test).
    let metric = match p.resolve_scale(keys).0 {
        ScaleState::Resolved(m) => m,
        ScaleState::Unresolved(why) => panic!("scale: {why}"),
    };
    let source = SceneSource::new(&p.scene, metric);
    let sink = Collect(Mutex::new(Vec::new()));
    let report =
        propagate::propagate(&source, keys, &p.settings.fit, settings, None, &sink, &|_| {}).expect("propagate");
    for m in &report.messages {
        eprintln!("  note: {m}");
    }
    let mut v = sink.0.into_inner().unwrap();
    v.sort_by_key(|r| r.frame_index);
    let kept =
        report.plane_map.planes.iter().flat_map(|p| std::iter::once(p.id).chain(p.aliases.iter().copied())).collect();
    (v, kept)
}

#[derive(Default, Debug, Clone)]
struct Stats {
    /// |key distance| → (sum of DICE, count) over (plane, frame) pairs.
    dice: BTreeMap<usize, (f64, usize)>,
    normal_deg: (f64, usize),
    offset_rel: (f64, usize),
    /// class → (sum of DICE, count, sum of normal error, count).
    by_class: BTreeMap<String, (f64, usize, f64, usize)>,
    /// Every normal error, degrees.
    normal_errors: Vec<f64>,
}

impl Stats {
    fn dice_within(&self, lo: usize, hi: usize) -> f64 {
        let (s, n) = self.dice.range(lo..=hi).fold((0.0, 0), |(s, n), (_, &(a, b))| (s + a, n + b));
        if n == 0 {
            f64::NAN
        } else {
            s / n as f64
        }
    }
    fn normal(&self) -> f64 {
        self.normal_deg.0 / self.normal_deg.1.max(1) as f64
    }
    fn offset(&self) -> f64 {
        self.offset_rel.0 / self.offset_rel.1.max(1) as f64
    }
}

/// Per-plane DICE of every non-key frame against the ground-truth segmentation, over the planes
/// its key frames labelled (and the fit kept) that cover at least `min_area` pixels of the truth
/// nearer than `max_depth` (the product's rule: farther pixels are not part of a plane); plane
/// errors of every output label against the true camera-frame plane: the angle between the normals
/// and |d − d_true| over the plane's mean true depth in the frame.
fn evaluate(
    dir: &Path,
    (results, kept): &(Vec<FrameResult>, BTreeSet<u32>),
    keys: &[KeyFrameLabels],
    min_area: usize,
    max_depth: f32,
) -> Stats {
    let gt: GtPlanes = planeforge_core::atomic::read_json(&dir.join("gt/planes.json")).expect("gt planes");
    let class_of: HashMap<u32, String> = gt.planes.iter().map(|p| (p.id, p.class.clone())).collect();
    let gt_planes: HashMap<u32, Plane> = gt
        .planes
        .iter()
        .map(|p| (p.id, Plane::new(nalgebra::Vector3::new(p.n[0], p.n[1], p.n[2]), p.d).unwrap()))
        .collect();
    let truth = Reconstruction::read(&dir.join("gt/sparse/0")).expect("gt poses");
    let poses: HashMap<String, planeforge_core::colmap::Pose> =
        truth.images.values().map(|i| (i.name.clone(), i.cam_from_world)).collect();
    let key_stems: HashMap<String, BTreeSet<u32>> = keys
        .iter()
        .map(|k| {
            let stem = k.path.file_stem().unwrap().to_string_lossy().into_owned();
            let ids = planeforge_core::labels::raster::labelled_planes(&k.file).iter().map(|p| p.plane_id).collect();
            (stem, ids)
        })
        .collect();
    let mut stats = Stats::default();
    for r in results {
        let q = &r.planes.quality;
        if q.key_distance == 0 {
            continue;
        }
        let seg =
            image::open(dir.join("gt/segmentation").join(format!("{}.png", r.stem))).expect("gt seg").into_luma16();
        let depth =
            planeforge_core::colmap::DepthMap::read(&dir.join("gt/depth").join(format!("{}.bin", r.planes.image)))
                .expect("gt depth");
        assert_eq!((seg.width(), seg.height()), (r.labels.width(), r.labels.height()));
        let label_to_id: HashMap<u8, u32> = r.planes.labels.iter().map(|l| (l.label as u8, l.plane_id)).collect();
        let offered: BTreeSet<u32> = q
            .source_key_frames
            .iter()
            .filter_map(|s| key_stems.get(s))
            .flatten()
            .copied()
            .filter(|id| kept.contains(id))
            .collect();
        let mut inter: HashMap<u32, usize> = HashMap::new();
        let mut pred: HashMap<u32, usize> = HashMap::new();
        let mut truth_area: HashMap<u32, usize> = HashMap::new();
        let mut truth_depth: HashMap<u32, f64> = HashMap::new();
        for ((p, g), z) in r.labels.as_raw().iter().zip(seg.as_raw()).zip(&depth.0.data) {
            let pid = label_to_id.get(p).copied();
            let gid = (*g > 0 && *z <= max_depth).then(|| *g as u32 - 1);
            if let Some(a) = pid {
                *pred.entry(a).or_default() += 1;
            }
            if let Some(b) = gid {
                *truth_area.entry(b).or_default() += 1;
                *truth_depth.entry(b).or_default() += *z as f64;
                if pid == Some(b) {
                    *inter.entry(b).or_default() += 1;
                }
            }
        }
        let d = q.key_distance.unsigned_abs() as usize;
        for id in &offered {
            let g = truth_area.get(id).copied().unwrap_or(0);
            if g < min_area {
                continue;
            }
            let pa = pred.get(id).copied().unwrap_or(0);
            let i = inter.get(id).copied().unwrap_or(0);
            let dice = 2.0 * i as f64 / (pa + g) as f64;
            let e = stats.dice.entry(d).or_default();
            e.0 += dice;
            e.1 += 1;
            let c = stats.by_class.entry(class_of[id].clone()).or_default();
            c.0 += dice;
            c.1 += 1;
        }
        let pose = poses[&r.planes.image];
        for l in &r.planes.labels {
            let Some(gp) = gt_planes.get(&l.plane_id) else { continue };
            if truth_area.get(&l.plane_id).copied().unwrap_or(0) < min_area {
                continue;
            }
            let g = gp.to_cam(&pose).facing_origin();
            let n = nalgebra::Vector3::new(l.n_cam[0], l.n_cam[1], l.n_cam[2]);
            let p = Plane::new(n, l.d_cam).unwrap().facing_origin();
            let err = p.n.dot(&g.n).clamp(-1.0, 1.0).acos().to_degrees();
            stats.normal_deg.0 += err;
            stats.normal_deg.1 += 1;
            stats.normal_errors.push(err);
            let c = stats.by_class.entry(class_of[&l.plane_id].clone()).or_default();
            c.2 += err;
            c.3 += 1;
            // Offset error relative to the distance at which the plane is seen.
            let distance = truth_depth[&l.plane_id] / truth_area[&l.plane_id] as f64;
            stats.offset_rel.0 += (p.d - g.d).abs() / distance;
            stats.offset_rel.1 += 1;
        }
    }
    stats
}

fn table_row(name: &str, s5: &Stats, s15: &Stats) -> String {
    format!(
        "| {name} | {:.3} | {:.3} | {:.3} | {:.2} % |",
        s5.dice_within(1, 5),
        s15.dice_within(6, 15),
        s5.normal(),
        100.0 * s5.offset()
    )
}

/// Keys every 30th frame, window ±15: every frame's planes come from one key frame up to 15 away.
fn reach_keys(keys: &[KeyFrameLabels]) -> Vec<KeyFrameLabels> {
    keys.iter().filter(|k| k.frame % 30 == 0).cloned().collect()
}

fn measure(dir: &Path, min_area: usize) -> Vec<(Method, Stats, Stats)> {
    let p = open(dir);
    let (keys, msgs) = (p.keys.clone(), p.label_notes.clone());
    assert!(msgs.is_empty(), "{msgs:?}");
    let mut out = Vec::new();
    for method in [Method::Claim, Method::Classic] {
        let base = PropagateSettings { method, ..p.settings.propagate.clone() };
        let max_depth = p.settings.fit.max_depth_m as f32;
        let r5 = run(&p, &keys, &base);
        let s5 = evaluate(dir, &r5, &keys, min_area, max_depth);
        let far = PropagateSettings { ahead: 15, behind: 15, ..base.clone() };
        let rk = reach_keys(&keys);
        let r15 = run(&p, &rk, &far);
        let s15 = evaluate(dir, &r15, &rk, min_area, max_depth);
        eprintln!("{method:?} ±5 by distance: {:?}", s5.dice);
        for (c, v) in &s5.by_class {
            eprintln!(
                "  {c}: DICE {:.3} over {}, normal error {:.2}° over {}",
                v.0 / v.1.max(1) as f64,
                v.1,
                v.2 / v.3.max(1) as f64,
                v.3
            );
        }
        let mut e = s5.normal_errors.clone();
        e.sort_by(f64::total_cmp);
        if !e.is_empty() {
            eprintln!(
                "  normal error median {:.2}°, 90th percentile {:.2}°, share above 5°: {:.3}",
                e[e.len() / 2],
                e[e.len() * 9 / 10],
                e.iter().filter(|&&x| x > 5.0).count() as f64 / e.len() as f64
            );
        }
        eprintln!("{method:?} ±15 by distance: {:?}", s15.dice);
        out.push((method, s5, s15));
    }
    eprintln!("| method | DICE ±5 | DICE 6-15 | normal error (°) | offset error |");
    eprintln!("|---|---|---|---|---|");
    for (m, s5, s15) in &out {
        eprintln!("{}", table_row(m.as_str(), s5, s15));
    }
    out
}

#[test]
#[ignore = "full-size measurement for the README (minutes); run with --ignored --nocapture"]
fn full_size_numbers() {
    let dir = tempfile::tempdir().unwrap();
    make_street(dir.path(), 100, 1280, 720, 1);
    measure(dir.path(), 1280 * 720 / 2500);
}

#[test]
fn small_street_meets_the_acceptance_numbers() {
    let dir = tempfile::tempdir().unwrap();
    // 41 frames: keys 0..=40 every 10th for ±5; keys 0 and 30 reach frames up to 15 away.
    make_street(dir.path(), 41, 640, 360, 3);
    let rows = measure(dir.path(), 640 * 360 / 2500);
    let (_, c5, c15) = &rows[0];
    let (_, k5, k15) = &rows[1];
    assert!(c5.dice_within(1, 5) >= 0.95, "claim DICE ±5 {}", c5.dice_within(1, 5));
    assert!(c15.dice_within(6, 15) >= 0.90, "claim DICE 6-15 {}", c15.dice_within(6, 15));
    assert!(c5.normal() <= 1.0, "claim normal error {}°", c5.normal());
    assert!(c5.offset() <= 0.01, "claim offset error {}", c5.offset());
    assert!(c5.dice_within(1, 5) > k5.dice_within(1, 5), "claim does not beat classic at ±5");
    assert!(c15.dice_within(6, 15) > k15.dice_within(6, 15), "claim does not beat classic at 6-15");
}
