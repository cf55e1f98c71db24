//! The propagation driver: plane map from the key frames, refinement, one pass over the target
//! frames (rayon; each frame's maps are loaded, used and dropped), results into a sink.
use super::claim::{self, Candidate};
use super::classic::{self, KeyRegion};
use super::key_answer;
use super::keys::KeyFrameLabels;
use super::moments::Moments;
use super::plane_map::{self, angle_deg, KeyEntry, PlaneMap};
use super::quality::{frame_result, Answer, Provenance};
use super::rays::{RayCache, Rays};
use super::source::{FrameMaps, FrameSource};
use super::{Method, PropagateSettings};
use crate::error::Result;
use crate::fit::FitSettings;
use crate::labels::raster::rasterise;
use crate::plane::Plane;
use crate::sink::{FrameOutcome, FrameResult, RunOutcome, Sink};
use rayon::prelude::*;
use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};

/// A problem with one frame (or the whole run) that did not stop the rest.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameMessage {
    pub frame: Option<usize>,
    /// Image name of the frame, empty for general messages.
    pub name: String,
    pub message: String,
}

impl FrameMessage {
    pub fn for_frame(frame: usize, name: &str, message: impl Into<String>) -> FrameMessage {
        FrameMessage { frame: Some(frame), name: name.to_string(), message: message.into() }
    }
    pub fn general(message: impl Into<String>) -> FrameMessage {
        FrameMessage { frame: None, name: String::new(), message: message.into() }
    }
}

impl std::fmt::Display for FrameMessage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.name.is_empty() {
            f.write_str(&self.message)
        } else {
            write!(f, "{}: {}", self.name, self.message)
        }
    }
}

/// What a run did.
#[derive(Debug, Default)]
pub struct Report {
    /// Frames that were asked for and are within reach of a key frame.
    pub frames_scheduled: usize,
    pub frames_written: usize,
    /// Frames asked for that no key frame reaches.
    pub frames_out_of_reach: usize,
    pub frames_for_review: usize,
    pub key_frames: usize,
    pub planes: usize,
    pub messages: Vec<FrameMessage>,
    /// The world planes after refinement.
    pub plane_map: PlaneMap,
}

