//! Propagation on a synthetic street measured against its exact ground truth, counting every plane
//! a person labelled.
//!
//! The counting rule (the same for every method and every table): in each frame within reach of a
//! key frame (a key frame answers with its own labels; any other frame takes the planes of every
//! key frame within `ahead`/`behind` of it), every plane id that such a key frame labels counts,
//! when its ground truth nearer than `max_depth_m` covers at least `min_area` pixels of the frame
//! (w·h/2500: the size below which the label tracer draws no polygon). A plane the run dropped,
//! or a frame it did not write, scores 0. "Kept only" is the same count restricted to the planes
//! the run kept (the plane map after fitting). A plane's key distance is the frame distance to the
//! nearest reaching key frame that labelled it. Pixels the method gives another plane count as
//! misses.
#![allow(dead_code)]
use planeforge_core::colmap::{DepthMap, Pose, Reconstruction};
use planeforge_core::labels::raster::labelled_planes;
use planeforge_core::project::{Overrides, Project};
use planeforge_core::propagate::{self, KeyFrameLabels, PropagateSettings};
use planeforge_core::records::GtPlanes;
use planeforge_core::sink::{FrameResult, Sink};
use planeforge_core::synth::{self, NoisePreset, SynthConfig};
use planeforge_core::Plane;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::Path;
use std::sync::Mutex;

pub struct Collect(pub Mutex<Vec<FrameResult>>);

impl Sink for Collect {
    fn accept(&self, r: &FrameResult) -> planeforge_core::Result<()> {
        self.0.lock().unwrap().push(r.clone());
        Ok(())
    }
}

pub fn make_street(dir: &Path, frames: usize, width: usize, height: usize, seed: u64, noise: NoisePreset) {
    let config = SynthConfig {
        seed,
        frames,
        width,
        height,
        noise,
        keyframe_every: 10,
        shadows: false,
        ..SynthConfig::default()
    };
    synth::generate(&config, dir, &mut |_| {}).expect("synthetic street");
}

/// What a run gave: its frames, the plane ids it kept (with aliases) and its messages.
pub struct RunOutput {
    pub results: Vec<FrameResult>,
    pub kept: BTreeSet<u32>,
    pub messages: Vec<String>,
}

/// Propagates `keys` of the project at `dir` with `settings`.
pub fn run(project: &Project, keys: &[KeyFrameLabels], settings: &PropagateSettings) -> RunOutput {
    let source = project.source().expect("metric scale");
    let sink = Collect(Mutex::new(Vec::new()));
    let report =
        propagate::propagate(&source, keys, &project.settings.fit, settings, None, &sink, &|_| {}).expect("propagate");
    let mut results = sink.0.into_inner().unwrap();
    results.sort_by_key(|r| r.frame_index);
    let kept =
        report.plane_map.planes.iter().flat_map(|p| std::iter::once(p.id).chain(p.aliases.iter().copied())).collect();
    RunOutput { results, kept, messages: report.messages.iter().map(|m| m.to_string()).collect() }
}

pub fn open(dir: &Path) -> Project {
    Project::open(dir, &Overrides::none()).expect("project")
}

/// Opens with `TABLE.KEY=VALUE` assignments.
pub fn open_with(dir: &Path, assignments: &[&str]) -> Project {
    let mut o = Overrides::none();
    for a in assignments {
        o.assign(a).expect("assignment");
    }
    Project::open(dir, &o).expect("project")
}

/// Sum and count.
#[derive(Default, Debug, Clone, Copy)]
pub struct Mean {
    pub sum: f64,
    pub n: usize,
}

impl Mean {
    pub fn add(&mut self, v: f64) {
        self.sum += v;
        self.n += 1;
    }
    pub fn merge(&mut self, o: &Mean) {
        self.sum += o.sum;
        self.n += o.n;
    }
    pub fn value(&self) -> f64 {
        if self.n == 0 {
            f64::NAN
        } else {
            self.sum / self.n as f64
        }
    }
}

/// One counted (plane, frame) pair.
#[derive(Clone, Debug)]
pub struct PlaneFrame {
    pub frame: usize,
    pub plane_id: u32,
    pub class: String,
    pub distance: usize,
    pub kept: bool,
    pub dice: f64,
}

/// One frame within reach.
#[derive(Clone, Debug)]
pub struct FrameEval {
    pub frame: usize,
    /// A key frame (answered by its own labels).
    pub key: bool,
    pub written: bool,
    pub review: bool,
    /// Pixels given a plane whose ground truth is another plane or none (within the depth limit).
    pub wrong: usize,
    pub pixels: usize,
    /// Smallest DICE of its counted planes (1 when none counts).
    pub min_dice: f64,
    pub counted: usize,
}

#[derive(Default, Debug, Clone)]
pub struct Stats {
    pub pairs: Vec<PlaneFrame>,
    pub frames: Vec<FrameEval>,
    pub normal_deg: Mean,
    pub offset_rel: Mean,
    pub normal_by_class: BTreeMap<String, Mean>,
    pub normal_errors: Vec<f64>,
}

