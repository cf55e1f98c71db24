//! Pooling per-frame results into dataset numbers (metrics.md §4), and presenting them: a table,
//! JSON with every number and its definition, a per-frame CSV, and the breakdown by distance
//! from the key frame.
use super::depth::DepthErrors;
use super::frame::FrameEval;
use super::input::DepthSource;
use super::matching::Matching;
use super::recall::{depth_thresholds, normal_thresholds, offset_thresholds, planercnn_thresholds, AP_THRESHOLDS};
use super::segmentation::SegScores;
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// A frame that was not scored, and why.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Skip {
    pub stem: String,
    pub reason: String,
}

/// One dataset number.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Metric {
    /// `family.metric`, e.g. `dissertation.abs_rel`.
    pub name: String,
    pub definition: String,
    pub unit: &'static str,
    /// None when no image defines it.
    pub value: Option<f64>,
    /// Images that contributed; `undefined` evaluated images did not (no matched plane, no depth…).
    pub images: usize,
    pub undefined: usize,
}

/// A recall curve over thresholds.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Curve {
    pub name: String,
    pub definition: String,
    pub threshold_unit: &'static str,
    pub thresholds: Vec<f64>,
    pub values: Option<Vec<f64>>,
    pub images: usize,
    /// Ground-truth planes pooled (per-plane curves).
    pub planes: Option<usize>,
}

/// One row of the breakdown by |distance to the key frame|.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct KeyDistanceRow {
    pub key_distance: u64,
    pub frames: usize,
    pub dice: Option<f64>,
    pub orientation_error_rad: Option<f64>,
    pub offset_error_m: Option<f64>,
    pub abs_rel: Option<f64>,
}

/// Everything an evaluation found.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvalReport {
    pub matching: Matching,
    pub frames: Vec<FrameEval>,
    /// Frames present on both sides that could not be scored.
    pub skipped: Vec<Skip>,
    /// Ground-truth frames without a prediction, and predictions without ground truth.
    pub missing_prediction: Vec<String>,
    pub missing_ground_truth: Vec<String>,
}

fn mean_of(values: impl Iterator<Item = Option<f64>>) -> (Option<f64>, usize, usize) {
    let (mut sum, mut n, mut none) = (0.0, 0usize, 0usize);
    for v in values {
        match v {
            Some(x) => {
                sum += x;
                n += 1;
            }
            None => none += 1,
        }
    }
    ((n > 0).then(|| sum / n as f64), n, none)
}

fn mean_vec<'a>(values: impl Iterator<Item = Option<&'a Vec<f64>>>, len: usize) -> (Option<Vec<f64>>, usize) {
    let mut sum = vec![0.0; len];
    let mut n = 0usize;
    for v in values.flatten() {
        for (s, x) in sum.iter_mut().zip(v) {
            *s += x;
        }
        n += 1;
    }
    ((n > 0).then(|| sum.iter().map(|s| s / n as f64).collect()), n)
}

const SEG_TR: &str = "valid mask = union of GT plane masks (GT non-planar excluded); masks + one rest channel; VOI log terms dropped where min(joint, marginal product) <= 1e-8; SC weights = areas inside the mask; per-image mean (metrics.md 3.6, PlaneTR/PlaneRecTR evaluateMasks)";
/// Why PlaneRCNN's covering can exceed 1 (printed under the number when it does).
pub const PLANERCNN_SC_NOTE: &str = "planercnn.sc may exceed 1: PlaneRCNN weights each mask's best IoU by its \
     whole-image area but divides by the pixels inside the valid mask (GT depth > 1e-4), so masks reaching \
     where GT depth is missing push it above 1 (metrics.md 3.6); planerecover.sc and planetr.sc are at most 1";
