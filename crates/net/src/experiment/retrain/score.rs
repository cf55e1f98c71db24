//! Scoring a trained network on street B's held-out frames: the dissertation's metrics, the
//! partition metrics, and how many of its plane slots the network uses.
use super::truth::{GtFrame, MIN_GT_AREA};
use crate::data::{image_input, Export};
use crate::error::Result;
use crate::model::NUM_PLANES;
use crate::predict::{predict, PredictionWriter};
use crate::run::open_trained;
use burn::tensor::Device;
use planeforge_core::atomic::write_json;
use planeforge_core::eval::{evaluate_frames, EvalOptions, FrameInput, LabelMap, Matching};
use planeforge_core::project::OutDir;
use planeforge_core::Plane;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;

/// One row of the table.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    pub model: String,
    pub abs_rel: Option<f64>,
    pub orientation_error_rad: Option<f64>,
    pub dice_percent: Option<f64>,
    pub ri: Option<f64>,
    pub voi: Option<f64>,
    pub sc: Option<f64>,
    /// Test frames scored (every held-out frame; none is left out).
    pub frames: usize,
    /// Plane slots used per frame, averaged over the frames (see [`PlaneUse`]).
    pub planes_used: f64,
    pub plane_use: PlaneUse,
}

/// How a network spreads its planar pixels over its plane slots on the test frames. A slot is
/// used on a frame when it takes at least [`MIN_GT_AREA`] of the frame's pixels, the rule that
/// keeps a ground-truth plane.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PlaneUse {
    /// Per slot, its share of all predicted planar pixels over the test frames.
    pub share: [f64; NUM_PLANES],
    /// Per slot, the fraction of test frames on which it is used.
    pub used_on: [f64; NUM_PLANES],
    /// Slots used per frame, averaged.
    pub mean_used: f64,
}

impl PlaneUse {
    fn of(frames: &[Vec<u8>], pixels: usize) -> PlaneUse {
        let mut total = [0u64; NUM_PLANES];
        let mut used_on = [0usize; NUM_PLANES];
        let mut used = 0usize;
        let min = (MIN_GT_AREA * pixels as f64).ceil() as u64;
        for labels in frames {
            let mut count = [0u64; NUM_PLANES];
            for &l in labels {
                if (1..=NUM_PLANES as u8).contains(&l) {
                    count[l as usize - 1] += 1;
                }
            }
            for k in 0..NUM_PLANES {
                total[k] += count[k];
                if count[k] >= min {
                    used_on[k] += 1;
                    used += 1;
                }
            }
        }
        let all: u64 = total.iter().sum();
        let n = frames.len().max(1) as f64;
        PlaneUse {
            share: total.map(|t| if all > 0 { t as f64 / all as f64 } else { 0.0 }),
            used_on: used_on.map(|u| u as f64 / n),
            mean_used: used as f64 / n,
        }
    }
}

/// Predicts every test frame with the run's network, writes the predictions (and the
/// evaluation report `eval.json`) under `pred_out`, and scores them.
pub fn evaluate_run(
    name: &str,
    run: &Path,
    test: &Export,
    gt: &BTreeMap<String, GtFrame>,
    pred_out: &OutDir,
    device: &Device,
) -> Result<Row> {
    let (_, model) = open_trained(run, device)?;
    let writer = PredictionWriter::new(pred_out)?;
    let mut frames = Vec::new();
    let mut labels = Vec::new();
    for (i, s) in test.samples.iter().enumerate() {
        let stem = s.stem();
        let Some(g) = gt.get(&stem) else { continue };
        let d = test.load(i)?;
        let pred = predict(&model, image_input(&d.rgb, test.height, test.width, device));
        writer.write(i, &stem, &format!("{}/{}.jpg", s.folder, s.frame), &pred, Some(d.k))?;
        let fp = pred.frame_planes(&stem);
        let pred_planes: BTreeMap<u16, Plane> = fp
            .labels
            .iter()
            .filter_map(|l| Some((l.label as u16, Plane::new(nalgebra::Vector3::from(l.n_cam), l.d_cam)?)))
            .collect();
        frames.push(FrameInput {
            stem,
            gt: g.labels.clone(),
            pred: LabelMap::new(pred.width, pred.height, pred.labels.iter().map(|&v| v as u16).collect()),
            gt_planes: g.planes.clone(),
            pred_planes,
            gt_depth: Some(g.depth.clone()),
            rays: Some(g.rays.clone()),
            key_distance: None,
        });
        labels.push(pred.labels);
    }
    let report = evaluate_frames(&frames, &EvalOptions { matching: Matching::Hungarian, ..Default::default() });
    let metrics = report.metrics();
    let get = |n: &str| metrics.iter().find(|m| m.name == n).and_then(|m| m.value);
    write_json(&pred_out.path().join("eval.json"), &report.to_json())?;
    let plane_use = PlaneUse::of(&labels, test.height * test.width);
    Ok(Row {
        model: name.to_string(),
        abs_rel: get("dissertation.abs_rel"),
        orientation_error_rad: get("dissertation.orientation_error_rad"),
        dice_percent: get("dissertation.dice"),
        ri: get("planerecover.ri"),
        voi: get("planerecover.voi"),
        sc: get("planerecover.sc"),
        frames: report.frames.len(),
        planes_used: plane_use.mean_used,
        plane_use,
    })
}