impl Stats {
    /// Mean DICE over the pairs with key distance in `lo..=hi`; `kept_only` restricts to kept planes.
    pub fn dice(&self, lo: usize, hi: usize, kept_only: bool) -> f64 {
        self.mean(|p| p.distance >= lo && p.distance <= hi && (!kept_only || p.kept)).value()
    }
    pub fn mean(&self, keep: impl Fn(&PlaneFrame) -> bool) -> Mean {
        let mut m = Mean::default();
        for p in self.pairs.iter().filter(|p| keep(p)) {
            m.add(p.dice);
        }
        m
    }
    pub fn count(&self, lo: usize, hi: usize, kept_only: bool) -> usize {
        self.mean(|p| p.distance >= lo && p.distance <= hi && (!kept_only || p.kept)).n
    }
    pub fn classes(&self) -> BTreeSet<String> {
        self.pairs.iter().map(|p| p.class.clone()).collect()
    }
    pub fn normal(&self) -> f64 {
        self.normal_deg.value()
    }
    pub fn offset(&self) -> f64 {
        self.offset_rel.value()
    }
    /// Pixels given a wrong plane, over all pixels of the frames within reach.
    pub fn wrong_share(&self) -> f64 {
        let (w, n) = self.frames.iter().fold((0, 0), |(w, n), f| (w + f.wrong, n + f.pixels));
        w as f64 / n.max(1) as f64
    }
    /// Review flag against "some counted plane below `bar` DICE": (precision, recall, flagged,
    /// bad frames) over the written non-key frames.
    pub fn review_calibration(&self, bar: f64) -> (f64, f64, usize, usize) {
        let frames: Vec<&FrameEval> = self.frames.iter().filter(|f| f.written && f.counted > 0 && !f.key).collect();
        let flagged = frames.iter().filter(|f| f.review).count();
        let bad = frames.iter().filter(|f| f.min_dice < bar).count();
        let hit = frames.iter().filter(|f| f.review && f.min_dice < bar).count();
        (hit as f64 / flagged.max(1) as f64, hit as f64 / bad.max(1) as f64, flagged, bad)
    }
}

/// The key frames reaching frame `t` with their distances, as propagation schedules them: a key
/// frame (with labels) answers itself; other frames take every key frame within the window.
fn reaching(t: usize, keys: &[KeyFrameLabels], ahead: usize, behind: usize) -> Vec<(usize, usize)> {
    if let Some(k) = keys.iter().position(|k| k.frame == t) {
        return vec![(k, 0)];
    }
    keys.iter()
        .enumerate()
        .filter_map(|(i, k)| {
            let d = t as i64 - k.frame as i64;
            let ok = (d >= 0 && d as usize <= ahead) || (d < 0 && (-d) as usize <= behind);
            ok.then_some((i, d.unsigned_abs() as usize))
        })
        .collect()
}