/// Progress notifications.
#[derive(Clone, Copy, Debug)]
pub enum Progress {
    /// A stage starts with this many steps.
    Stage { name: &'static str, total: usize },
    /// One step of the current stage is done.
    Step,
}

/// One target frame's plan: which planes are offered and where they come from.
#[derive(Clone, Debug)]
pub struct TargetPlan {
    pub frame: usize,
    /// The frame is a key frame answered by its own labels.
    pub is_key: bool,
    /// (plane index, key distance), nearest key first.
    pub planes: Vec<(usize, usize)>,
    /// Reaching key frames, nearest first.
    pub keys: Vec<usize>,
    pub key_distance: i64,
}

/// The frames each key frame reaches. A target takes the union of the planes of every key frame
/// reaching it, each plane with the distance of its nearest key frame; a key frame answers itself.
pub fn schedule(
    map: &PlaneMap,
    n_frames: usize,
    settings: &PropagateSettings,
    targets: Option<&[usize]>,
) -> (Vec<TargetPlan>, usize) {
    let wanted: BTreeSet<usize> = match targets {
        Some(t) => t.iter().copied().filter(|&i| i < n_frames).collect(),
        None => (0..n_frames).collect(),
    };
    let mut plans = Vec::new();
    let mut out_of_reach = 0;
    for &t in &wanted {
        if let Some(k) = map.key(t) {
            if k.planes.iter().any(|p| p.1.is_some()) {
                let planes = map.planes_of_key(t).into_iter().map(|p| (p, 0)).collect();
                plans.push(TargetPlan { frame: t, is_key: true, planes, keys: vec![t], key_distance: 0 });
                continue;
            }
        }
        let mut reaching: Vec<(usize, i64, usize)> = map
            .keys
            .iter()
            .filter(|k| k.planes.iter().any(|p| p.1.is_some()))
            .filter_map(|k| {
                let d = t as i64 - k.frame as i64;
                let ok = (d >= 0 && d as usize <= settings.ahead) || (d < 0 && (-d) as usize <= settings.behind);
                // Sort key: distance, then the key frame before the target first.
                ok.then_some((d.unsigned_abs() as usize, d, k.frame))
            })
            .collect();
        if reaching.is_empty() {
            out_of_reach += 1;
            continue;
        }
        reaching.sort_by_key(|&(a, d, _)| (a, -d));
        let mut planes: BTreeMap<usize, usize> = BTreeMap::new();
        for &(dist, _, k) in &reaching {
            for p in map.planes_of_key(k) {
                planes.entry(p).or_insert(dist);
            }
        }
        let mut planes: Vec<(usize, usize)> = planes.into_iter().collect();
        planes.sort_by_key(|&(p, d)| (d, map.planes[p].id));
        plans.push(TargetPlan {
            frame: t,
            is_key: false,
            planes,
            keys: reaching.iter().map(|r| r.2).collect(),
            key_distance: reaching[0].1,
        });
    }
    (plans, out_of_reach)
}

/// Loads a frame's maps and estimates normals when the workspace has none.
fn load_maps(
    source: &dyn FrameSource,
    frame: usize,
    second: bool,
    settings: &PropagateSettings,
) -> Result<Option<FrameMaps>> {
    super::source::load_frame(source, frame, second, settings.normals_from_depth)
}

/// Fits the key frames, refines, and writes every scheduled frame into `sink`, then tells the sink
/// what became of every frame asked for ([`Sink::finish`]). The first frame the sink cannot store
/// stops the run (frames not yet started are not computed), and the run then fails with an error
/// naming the frames not written and the cause; frames whose input is unusable (no depth map, a bad
/// map) are skipped with a message and do not fail the run.
pub fn propagate(
    source: &dyn FrameSource,
    keys: &[KeyFrameLabels],
    fit: &FitSettings,
    settings: &PropagateSettings,
    targets: Option<&[usize]>,
    sink: &dyn Sink,
    progress: &(dyn Fn(Progress) + Sync),
) -> Result<Report> {
    fit.validate()?;
    settings.validate()?;
    let rays = RayCache::default();
    progress(Progress::Stage { name: "key frames", total: keys.len() });
    let (mut map, mut messages) = plane_map::build(source, keys, fit, settings, &rays);
    let n_frames = source.frames().len();
    let (plans, out_of_reach) = schedule(&map, n_frames, settings, targets);
    let messages_mx = Mutex::new(Vec::new());
    let note = |m: FrameMessage| {
        if let Ok(mut v) = messages_mx.lock() {
            v.push(m);
        }
    };
    if settings.refine && settings.method == Method::Claim && !map.planes.is_empty() {
        progress(Progress::Stage { name: "refine", total: plans.len() });
        refine(source, &mut map, &plans, settings, fit.max_depth_m, &rays, &note, progress);
    }
    progress(Progress::Stage { name: "frames", total: plans.len() });
    let written = std::sync::atomic::AtomicUsize::new(0);
    let review = std::sync::atomic::AtomicUsize::new(0);
    // Set by the first write that fails: the frames after it are not computed.
    let stopped: Mutex<Option<String>> = Mutex::new(None);
    let outcomes: Mutex<BTreeMap<usize, FrameOutcome>> = Mutex::new(BTreeMap::new());
    let record = |frame: usize, o: FrameOutcome| {
        if let Ok(mut m) = outcomes.lock() {
            m.insert(frame, o);
        }
    };
    let stop_reason = || stopped.lock().ok().and_then(|s| s.clone());
    let finish = |res: Result<Option<FrameResult>>, plan: &TargetPlan| {
        let name = &source.frames()[plan.frame].name;
        match res {
            Ok(Some(result)) => match sink.accept(&result) {
                Ok(()) => {
                    if result.planes.quality.review {
                        review.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    }
                    written.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    record(plan.frame, FrameOutcome::Written);
                }
                Err(e) => {
                    if let Ok(mut s) = stopped.lock() {
                        s.get_or_insert_with(|| e.to_string());
                    }
                    record(plan.frame, FrameOutcome::NotWritten(e.to_string()));
                }
            },
            Ok(None) => {
                note(FrameMessage::for_frame(plan.frame, name, "no depth map; frame skipped"));
                record(plan.frame, FrameOutcome::Skipped("no depth map".into()));
            }
            Err(e) => {
                note(FrameMessage::for_frame(plan.frame, name, format!("{e}; frame skipped")));
                record(plan.frame, FrameOutcome::Skipped(e.to_string()));
            }
        }
        progress(Progress::Step);
    };
    // A frame not started because an earlier write failed.
    let cancelled = |plan: &TargetPlan| -> bool {
        match stop_reason() {
            Some(why) => {
                record(plan.frame, FrameOutcome::NotWritten(format!("not attempted after a write failed: {why}")));
                progress(Progress::Step);
                true
            }
            None => false,
        }
    };
    match settings.method {
        Method::Claim => {
            plans.par_iter().for_each(|plan| {
                if cancelled(plan) {
                    return;
                }
                let res = if plan.is_key {
                    key_frame_answer(source, &map, plan, fit, settings, &rays)
                } else {
                    claim_answer(source, &map, plan, fit, settings, &rays, &note)
                };
                finish(res, plan);
            });
        }
        Method::Classic => {
            let cache = KeyCache::default();
            let chunk = (rayon::current_num_threads() * 2).max(8);
            for group in plans.chunks(chunk) {
                if stop_reason().is_some() {
                    group.iter().for_each(|plan| {
                        cancelled(plan);
                    });
                    continue;
                }
                let needed: BTreeSet<usize> =
                    group.iter().filter(|p| !p.is_key).flat_map(|p| p.keys.iter().copied()).collect();
                cache.keep_only(&needed);
                let missing: Vec<usize> = needed.iter().copied().filter(|k| !cache.has(*k)).collect();
                let loaded: Vec<(usize, Result<Option<Arc<KeyRegions>>>)> =
                    missing.par_iter().map(|&k| (k, load_key_regions(source, &map, k, fit, settings, &rays))).collect();
                for (k, r) in loaded {
                    match r {
                        Ok(Some(data)) => cache.insert(k, data),
                        Ok(None) => {}
                        Err(e) => {
                            note(FrameMessage::for_frame(k, &source.frames()[k].name, format!("key frame maps: {e}")))
                        }
                    }
                }
                group.par_iter().for_each(|plan| {
                    if cancelled(plan) {
                        return;
                    }
                    let res = if plan.is_key {
                        key_frame_answer(source, &map, plan, fit, settings, &rays)
                    } else {
                        classic_answer(source, &map, plan, fit, settings, &rays, &cache)
                    };
                    finish(res, plan);
                });
            }
        }
    }
    messages.extend(messages_mx.into_inner().unwrap_or_default());
    messages.sort_by_key(|m| m.frame.map_or(0, |f| f + 1));
    let mut by_frame = outcomes.into_inner().unwrap_or_default();
    let wanted: Vec<usize> = match targets {
        Some(t) => t.iter().copied().filter(|&i| i < n_frames).collect::<BTreeSet<_>>().into_iter().collect(),
        None => (0..n_frames).collect(),
    };
    let outcome = RunOutcome {
        frames: wanted
            .iter()
            .map(|&i| {
                let o = by_frame.remove(&i).unwrap_or(FrameOutcome::OutOfReach);
                (i, source.frames()[i].stem.clone(), o)
            })
            .collect(),
        partial: targets.is_some(),
    };
    let not_written = outcome.not_written();
    if !not_written.is_empty() {
        let finished = sink.finish(&outcome);
        let cause = stop_reason().unwrap_or_else(|| not_written[0].1.to_string());
        let shown: Vec<&str> = not_written.iter().take(12).map(|f| f.0).collect();
        let more = if not_written.len() > shown.len() {
            format!(" and {} more", not_written.len() - 12)
        } else {
            String::new()
        };
        let kept = match finished {
            Ok(()) => "the previous output is left as it was".to_string(),
            Err(e) => format!("and the partial output could not be discarded: {e}"),
        };
        return Err(crate::Error::Invalid(format!(
            "{} of {} frame(s) could not be written ({}{more}): {cause}; {kept}",
            not_written.len(),
            plans.len(),
            shown.join(", ")
        )));
    }
    sink.finish(&outcome)?;
    Ok(Report {
        frames_scheduled: plans.len(),
        frames_written: written.into_inner(),
        frames_out_of_reach: out_of_reach,
        frames_for_review: review.into_inner(),
        key_frames: map.keys.len(),
        planes: map.planes.len(),
        messages,
        plane_map: map,
    })
}

fn candidates<'a>(map: &'a PlaneMap, plan: &TargetPlan, poses: &[planeforge_colmap::Pose]) -> Vec<Candidate<'a>> {
    claim::candidates(map, &plan.planes, poses)
}