const SEG_RCNN: &str = "valid mask = GT depth > 1e-4; masks + one rest channel; VOI log terms dropped where min(joint, marginal product) <= 1e-8; SC weights = whole-image mask areas; per-image mean (metrics.md 3.6, PlaneRCNN evaluateMasksTensor)";
const SEG_PR: &str = "all pixels, no valid mask, non-planar is one more segment; per-image mean (metrics.md 2, PlaneRecover eval_planes.m)";

impl EvalReport {
    pub fn from_results(
        matching: Matching,
        results: Vec<Result<FrameEval, Skip>>,
        missing_prediction: Vec<String>,
        missing_ground_truth: Vec<String>,
    ) -> EvalReport {
        let mut frames = Vec::new();
        let mut skipped = Vec::new();
        for r in results {
            match r {
                Ok(f) => frames.push(f),
                Err(s) => skipped.push(s),
            }
        }
        frames.sort_by(|a, b| a.stem.cmp(&b.stem));
        skipped.sort_by(|a, b| a.stem.cmp(&b.stem));
        EvalReport { matching, frames, skipped, missing_prediction, missing_ground_truth }
    }

    fn metric(
        &self,
        name: &str,
        unit: &'static str,
        definition: String,
        f: impl Fn(&FrameEval) -> Option<f64>,
    ) -> Metric {
        let (value, images, undefined) = mean_of(self.frames.iter().map(f));
        Metric { name: name.into(), definition, unit, value, images, undefined }
    }