/// Evaluates a run over every frame of the street within reach of `keys`.
pub fn evaluate(
    project: &Project,
    out: &RunOutput,
    keys: &[KeyFrameLabels],
    settings: &PropagateSettings,
    min_area: usize,
    max_depth: f32,
) -> Stats {
    let dir = project.dir();
    let gt: GtPlanes = planeforge_core::atomic::read_json(&dir.join("gt/planes.json")).expect("gt planes");
    let class_of: HashMap<u32, String> = gt.planes.iter().map(|p| (p.id, p.class.clone())).collect();
    let gt_planes: HashMap<u32, Plane> = gt
        .planes
        .iter()
        .map(|p| (p.id, Plane::new(nalgebra::Vector3::new(p.n[0], p.n[1], p.n[2]), p.d).unwrap()))
        .collect();
    let truth = Reconstruction::read(&dir.join("gt/sparse/0")).expect("gt poses");
    let poses: HashMap<&str, Pose> = truth.images.values().map(|i| (i.name.as_str(), i.cam_from_world)).collect();
    let labelled: Vec<BTreeSet<u32>> =
        keys.iter().map(|k| labelled_planes(&k.file).iter().map(|p| p.plane_id).collect()).collect();
    let by_frame: HashMap<usize, &FrameResult> = out.results.iter().map(|r| (r.frame_index, r)).collect();
    let mut stats = Stats::default();
    for (t, frame) in project.scene.frames.iter().enumerate() {
        let (name, pose) = (&frame.name, &poses[frame.name.as_str()]);
        let reach = reaching(t, keys, settings.ahead, settings.behind);
        if reach.is_empty() {
            continue;
        }
        // Plane id → nearest distance of a reaching key frame that labels it.
        let mut planes: BTreeMap<u32, usize> = BTreeMap::new();
        for &(k, d) in &reach {
            for &id in &labelled[k] {
                let e = planes.entry(id).or_insert(d);
                *e = (*e).min(d);
            }
        }
        let stem = &frame.stem;
        let seg = image::open(dir.join("gt/segmentation").join(format!("{stem}.png"))).expect("gt seg").into_luma16();
        let depth = DepthMap::read(&dir.join("gt/depth").join(format!("{name}.bin"))).expect("gt depth");
        let result = by_frame.get(&t).copied();
        let label_to_id: HashMap<u8, u32> =
            result.map(|r| r.planes.labels.iter().map(|l| (l.label as u8, l.plane_id)).collect()).unwrap_or_default();
        let (mut inter, mut pred, mut area, mut zsum): (
            HashMap<u32, usize>,
            HashMap<u32, usize>,
            HashMap<u32, usize>,
            HashMap<u32, f64>,
        ) = Default::default();
        let mut wrong = 0;
        let empty = Vec::new();
        let labels = result.map_or(&empty, |r| r.labels.as_raw());
        for (i, (g, z)) in seg.as_raw().iter().zip(&depth.0.data).enumerate() {
            let pid = labels.get(i).and_then(|p| label_to_id.get(p)).copied();
            let gid = (*g > 0 && *z <= max_depth).then(|| *g as u32 - 1);
            if let Some(a) = pid {
                *pred.entry(a).or_default() += 1;
                if gid != Some(a) && *z <= max_depth {
                    wrong += 1;
                }
            }
            if let Some(b) = gid {
                *area.entry(b).or_default() += 1;
                *zsum.entry(b).or_default() += *z as f64;
                if pid == Some(b) {
                    *inter.entry(b).or_default() += 1;
                }
            }
        }
        let mut fe = FrameEval {
            frame: t,
            key: reach.len() == 1 && reach[0].1 == 0,
            written: result.is_some(),
            review: result.is_some_and(|r| r.planes.quality.review),
            wrong,
            pixels: seg.as_raw().len(),
            min_dice: 1.0,
            counted: 0,
        };
        for (&id, &d) in &planes {
            let g = area.get(&id).copied().unwrap_or(0);
            if g < min_area {
                continue;
            }
            let p = pred.get(&id).copied().unwrap_or(0);
            let i = inter.get(&id).copied().unwrap_or(0);
            let dice = 2.0 * i as f64 / (p + g) as f64;
            fe.min_dice = fe.min_dice.min(dice);
            fe.counted += 1;
            stats.pairs.push(PlaneFrame {
                frame: t,
                plane_id: id,
                class: class_of.get(&id).cloned().unwrap_or_default(),
                distance: d,
                kept: out.kept.contains(&id),
                dice,
            });
        }
        stats.frames.push(fe);
        let Some(r) = result else { continue };
        for l in &r.planes.labels {
            let Some(gp) = gt_planes.get(&l.plane_id) else { continue };
            if area.get(&l.plane_id).copied().unwrap_or(0) < min_area {
                continue;
            }
            let g = gp.to_cam(pose).facing_origin();
            let n = nalgebra::Vector3::new(l.n_cam[0], l.n_cam[1], l.n_cam[2]);
            let p = Plane::new(n, l.d_cam).unwrap().facing_origin();
            let err = p.n.dot(&g.n).clamp(-1.0, 1.0).acos().to_degrees();
            stats.normal_deg.add(err);
            stats.normal_errors.push(err);
            stats.normal_by_class.entry(class_of[&l.plane_id].clone()).or_default().add(err);
            let distance = zsum[&l.plane_id] / area[&l.plane_id] as f64;
            stats.offset_rel.add((p.d - g.d).abs() / distance);
        }
    }
    stats
}

/// Distance bins of the tables.
pub const BINS: [(usize, usize, &str); 5] =
    [(0, 0, "key frames"), (1, 5, "1-5"), (6, 10, "6-10"), (11, 15, "11-15"), (1, 15, "1-15")];

/// Markdown tables: DICE by key distance and by class, all labelled and kept only.
pub fn tables(name: &str, s: &Stats, bins: &[(usize, usize, &str)]) -> String {
    let mut t = String::new();
    t += &format!("{name}: DICE by key distance (all labelled / kept only, pairs)\n");
    t += "| key distance | all labelled | kept only | plane-frames (all / kept) |\n|---|---|---|---|\n";
    for &(lo, hi, label) in bins {
        if s.count(lo, hi, false) == 0 {
            continue;
        }
        t += &format!(
            "| {label} | {:.3} | {:.3} | {} / {} |\n",
            s.dice(lo, hi, false),
            s.dice(lo, hi, true),
            s.count(lo, hi, false),
            s.count(lo, hi, true)
        );
    }
    t += &format!("{name}: DICE by class, non-key frames (all labelled / kept only)\n");
    t += "| class | all labelled | kept only | plane-frames (all / kept) | normal error (°) |\n|---|---|---|---|---|\n";
    for c in s.classes() {
        let all = s.mean(|p| p.distance > 0 && p.class == c);
        let kept = s.mean(|p| p.distance > 0 && p.class == c && p.kept);
        if all.n == 0 {
            continue;
        }
        t += &format!(
            "| {c} | {:.3} | {:.3} | {} / {} | {:.2} |\n",
            all.value(),
            kept.value(),
            all.n,
            kept.n,
            s.normal_by_class.get(&c).map_or(f64::NAN, |m| m.value())
        );
    }
    t += &format!(
        "normal error {:.3}° over {} plane-frames, offset error {:.2} %\n",
        s.normal(),
        s.normal_deg.n,
        100.0 * s.offset()
    );
    t
}