/// Re-estimates every plane from the pixels it claims in all scheduled frames.
fn refine(
    source: &dyn FrameSource,
    map: &mut PlaneMap,
    plans: &[TargetPlan],
    settings: &PropagateSettings,
    max_depth: f64,
    rays: &RayCache,
    note: &(dyn Fn(FrameMessage) + Sync),
    progress: &(dyn Fn(Progress) + Sync),
) {
    let n = map.planes.len();
    let origins: Vec<_> = map.planes.iter().map(|p| p.origin).collect();
    let map_ref = &*map;
    let poses: Vec<_> = source.frames().iter().map(|f| f.cam_from_world).collect();
    // Per-frame moments in parallel, summed in frame order so that the result does not depend on
    // how the work was split (same inputs, same bytes out).
    let per_frame: Vec<Vec<(usize, Moments)>> = plans
        .par_iter()
        .map(|plan| {
            let info = &source.frames()[plan.frame];
            let cands = candidates(map_ref, plan, &poses);
            let mut out = Vec::new();
            match load_maps(source, plan.frame, false, settings) {
                Ok(Some(maps)) => match rays.get(&maps.camera) {
                    Ok(r) => {
                        let mut local: Vec<Moments> = cands.iter().map(|c| Moments::new(origins[c.index])).collect();
                        if let Err(e) = claim::accumulate(
                            &maps,
                            &r,
                            &info.cam_from_world,
                            &cands,
                            settings,
                            max_depth,
                            settings.refine_stride,
                            &mut local,
                        ) {
                            note(FrameMessage::for_frame(plan.frame, &info.name, format!("refinement: {e}")));
                        }
                        out = cands.iter().map(|c| c.index).zip(local).collect();
                    }
                    Err(e) => note(FrameMessage::for_frame(plan.frame, &info.name, format!("refinement: {e}"))),
                },
                Ok(None) => {}
                Err(e) => note(FrameMessage::for_frame(plan.frame, &info.name, format!("refinement: {e}"))),
            }
            progress(Progress::Step);
            out
        })
        .collect();
    let mut total: Vec<Moments> = origins.iter().map(|o| Moments::new(*o)).collect();
    for frame in &per_frame {
        for (i, m) in frame {
            total[*i].merge(m);
        }
    }
    for (i, m) in total.into_iter().enumerate().take(n) {
        let rec = &mut map.planes[i];
        if m.count < 100 {
            continue;
        }
        let Some(p) = m.plane() else { continue };
        let p = if p.n.dot(&rec.plane.n) < 0.0 { Plane { n: -p.n, d: -p.d } } else { p };
        let change = angle_deg(&p, &rec.plane);
        if change > 5.0 {
            note(FrameMessage::general(format!(
                "plane {} ({}): refinement over all frames would turn it by {change:.1}°; kept the key-frame fit",
                rec.id, rec.class
            )));
            continue;
        }
        rec.plane = p;
    }
    let poses: Vec<_> = source.frames().iter().map(|f| f.cam_from_world).collect();
    plane_map::relift(map, &poses, max_depth);
}