    /// Every dataset number, in table order.
    pub fn metrics(&self) -> Vec<Metric> {
        let mut out = Vec::new();
        let mname = format!("matching = {}: {}", self.matching.name(), self.matching.describe());
        out.push(self.metric("dissertation.abs_rel", "ratio", format!("per matched pair mean |D_gt - D_j|/D_gt over the GT plane's pixels with D_gt > 0, D_j induced by predicted plane j (<= 0 -> 0.1 m); image = mean over matched pairs; dataset = per-image mean (metrics.md 1.5); {mname}"), |f| f.abs_rel));
        out.push(self.metric("dissertation.orientation_error_rad", "rad", format!("arccos(clip(n_gt . n_pred)) with both normals oriented alike (away from the camera); image = mean over matched pairs; dataset = per-image mean (metrics.md 1.6); {mname}"), |f| f.orientation_error_rad));
        out.push(self.metric(
            "dissertation.orientation_error_deg",
            "deg",
            "dissertation.orientation_error_rad in degrees".into(),
            |f| f.orientation_error_rad.map(f64::to_degrees),
        ));
        out.push(self.metric("dissertation.dice", "%", format!("DICE = 2TP/(2TP+FP+FN) per GT label present (non-planar paired with predicted non-planar; each GT plane with its match, 0 if unmatched); image = mean over GT labels; dataset = per-image mean, percent (metrics.md 1.2-1.4); {mname}"), |f| f.dice.map(|d| 100.0 * d)));
        out.push(self.metric("planeforge.offset_error_m", "m", format!("|d_gt - d_pred| over matched pairs, both planes facing the camera (camera-to-plane distance difference); image = mean over matched pairs; dataset = per-image mean (planeforge's, not in the dissertation); {mname}"), |f| f.offset_error_m));
        type SegGet = fn(&FrameEval) -> Option<SegScores>;
        let segs: [(&str, &str, SegGet); 3] = [
            ("planerecover", SEG_PR, |f| f.planerecover_seg),
            ("planetr", SEG_TR, |f| f.planetr_seg),
            ("planercnn", SEG_RCNN, |f| f.planercnn_seg),
        ];
        for (family, def, get) in segs {
            out.push(self.metric(
                &format!("{family}.ri"),
                "",
                format!("Rand index 1 - (sum a^2/2 + sum b^2/2 - sum n^2)/(N(N-1)/2); {def}"),
                |f| get(f).map(|s| s.ri),
            ));
            out.push(self.metric(
                &format!("{family}.voi"),
                "bits",
                format!("variation of information H(U)+H(V)-2MI, log2; {def}"),
                |f| get(f).map(|s| s.voi),
            ));
            out.push(self.metric(
                &format!("{family}.sc"),
                "",
                if family == "planercnn" {
                    format!("segmentation covering (symmetric, IoU-weighted); {def}; {PLANERCNN_SC_NOTE}")
                } else {
                    format!("segmentation covering (symmetric, IoU-weighted); {def}")
                },
                |f| get(f).map(|s| s.sc),
            ));
            if family == "planerecover" {
                out.push(self.metric(
                    "planerecover.gce",
                    "",
                    format!(
                        "global consistency error min(E1, E2) (computed by PlaneRecover, not printed there); {def}"
                    ),
                    |f| f.planerecover_gce,
                ));
            }
        }
        type DepthGet = fn(&FrameEval) -> Option<DepthErrors>;
        let pr: DepthGet = |f| f.planerecover_depth;
        let prdef = "pixels predicted planar with 0.1 < D_gt < 100 m; prediction = its plane's induced depth clipped to [0.1, 100]; pixel mean per image, images without such pixels dropped; dataset = per-image mean (metrics.md 2, test_SYNTHIA.py)";
        let rows: [(&str, &'static str, fn(&DepthErrors) -> f64); 7] = [
            ("abs_rel", "ratio", |e| e.abs_rel),
            ("sq_rel", "m", |e| e.sq_rel),
            ("rmse", "m", |e| e.rmse),
            ("rmse_log", "", |e| e.rmse_log),
            ("delta1", "fraction", |e| e.delta1),
            ("delta2", "fraction", |e| e.delta2),
            ("delta3", "fraction", |e| e.delta3),
        ];
        for (n, unit, get) in rows {
            out.push(self.metric(&format!("planerecover.depth.{n}"), unit, format!("{n}; {prdef}"), |f| {
                pr(f).as_ref().map(get)
            }));
        }
        let ev: DepthGet = |f| f.evaluate_depths;
        let evdef = "pixels with D_gt > 1e-4 that are predicted planar (no per-pixel depth exists for predicted non-planar pixels); logs and ratios floored at 1e-4; pixel mean per image; dataset = per-image mean (metrics.md 3.7, PlaneRCNN/PlaneTR evaluateDepths)";
        let rows: [(&str, &'static str, fn(&DepthErrors) -> f64); 8] = [
            ("rel", "ratio", |e| e.abs_rel),
            ("rel_sqr", "m", |e| e.sq_rel),
            ("log10", "", |e| e.log10),
            ("rmse", "m", |e| e.rmse),
            ("rmse_log", "", |e| e.rmse_log),
            ("delta1", "fraction", |e| e.delta1),
            ("delta2", "fraction", |e| e.delta2),
            ("delta3", "fraction", |e| e.delta3),
        ];
        for (n, unit, get) in rows {
            out.push(
                self.metric(&format!("evaluate_depths.{n}"), unit, format!("{n}; {evdef}"), |f| {
                    ev(f).as_ref().map(get)
                }),
            );
        }
        out.push(self.metric(
            "evaluate_depths.coverage",
            "fraction",
            "pixels scored by evaluate_depths / pixels with D_gt > 1e-4 (PlaneAE's recall)".into(),
            |f| f.evaluate_depths_coverage,
        ));
        out.push(self.metric("planerectr.best_match.normal_error_deg", "deg", "optimal assignment on the L1 distance of n/d vectors (masks ignored); mean angle over pairs; dataset = per-image mean (metrics.md 3.5, normal_error)".into(), |f| f.best_match_normal_deg));
        out.push(self.metric(
            "planerectr.best_match.offset_error_mm",
            "mm",
            "as normal_error_deg; mean |d_gt - d_pred| over pairs (metrics.md 3.5, offset_error)".into(),
            |f| f.best_match_offset_mm,
        ));
        // PlaneRecTR's reported points of the curves (index 2 and the last).
        let curves = self.curves();
        let point = |curve: &str, idx: usize, name: &str, note: &str| {
            let c = curves.iter().find(|c| c.name == curve);
            Metric {
                name: name.into(),
                definition: format!("{curve} at threshold index {idx}{note}"),
                unit: "fraction",
                value: c.and_then(|c| c.values.as_ref().map(|v| v[idx])),
                images: c.map_or(0, |c| c.images),
                undefined: self.frames.len() - c.map_or(0, |c| c.images),
            }
        };
        out.push(point("planetr.depth_recall.per_plane", 2, "planerectr.per_plane_depth_01", " (0.10 m)"));
        out.push(point("planetr.depth_recall.per_plane", 12, "planerectr.per_plane_depth_06", " (0.60 m)"));
        out.push(point("planetr.depth_recall.per_pixel", 2, "planerectr.per_pixel_depth_01", " (0.10 m)"));
        out.push(point("planetr.depth_recall.per_pixel", 12, "planerectr.per_pixel_depth_06", " (0.60 m)"));
        out.push(point("planetr.normal_recall.per_plane", 2, "planerectr.per_plane_normal_5deg", " (5 deg)"));
        out.push(point("planetr.normal_recall.per_plane", 12, "planerectr.per_plane_normal_30deg", " (30 deg)"));
        out.push(point("planetr.normal_recall.per_pixel", 2, "planerectr.per_pixel_normal_5deg", " (5 deg)"));
        out.push(point("planetr.normal_recall.per_pixel", 12, "planerectr.per_pixel_normal_30deg", " (30 deg)"));
        out.push(point(
            "planerectr.offset_recall.per_plane",
            2,
            "planerectr.per_plane_offset_50mm",
            " (50 mm; PlaneRecTR's key per_plane_offset_17)",
        ));
        out.push(point(
            "planerectr.offset_recall.per_plane",
            12,
            "planerectr.per_plane_offset_300mm",
            " (300 mm; PlaneRecTR's key per_plane_offset_100)",
        ));
        out.push(point(
            "planerectr.offset_recall.per_pixel",
            2,
            "planerectr.per_pixel_offset_50mm",
            " (50 mm; PlaneRecTR's key per_pixel_offset_17)",
        ));
        out.push(point(
            "planerectr.offset_recall.per_pixel",
            12,
            "planerectr.per_pixel_offset_300mm",
            " (300 mm; PlaneRecTR's key per_pixel_offset_100)",
        ));
        for (k, t) in AP_THRESHOLDS.iter().enumerate() {
            out.push(self.metric(&format!("planercnn.ap_{t:.1}m"), "fraction", format!("AP at depth threshold {t} m with IoU > 0.5, predictions ranked by label, VOC-style envelope; per-image mean (metrics.md 3.3)"), |f| f.recall.planercnn_ap.as_ref().map(|v| v[k])));
        }
        out
    }

    fn pooled(&self, get: impl Fn(&FrameEval) -> Option<&Vec<u32>>, len: usize) -> (Option<Vec<f64>>, usize, usize) {
        let mut hits = vec![0u64; len];
        let (mut planes, mut images) = (0usize, 0usize);
        for f in &self.frames {
            if let Some(h) = get(f) {
                for (s, x) in hits.iter_mut().zip(h) {
                    *s += *x as u64;
                }
                planes += f.recall.gt_planes;
                images += 1;
            }
        }
        ((planes > 0).then(|| hits.iter().map(|&h| h as f64 / planes as f64).collect()), images, planes)
    }

    /// Every recall curve.
    pub fn curves(&self) -> Vec<Curve> {
        let mut out = Vec::new();
        let dt = depth_thresholds();
        let nt = normal_thresholds();
        let ot = offset_thresholds();
        let rt = planercnn_thresholds();
        let plane_curve =
            |name: &str, def: &str, unit: &'static str, ts: &[f64], p: (Option<Vec<f64>>, usize, usize)| Curve {
                name: name.into(),
                definition: def.into(),
                threshold_unit: unit,
                thresholds: ts.to_vec(),
                values: p.0,
                images: p.1,
                planes: Some(p.2),
            };
        let pixel_curve = |name: &str, def: &str, unit: &'static str, ts: &[f64], p: (Option<Vec<f64>>, usize)| Curve {
            name: name.into(),
            definition: def.into(),
            threshold_unit: unit,
            thresholds: ts.to_vec(),
            values: p.0,
            images: p.1,
            planes: None,
        };
        let match_rule = "GT plane matched to the prediction with IoU > 0.5 (unique for disjoint masks)";
        out.push(plane_curve("planetr.depth_recall.per_plane", &format!("{match_rule}; hit if mean |D_gt - D_pred| over the intersection <= t; pooled over the dataset: sum hits / sum GT planes (metrics.md 3.1, PlaneAE/PlaneTR/PlaneRecTR)"), "m", &dt, self.pooled(|f| f.recall.depth_plane_hits.as_ref(), dt.len())));
        out.push(pixel_curve(
            "planetr.depth_recall.per_pixel",
            &format!(
                "{match_rule}; per image sum of hit intersections / GT planar pixels; per-image mean (metrics.md 3.1)"
            ),
            "m",
            &dt,
            mean_vec(self.frames.iter().map(|f| f.recall.depth_pixel.as_ref()), dt.len()),
        ));
        out.push(plane_curve(
            "planetr.normal_recall.per_plane",
            &format!("{match_rule}; hit if the angle between n/d directions < t (strict); pooled (metrics.md 3.4)"),
            "deg",
            &nt,
            self.pooled(|f| Some(&f.recall.normal_plane_hits), nt.len()),
        ));
        out.push(pixel_curve(
            "planetr.normal_recall.per_pixel",
            &format!("{match_rule}; sum of hit intersections / GT planar pixels; per-image mean (metrics.md 3.4)"),
            "deg",
            &nt,
            mean_vec(self.frames.iter().map(|f| f.recall.normal_pixel.as_ref()), nt.len()),
        ));
        out.push(plane_curve(
            "planerectr.offset_recall.per_plane",
            &format!("{match_rule}; hit if |1/|p_gt| - 1/|p_pred|| in mm < t (strict); pooled (metrics.md 3.5)"),
            "mm",
            &ot,
            self.pooled(|f| Some(&f.recall.offset_plane_hits), ot.len()),
        ));
        out.push(pixel_curve(
            "planerectr.offset_recall.per_pixel",
            &format!("{match_rule}; per image, per-image mean (metrics.md 3.5)"),
            "mm",
            &ot,
            mean_vec(self.frames.iter().map(|f| f.recall.offset_pixel.as_ref()), ot.len()),
        ));
        out.push(pixel_curve("planercnn.depth_recall.per_plane", "IoU > 0.5; |D_gt - D_pred| = 0 where D_gt < 1e-4 (still in the intersection), 1e6 when empty; hit if <= t; recall per image, per-image mean (metrics.md 3.3)", "m", &rt, mean_vec(self.frames.iter().map(|f| f.recall.planercnn_plane.as_ref()), rt.len())));
        out.push(pixel_curve(
            "planercnn.depth_recall.per_pixel",
            "as planercnn.depth_recall.per_plane, pixel recall per image, per-image mean (metrics.md 3.3)",
            "m",
            &rt,
            mean_vec(self.frames.iter().map(|f| f.recall.planercnn_pixel.as_ref()), rt.len()),
        ));
        out
    }

