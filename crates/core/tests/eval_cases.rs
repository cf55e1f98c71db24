//! Hand-made evaluation cases whose every value is worked out by hand in the comments.
use nalgebra::Vector3;
use planeforge_core::eval::{evaluate_frame, evaluate_frames, EvalOptions, FrameInput, LabelMap, Matching, Rays};
use planeforge_core::Plane;
use std::collections::BTreeMap;
use std::sync::Arc;

const W: usize = 8;
const H: usize = 4;

/// Row 0 non-planar (8 px); rows 1–3: columns 0–3 plane 1 (12 px), columns 4–7 plane 2 (12 px).
fn gt_map() -> LabelMap {
    let mut d = vec![0u16; W * H];
    for r in 1..H {
        for c in 0..W {
            d[r * W + c] = if c < 4 { 1 } else { 2 };
        }
    }
    LabelMap::new(W, H, d)
}

/// Fronto-parallel planes z = 4 m and z = 8 m: their depth is exact in f32 and f64.
fn planes() -> BTreeMap<u16, Plane> {
    let z = |d: f64| Plane::new(Vector3::new(0.0, 0.0, 1.0), -d).unwrap();
    BTreeMap::from([(1, z(4.0)), (2, z(8.0))])
}

fn frame(pred: LabelMap, pred_planes: BTreeMap<u16, Plane>) -> FrameInput {
    let gt = gt_map();
    let depth: Vec<f32> = gt.data.iter().map(|&l| [20.0, 4.0, 8.0][l as usize]).collect();
    FrameInput {
        stem: "case".into(),
        gt,
        pred,
        gt_planes: planes(),
        pred_planes,
        gt_depth: Some(depth),
        rays: Some(Arc::new(Rays::pinhole(W, H, 4.0, 4.0, 4.0, 2.0))),
        key_distance: Some(0),
    }
}

fn close(a: f64, b: f64) {
    assert!((a - b).abs() < 1e-12, "{a} != {b}");
}

#[test]
fn identical_maps_score_perfectly() {
    let f = evaluate_frame(&frame(gt_map(), planes()), &EvalOptions::default()).unwrap();
    assert_eq!((f.gt_planes, f.pred_planes, f.matched), (2, 2, 2));
    assert_eq!(f.dice, Some(1.0));
    assert_eq!(f.abs_rel, Some(0.0));
    assert_eq!(f.orientation_error_rad, Some(0.0));
    assert_eq!(f.offset_error_m, Some(0.0));
    let s = f.planerecover_seg.unwrap();
    assert_eq!((s.ri, s.sc), (1.0, 1.0));
    close(s.voi, 0.0);
    let t = f.planetr_seg.unwrap();
    assert_eq!((t.ri, t.sc), (1.0, 1.0));
    close(t.voi, 0.0);
    // Depth differences are exactly 0, so even the t = 0 entry of the ≤ curve is a hit ...
    assert_eq!(f.recall.depth_plane_hits.as_deref(), Some(&[2u32; 13][..]));
    assert_eq!(f.recall.depth_pixel.as_deref(), Some(&[1.0; 13][..]));
    // ... while the strict normal and offset curves miss at t = 0 and hit everywhere else.
    let mut strict = [2u32; 13];
    strict[0] = 0;
    assert_eq!(f.recall.normal_plane_hits, strict);
    assert_eq!(f.recall.offset_plane_hits, strict);
    let d = f.planerecover_depth.unwrap();
    assert_eq!((d.abs_rel, d.rmse, d.delta1, d.pixels), (0.0, 0.0, 1.0, 24));
    assert_eq!(f.evaluate_depths_coverage, Some(24.0 / 32.0));
    assert_eq!(f.recall.planercnn_ap.as_deref(), Some(&[1.0; 4][..]));
}