fn provenance(source: &dyn FrameSource, plan: &TargetPlan) -> Provenance {
    Provenance {
        key_stems: plan.keys.iter().map(|&k| source.frames()[k].stem.clone()).collect(),
        key_distance: plan.key_distance,
    }
}

fn claim_answer(
    source: &dyn FrameSource,
    map: &PlaneMap,
    plan: &TargetPlan,
    fit: &FitSettings,
    settings: &PropagateSettings,
    rays: &RayCache,
    note: &(dyn Fn(FrameMessage) + Sync),
) -> Result<Option<FrameResult>> {
    let info = &source.frames()[plan.frame];
    let Some(maps) = load_maps(source, plan.frame, false, settings)? else { return Ok(None) };
    let r = rays.get(&maps.camera)?;
    let poses: Vec<_> = source.frames().iter().map(|f| f.cam_from_world).collect();
    let mut cands = candidates(map, plan, &poses);
    if cands.len() > 255 {
        note(FrameMessage::for_frame(
            plan.frame,
            &info.name,
            format!("{} planes are in reach; only the 255 from the nearest key frames are used", cands.len()),
        ));
        cands.truncate(255);
    }
    // The image judges pixels without depth; without it they are judged by depth alone.
    let image = if settings.fill_colour_max > 0.0 {
        source.image(plan.frame).unwrap_or_else(|e| {
            note(FrameMessage::for_frame(plan.frame, &info.name, format!("{e}; holes judged by depth alone")));
            None
        })
    } else {
        None
    };
    let claims =
        claim::claim_frame(&maps, &r, &info.cam_from_world, &cands, settings, fit.max_depth_m, image.as_ref())?;
    let answers = claims.answers(&cands);
    Ok(Some(frame_result(plan.frame, info, &maps, &r, &claims.labels, &answers, provenance(source, plan), settings)))
}