    /// Means of the dissertation's per-frame numbers grouped by |distance to the key frame|.
    pub fn by_key_distance(&self) -> Vec<KeyDistanceRow> {
        let mut groups: BTreeMap<u64, Vec<&FrameEval>> = BTreeMap::new();
        for f in &self.frames {
            if let Some(k) = f.key_distance {
                groups.entry(k.unsigned_abs()).or_default().push(f);
            }
        }
        groups
            .into_iter()
            .map(|(k, fs)| KeyDistanceRow {
                key_distance: k,
                frames: fs.len(),
                dice: mean_of(fs.iter().map(|f| f.dice)).0,
                orientation_error_rad: mean_of(fs.iter().map(|f| f.orientation_error_rad)).0,
                offset_error_m: mean_of(fs.iter().map(|f| f.offset_error_m)).0,
                abs_rel: mean_of(fs.iter().map(|f| f.abs_rel)).0,
            })
            .collect()
    }

    fn depth_sources(&self) -> String {
        let mut n = BTreeMap::new();
        for f in &self.frames {
            *n.entry(match f.depth_source {
                DepthSource::Map => "exact depth map",
                DepthSource::GtPlanes => "induced by GT planes",
                DepthSource::None => "none (no intrinsics)",
            })
            .or_insert(0usize) += 1;
        }
        n.iter().map(|(k, v)| format!("{k}: {v}")).collect::<Vec<_>>().join(", ")
    }