#[test]
fn one_plane_split_in_two() {
    // Prediction splits GT plane 1 into label 1 (columns 0–1) and label 3 (columns 2–3), both with
    // plane 1's parameters. Table rows g0..g2 × columns p0..p3:
    //   g0 [8 0 0 0], g1 [0 6 0 6], g2 [0 0 12 0];  N = 32.
    let mut pred = gt_map();
    for r in 1..H {
        for c in 2..4 {
            pred.data[r * W + c] = 3;
        }
    }
    let mut pp = planes();
    pp.insert(3, pp[&1]);
    let f = evaluate_frame(&frame(pred, pp), &EvalOptions::default()).unwrap();
    // RI: Σa²/2 = 176, Σb²/2 = 140, Σn² = 280 → 1 − 36/496.
    let s = f.planerecover_seg.unwrap();
    close(s.ri, 1.0 - 36.0 / 496.0);
    // VOI = H(V|U) = 12/32 · 1 bit.
    close(s.voi, 0.375);
    // SC: both sides sum to 8 + 6 + 12 = 26 (halves have IoU ½) → 26/32.
    close(s.sc, 26.0 / 32.0);
    // DICE: non-planar 1, plane 1 matched to one half 2·6/18 = 2/3, plane 2 1 → 8/9.
    close(f.dice.unwrap(), 8.0 / 9.0);
    assert_eq!(f.matched, 2);
    assert_eq!(f.abs_rel, Some(0.0));
    // IoU of each half with plane 1 is exactly ½, not > ½: only plane 2 is recalled.
    assert_eq!(f.recall.depth_plane_hits.as_deref(), Some(&[1u32; 13][..]));
    assert_eq!(f.recall.depth_pixel.as_deref(), Some(&[0.5; 13][..]));
    // PlaneTR (valid = GT planar, N = 24): RI = 1 − 36/276, VOI = ½ bit, SC = (18/24 + 18/24)/2.
    let t = f.planetr_seg.unwrap();
    close(t.ri, 1.0 - 36.0 / 276.0);
    close(t.voi, 0.5);
    close(t.sc, 0.75);
}

#[test]
fn swapped_ids_change_nothing() {
    let mut pred = gt_map();
    for v in pred.data.iter_mut() {
        *v = [0, 2, 1][*v as usize];
    }
    let p = planes();
    let swapped = BTreeMap::from([(1, p[&2]), (2, p[&1])]);
    let opts = EvalOptions::default();
    let a = evaluate_frame(&frame(gt_map(), planes()), &opts).unwrap();
    let b = evaluate_frame(&frame(pred, swapped), &opts).unwrap();
    assert_eq!(a.dice, b.dice);
    assert_eq!(b.dice, Some(1.0));
    assert_eq!(a.abs_rel, b.abs_rel);
    assert_eq!(a.planerecover_seg, b.planerecover_seg);
    assert_eq!(a.recall, b.recall);
}

#[test]
fn empty_prediction() {
    let pred = LabelMap::new(W, H, vec![0; W * H]);
    let f = evaluate_frame(&frame(pred, BTreeMap::new()), &EvalOptions::default()).unwrap();
    assert_eq!((f.pred_planes, f.matched), (0, 0));
    // DICE: non-planar 2·8/(8 + 32) = 0.4, both planes unmatched → 0.4/3.
    close(f.dice.unwrap(), 0.4 / 3.0);
    assert_eq!(f.abs_rel, None);
    assert_eq!(f.orientation_error_rad, None);
    let s = f.planerecover_seg.unwrap();
    // RI: Σa²/2 = 176, Σb²/2 = 512, Σn² = 352 → 1 − 336/496.
    close(s.ri, 1.0 - 336.0 / 496.0);
    // VOI = H(U) = −(¼ log₂ ¼ + 2·⅜ log₂ ⅜).
    close(s.voi, -(0.25 * 0.25f64.log2() + 0.75 * 0.375f64.log2()));
    // SC: prediction side 32·⅜ = 12, GT side 8·¼ + 2·12·⅜ = 11 → 23/64.
    close(s.sc, 23.0 / 64.0);
    assert_eq!(f.recall.depth_plane_hits.as_deref(), Some(&[0u32; 13][..]));
    assert_eq!(f.recall.depth_pixel.as_deref(), Some(&[0.0; 13][..]));
    // No pixel is predicted planar: PlaneRecover's depth errors are undefined for the image.
    assert_eq!(f.planerecover_depth, None);
    assert_eq!(f.best_match_normal_deg, None);
    let report =
        evaluate_frames(&[frame(LabelMap::new(W, H, vec![0; W * H]), BTreeMap::new())], &EvalOptions::default());
    let m = report.metrics().into_iter().find(|m| m.name == "planerecover.depth.abs_rel").unwrap();
    assert_eq!((m.value, m.images, m.undefined), (None, 0, 1));
}