/// A key frame answers with its own labels (see [`key_answer`]).
fn key_frame_answer(
    source: &dyn FrameSource,
    map: &PlaneMap,
    plan: &TargetPlan,
    fit: &FitSettings,
    settings: &PropagateSettings,
    rays: &RayCache,
) -> Result<Option<FrameResult>> {
    let info = &source.frames()[plan.frame];
    let Some(key) = map.key(plan.frame) else { return Ok(None) };
    let Some(maps) = load_maps(source, plan.frame, false, settings)? else { return Ok(None) };
    let r = rays.get(&maps.camera)?;
    let (w, h) = (maps.width(), maps.height());
    let mut answers: Vec<Answer> = Vec::new();
    let mut slot: BTreeMap<usize, usize> = BTreeMap::new();
    let mut masks = Vec::new();
    for (lp, idx) in &key.planes {
        let Some(idx) = *idx else { continue };
        let rec = &map.planes[idx];
        let plane_cam = rec.plane.to_cam(&info.cam_from_world).facing_origin();
        let k = *slot.entry(idx).or_insert_with(|| {
            answers.push(Answer {
                plane_id: rec.id,
                class: rec.class.clone(),
                plane_cam,
                plane_world: rec.plane,
                coverage: None,
                fit_source: rec.fit_note.clone(),
                filled: 0,
                filled_by_image: 0,
                seen_through: 0,
            });
            answers.len() - 1
        });
        masks.push((rasterise(lp, key.image_width, key.image_height, w, h), plane_cam, k));
    }
    let regions: Vec<key_answer::KeyRegion<'_>> = masks
        .iter()
        .map(|(mask, plane_cam, k)| key_answer::KeyRegion { mask, plane_cam: *plane_cam, answer: *k })
        .collect();
    let (labels, changes) = key_answer::answer(&regions, &maps, &r, settings, fit.max_depth_m);
    let mut result = frame_result(plan.frame, info, &maps, &r, &labels, &answers, provenance(source, plan), settings);
    result.planes.quality.key_changes = Some(changes);
    Ok(Some(result))
}

/// A key frame's regions for the classic method.
struct KeyRegions {
    regions: Vec<KeyRegion>,
}