    /// Plain-text summary for the terminal.
    pub fn to_table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "frames: {} evaluated, {} skipped, {} without prediction, {} without ground truth",
            self.frames.len(),
            self.skipped.len(),
            self.missing_prediction.len(),
            self.missing_ground_truth.len()
        );
        let _ = writeln!(s, "matching: {} ({})", self.matching.name(), self.matching.describe());
        let _ = writeln!(s, "ground-truth depth: {}", self.depth_sources());
        for k in self.skipped.iter().take(10) {
            let _ = writeln!(s, "  skipped {}: {}", k.stem, k.reason);
        }
        if self.skipped.len() > 10 {
            let _ = writeln!(s, "  … {} more skipped (see --json)", self.skipped.len() - 10);
        }
        let _ = writeln!(s, "\n{:<42} {:>12} {:>6} {:>6}", "metric", "value", "images", "undef");
        for m in self.metrics() {
            let v = match (m.value, m.unit) {
                (None, _) => "-".to_string(),
                (Some(v), "%") => format!("{v:.2} %"),
                (Some(v), "") => format!("{v:.4}"),
                (Some(v), u) => format!("{v:.4} {u}"),
            };
            let _ = writeln!(s, "{:<42} {:>12} {:>6} {:>6}", m.name, v, m.images, m.undefined);
            if m.name == "planercnn.sc" && m.value.is_some_and(|v| v > 1.0) {
                let _ = writeln!(s, "  {PLANERCNN_SC_NOTE}");
            }
        }
        let _ = writeln!(s, "\nrecall curves (%)");
        for c in self.curves() {
            // Shortest form of each threshold (0.05, 7.5, 10), every column one wider than the
            // widest so that neighbours never run together.
            let ts: Vec<String> = c.thresholds.iter().map(|t| format!("{t}")).collect();
            let width = ts.iter().map(String::len).max().unwrap_or(0).max(5) + 1;
            let step = if c.thresholds.len() > 13 { 2 } else { 1 };
            let _ = writeln!(
                s,
                "{} (images {}{})",
                c.name,
                c.images,
                c.planes.map_or(String::new(), |p| format!(", planes {p}"))
            );
            let _ = writeln!(
                s,
                "  {:<5} {}",
                c.threshold_unit,
                ts.iter().step_by(step).map(|t| format!("{t:>width$}")).collect::<String>()
            );
            let vals = match &c.values {
                Some(v) => v.iter().step_by(step).map(|x| format!("{:>width$.1}", 100.0 * x)).collect::<String>(),
                None => format!("{:>width$}", "-"),
            };
            let _ = writeln!(s, "  {:<5} {vals}", "%");
        }
        s
    }

    /// DICE, orientation and offset error and ABS_REL vs |distance to the key frame|.
    pub fn key_distance_table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "{:>8} {:>6} {:>8} {:>10} {:>10} {:>9}",
            "|key d|", "frames", "DICE %", "orient deg", "offset m", "ABS_REL"
        );
        let f =
            |v: Option<f64>, scale: f64, prec: usize| v.map_or("-".to_string(), |x| format!("{:.*}", prec, x * scale));
        for r in self.by_key_distance() {
            let _ = writeln!(
                s,
                "{:>8} {:>6} {:>8} {:>10} {:>10} {:>9}",
                r.key_distance,
                r.frames,
                f(r.dice, 100.0, 2),
                f(r.orientation_error_rad, 180.0 / std::f64::consts::PI, 3),
                f(r.offset_error_m, 1.0, 4),
                f(r.abs_rel, 1.0, 4)
            );
        }
        s
    }

    /// Every number with its definition, the curves, the skips and the options used.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "matching": { "name": self.matching.name(), "definition": self.matching.describe() },
            "frames": {
                "evaluated": self.frames.len(),
                "skipped": self.skipped,
                "missing_prediction": self.missing_prediction,
                "missing_ground_truth": self.missing_ground_truth,
                "ground_truth_depth": self.depth_sources(),
            },
            "metrics": self.metrics(),
            "curves": self.curves(),
            "by_key_distance": self.by_key_distance(),
        })
    }

    /// One line per evaluated frame.
    pub fn per_frame_csv(&self) -> String {
        let mut s = String::from(
            "stem,width,height,key_distance,depth_source,gt_planes,pred_planes,matched,dice,abs_rel,orientation_error_rad,offset_error_m,\
             planerecover_ri,planerecover_voi,planerecover_sc,planetr_ri,planetr_voi,planetr_sc,planercnn_ri,planercnn_voi,planercnn_sc,\
             planerecover_abs_rel,planerecover_rmse,planerecover_delta1,evaluate_depths_rel,evaluate_depths_rmse,\
             depth_recall_per_pixel_0.10,depth_recall_per_pixel_0.60,normal_recall_per_pixel_5,normal_recall_per_pixel_30,\
             best_match_normal_deg,best_match_offset_mm\n",
        );
        let o = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x}"));
        for f in &self.frames {
            let seg = |x: Option<SegScores>| [o(x.map(|s| s.ri)), o(x.map(|s| s.voi)), o(x.map(|s| s.sc))].join(",");
            let at = |v: &Option<Vec<f64>>, k: usize| o(v.as_ref().map(|v| v[k]));
            let src = match f.depth_source {
                DepthSource::Map => "map",
                DepthSource::GtPlanes => "gt_planes",
                DepthSource::None => "none",
            };
            let _ = writeln!(
                s,
                "{},{},{},{},{src},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                f.stem,
                f.width,
                f.height,
                f.key_distance.map_or(String::new(), |k| k.to_string()),
                f.gt_planes,
                f.pred_planes,
                f.matched,
                o(f.dice),
                o(f.abs_rel),
                o(f.orientation_error_rad),
                o(f.offset_error_m),
                seg(f.planerecover_seg),
                seg(f.planetr_seg),
                seg(f.planercnn_seg),
                o(f.planerecover_depth.map(|e| e.abs_rel)),
                o(f.planerecover_depth.map(|e| e.rmse)),
                o(f.planerecover_depth.map(|e| e.delta1)),
                o(f.evaluate_depths.map(|e| e.abs_rel)),
                o(f.evaluate_depths.map(|e| e.rmse)),
                at(&f.recall.depth_pixel, 2),
                at(&f.recall.depth_pixel, 12),
                at(&f.recall.normal_pixel, 2),
                at(&f.recall.normal_pixel, 12),
                o(f.best_match_normal_deg),
                o(f.best_match_offset_mm),
            );
        }
        s
    }
}