#[test]
fn all_non_planar() {
    let zero = LabelMap::new(W, H, vec![0; W * H]);
    let mut f = frame(zero.clone(), BTreeMap::new());
    f.gt = zero;
    f.gt_planes.clear();
    let e = evaluate_frame(&f, &EvalOptions::default()).unwrap();
    assert_eq!(e.dice, Some(1.0));
    let s = e.planerecover_seg.unwrap();
    assert_eq!((s.ri, s.voi, s.sc), (1.0, 0.0, 1.0));
    // No GT plane: the PlaneTR valid mask is empty, per-pixel recall undefined, nothing pooled.
    assert_eq!(e.planetr_seg, None);
    assert_eq!(e.recall.depth_pixel, None);
    let report = evaluate_frames(&[f], &EvalOptions::default());
    let c = report.curves().into_iter().find(|c| c.name == "planetr.depth_recall.per_plane").unwrap();
    assert_eq!((c.values, c.planes), (None, Some(0)));
}

#[test]
fn matching_is_stated_and_the_dissertation_order_can_lose_a_plane() {
    // Prediction 1 = columns 1–7 (21 px), prediction 2 = column 0 (3 px), rows 1–3.
    // DICE: g1–p1 2·9/33, g1–p2 2·3/15 = 0.4, g2–p1 2·12/33, g2–p2 0.
    let mut pred = LabelMap::new(W, H, vec![0; W * H]);
    for r in 1..H {
        for c in 0..W {
            pred.data[r * W + c] = if c < 1 { 2 } else { 1 };
        }
    }
    let f = frame(pred, planes());
    let with = |matching| evaluate_frame(&f, &EvalOptions { matching, ..Default::default() }).unwrap();
    let (hung, diss, glob) = (with(Matching::Hungarian), with(Matching::Dissertation), with(Matching::GlobalGreedy));
    // Optimal (and global greedy, which takes g2–p1 first): g1 → p2, g2 → p1.
    close(hung.dice.unwrap(), (1.0 + 0.4 + 24.0 / 33.0) / 3.0);
    close(glob.dice.unwrap(), hung.dice.unwrap());
    assert_eq!(hung.matched, 2);
    // Dissertation order: g1 takes its best, p1, and g2 is left with nothing.
    close(diss.dice.unwrap(), (1.0 + 18.0 / 33.0 + 0.0) / 3.0);
    assert_eq!(diss.matched, 1);
    let report = evaluate_frames(&[f], &EvalOptions { matching: Matching::Dissertation, ..Default::default() });
    assert!(report.to_table().contains("matching: dissertation"));
    assert_eq!(report.to_json()["matching"]["name"], "dissertation");
}

#[test]
fn bad_frames_are_skipped_and_counted() {
    let mut small = frame(gt_map(), planes());
    small.pred = LabelMap::new(4, 4, vec![0; 16]);
    small.stem = "small".into();
    let mut unlabelled = frame(gt_map(), BTreeMap::from([(1, planes()[&1])]));
    unlabelled.stem = "unlabelled".into();
    let good = frame(gt_map(), planes());
    let report = evaluate_frames(&[small, unlabelled, good], &EvalOptions::default());
    assert_eq!(report.frames.len(), 1);
    assert_eq!(report.skipped.len(), 2);
    assert!(report.skipped[0].reason.contains("prediction is 4x4 but ground truth is 8x4"), "{:?}", report.skipped);
    assert!(report.skipped[1].reason.contains("predicted label(s) 2 have no plane parameters"));
    assert!(report.to_table().contains("1 evaluated, 2 skipped"));
}