#[derive(Default)]
struct KeyCache {
    map: Mutex<BTreeMap<usize, Arc<KeyRegions>>>,
}

impl KeyCache {
    fn has(&self, k: usize) -> bool {
        self.map.lock().map(|m| m.contains_key(&k)).unwrap_or(false)
    }
    fn get(&self, k: usize) -> Option<Arc<KeyRegions>> {
        self.map.lock().ok().and_then(|m| m.get(&k).cloned())
    }
    fn insert(&self, k: usize, v: Arc<KeyRegions>) {
        if let Ok(mut m) = self.map.lock() {
            m.insert(k, v);
        }
    }
    fn keep_only(&self, keys: &BTreeSet<usize>) {
        if let Ok(mut m) = self.map.lock() {
            m.retain(|k, _| keys.contains(k));
        }
    }
}

fn load_key_regions(
    source: &dyn FrameSource,
    map: &PlaneMap,
    frame: usize,
    fit: &FitSettings,
    settings: &PropagateSettings,
    rays: &RayCache,
) -> Result<Option<Arc<KeyRegions>>> {
    let Some(key) = map.key(frame) else { return Ok(None) };
    let Some(maps) = load_maps(source, frame, false, settings)? else { return Ok(None) };
    let r = rays.get(&maps.camera)?;
    let regions = key_regions(key, &maps, &r, fit);
    Ok(Some(Arc::new(KeyRegions { regions })))
}

fn key_regions(key: &KeyEntry, maps: &FrameMaps, rays: &Rays, fit: &FitSettings) -> Vec<KeyRegion> {
    let (w, h) = (maps.width(), maps.height());
    let mut out: Vec<KeyRegion> = Vec::new();
    for (lp, idx) in &key.planes {
        let Some(idx) = *idx else { continue };
        let mask = rasterise(lp, key.image_width, key.image_height, w, h);
        let region = classic::key_region(idx, &mask, maps, rays, fit.max_depth_m);
        match out.iter_mut().find(|r| r.index == idx) {
            Some(r) => r.points.extend(region.points),
            None => out.push(region),
        }
    }
    out
}

fn classic_answer(
    source: &dyn FrameSource,
    map: &PlaneMap,
    plan: &TargetPlan,
    fit: &FitSettings,
    settings: &PropagateSettings,
    rays: &RayCache,
    cache: &KeyCache,
) -> Result<Option<FrameResult>> {
    let info = &source.frames()[plan.frame];
    let Some(maps) = load_maps(source, plan.frame, true, settings)? else { return Ok(None) };
    let r = rays.get(&maps.camera)?;
    let mut planes: Vec<classic::ClassicPlane> = Vec::new();
    // Keys come nearest first: a plane already propagated from a nearer key frame is not redone.
    for &k in &plan.keys {
        let Some(data) = cache.get(k) else { continue };
        let key_pose = source.frames()[k].cam_from_world;
        for region in &data.regions {
            if planes.iter().any(|p| p.index == region.index) {
                continue;
            }
            if let Some(p) =
                classic::propagate_region(region, &key_pose, &maps, &r, &info.cam_from_world, fit, settings)
            {
                planes.push(p);
            }
        }
    }
    let labels = classic::combine(&planes, &maps, &r);
    let world_from_cam = info.cam_from_world;
    let answers: Vec<Answer> = planes
        .iter()
        .map(|p| {
            let rec = &map.planes[p.index];
            Answer {
                plane_id: rec.id,
                class: rec.class.clone(),
                plane_cam: p.plane_cam,
                plane_world: p.plane_cam.to_world(&world_from_cam),
                coverage: (p.moved > 0).then(|| (p.mask.count() as f64 / p.moved as f64).min(1.0)),
                fit_source: rec.fit_note.clone(),
                filled: 0,
                filled_by_image: 0,
                seen_through: 0,
            }
        })
        .collect();
    Ok(Some(frame_result(plan.frame, info, &maps, &r, &labels, &answers, provenance(source, plan), settings)))
}
