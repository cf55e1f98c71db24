//! Cross-check: on 50 random label-map pairs every RI / VOI / SC and recall value of the library
//! equals a direct re-implementation here (explicit pixel pairs, per-label masks, hash-map
//! entropies) within 1e-9; and the optimal matching does not depend on label values.
use nalgebra::Vector3;
use planeforge_core::eval::{evaluate_frames, EvalOptions, FrameInput, LabelMap, Rays};
use planeforge_core::Plane;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::sync::Arc;

struct Case {
    w: usize,
    h: usize,
    gt: Vec<u16>,
    pred: Vec<u16>,
    gt_planes: BTreeMap<u16, Plane>,
    pred_planes: BTreeMap<u16, Plane>,
    depth: Vec<f32>,
    fx: f64,
}

fn random_plane(rng: &mut Pcg64) -> Plane {
    let n = Vector3::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5), 1.0);
    let d = -rng.random_range(2.0..10.0);
    let s = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
    Plane::new(n * s, d * s).unwrap()
}

fn ray(c: &Case, p: usize) -> Vector3<f64> {
    let (col, row) = ((p % c.w) as f64, (p / c.w) as f64);
    Vector3::new((col + 0.5 - c.w as f64 / 2.0) / c.fx, (row + 0.5 - c.h as f64 / 2.0) / c.fx, 1.0)
}

fn depth_of(pl: &Plane, r: &Vector3<f64>) -> f64 {
    let z = -pl.d / (pl.n.x * r.x + pl.n.y * r.y + pl.n.z * r.z);
    if z > 0.0 && z.is_finite() {
        z
    } else {
        0.1
    }
}

fn random_case(rng: &mut Pcg64) -> Case {
    let (w, h) = (rng.random_range(6..=11), rng.random_range(4..=8));
    let mut gt = vec![0u16; w * h];
    let mut pred = vec![0u16; w * h];
    let mut gt_planes = BTreeMap::new();
    let mut pred_planes = BTreeMap::new();
    let k = rng.random_range(0..=4);
    for i in 0..k {
        let g: u16 = 1 + i * 97 + rng.random_range(0..90);
        let q: u16 = [3, 1, 7, 2, 5][i as usize];
        let plane = random_plane(rng);
        gt_planes.insert(g, plane);
        // The predicted plane: a perturbed copy, possibly flipped.
        let n = plane.n.into_inner() + Vector3::new(rng.random_range(-0.03..0.03), rng.random_range(-0.03..0.03), 0.0);
        let s = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
        pred_planes.insert(q, Plane::new(n * s, (plane.d + rng.random_range(-0.15..0.15)) * s).unwrap());
        let (c0, r0) = (rng.random_range(0..w - 1), rng.random_range(0..h - 1));
        let (c1, r1) = (rng.random_range(c0 + 1..=w), rng.random_range(r0 + 1..=h));
        let jit = |v: usize, max: usize, rng: &mut Pcg64| {
            let step = if rng.random_bool(0.7) { 0 } else { rng.random_range(-1..=1) };
            (v as i64 + step).clamp(0, max as i64) as usize
        };
        let (pc0, pr0, pc1, pr1) = (jit(c0, w, rng), jit(r0, h, rng), jit(c1, w, rng), jit(r1, h, rng));
        for r in r0..r1 {
            for c in c0..c1 {
                gt[r * w + c] = g;
            }
        }
        for r in pr0..pr1 {
            for c in pc0..pc1 {
                pred[r * w + c] = q;
            }
        }
    }
    // Salt: a few pixels to another predicted label (a plane of its own) or to non-planar.
    pred_planes.insert(9, random_plane(rng));
    for v in pred.iter_mut() {
        if rng.random_bool(0.06) {
            *v = if rng.random_bool(0.5) { 9 } else { 0 };
        }
    }
    pred_planes.retain(|l, _| pred.contains(l));
    let mut case = Case { w, h, gt, pred, gt_planes, pred_planes, depth: Vec::new(), fx: w as f64 };
    case.depth = (0..w * h)
        .map(|p| {
            if rng.random_bool(0.1) {
                0.0
            } else if case.gt[p] == 0 {
                rng.random_range(1.0..30.0)
            } else {
                depth_of(&case.gt_planes[&case.gt[p]], &ray(&case, p)) as f32
            }
        })
        .collect();
    case
}

fn input(c: &Case, i: usize) -> FrameInput {
    FrameInput {
        stem: format!("f{i:02}"),
        gt: LabelMap::new(c.w, c.h, c.gt.clone()),
        pred: LabelMap::new(c.w, c.h, c.pred.clone()),
        gt_planes: c.gt_planes.clone(),
        pred_planes: c.pred_planes.clone(),
        gt_depth: Some(c.depth.clone()),
        rays: Some(Arc::new(Rays::pinhole(c.w, c.h, c.fx, c.fx, c.w as f64 / 2.0, c.h as f64 / 2.0))),
        key_distance: None,
    }
}

/// Rand index by explicit pixel pairs inside `valid`.
fn ri_pairs(gt: &[u16], pred: &[u16], valid: &[bool]) -> Option<f64> {
    let idx: Vec<usize> = (0..gt.len()).filter(|&p| valid[p]).collect();
    let (mut agree, mut total) = (0u64, 0u64);
    for a in 0..idx.len() {
        for b in a + 1..idx.len() {
            let (x, y) = (idx[a], idx[b]);
            total += 1;
            agree += ((gt[x] == gt[y]) == (pred[x] == pred[y])) as u64;
        }
    }
    (total > 0).then(|| agree as f64 / total as f64)
}

fn counts(
    gt: &[u16],
    pred: &[u16],
    valid: &[bool],
) -> (HashMap<(u16, u16), f64>, HashMap<u16, f64>, HashMap<u16, f64>, f64) {
    let (mut j, mut a, mut b, mut n) = (HashMap::new(), HashMap::new(), HashMap::new(), 0.0);
    for p in (0..gt.len()).filter(|&p| valid[p]) {
        *j.entry((gt[p], pred[p])).or_insert(0.0) += 1.0;
        *a.entry(gt[p]).or_insert(0.0) += 1.0;
        *b.entry(pred[p]).or_insert(0.0) += 1.0;
        n += 1.0;
    }
    (j, a, b, n)
}

/// Exact VOI as the sum of both conditional entropies.
fn voi_exact(gt: &[u16], pred: &[u16]) -> f64 {
    let (j, a, b, n) = counts(gt, pred, &vec![true; gt.len()]);
    j.iter().map(|(&(u, v), &c)| -(c / n) * ((c / a[&u]).log2() + (c / b[&v]).log2())).sum()
}

/// VOI with the reference code's rule: log terms only where min(joint, product) > 1e-8.
fn voi_thresholded(gt: &[u16], pred: &[u16], valid: &[bool]) -> f64 {
    let (j, a, b, n) = counts(gt, pred, valid);
    let h = |m: &HashMap<u16, f64>| -m.values().map(|&c| (c / n) * (c / n).log2()).sum::<f64>();
    let mut mi = 0.0;
    for (&u, &cu) in &a {
        for (&v, &cv) in &b {
            let joint = j.get(&(u, v)).copied().unwrap_or(0.0) / n;
            let prod = (cu / n) * (cv / n);
            if joint.min(prod) > 1e-8 {
                mi += joint * (joint / prod).log2();
            }
        }
    }
    h(&a) + h(&b) - 2.0 * mi
}

/// Covering from per-label masks; `weight(label, is_gt)` gives each segment's weight.
fn sc_masks(gt: &[u16], pred: &[u16], valid: &[bool], weight: &dyn Fn(u16, bool) -> f64) -> f64 {
    let gl: BTreeSet<u16> = gt.iter().copied().chain([0]).collect();
    let pl: BTreeSet<u16> = pred.iter().copied().chain([0]).collect();
    let iou = |g: u16, q: u16| {
        let i = (0..gt.len()).filter(|&p| valid[p] && gt[p] == g && pred[p] == q).count() as f64;
        let u = (0..gt.len()).filter(|&p| valid[p] && (gt[p] == g || pred[p] == q)).count() as f64;
        i / u.max(1.0)
    };
    let n = valid.iter().filter(|&&v| v).count() as f64;
    let a: f64 = gl.iter().map(|&g| weight(g, true) * pl.iter().map(|&q| iou(g, q)).fold(0.0, f64::max)).sum();
    let b: f64 = pl.iter().map(|&q| weight(q, false) * gl.iter().map(|&g| iou(g, q)).fold(0.0, f64::max)).sum();
    (a / n + b / n) / 2.0
}

struct Recall {
    planes: usize,
    depth_hits: Vec<u32>,
    depth_pixel: Option<Vec<f64>>,
    normal_hits: Vec<u32>,
    normal_pixel: Option<Vec<f64>>,
    offset_hits: Vec<u32>,
    offset_pixel: Option<Vec<f64>>,
    rcnn_plane: Option<Vec<f64>>,
    rcnn_pixel: Option<Vec<f64>>,
}

fn recall(c: &Case) -> Recall {
    let n = c.w * c.h;
    let gl: Vec<u16> = c.gt.iter().copied().filter(|&l| l != 0).collect::<BTreeSet<_>>().into_iter().collect();
    let pl: Vec<u16> = c.pred.iter().copied().filter(|&l| l != 0).collect::<BTreeSet<_>>().into_iter().collect();
    let area = |g: u16| (0..n).filter(|&p| c.gt[p] == g).count() as f64;
    let total: f64 = gl.iter().map(|&g| area(g)).sum();
    let inter = |g: u16, q: u16| (0..n).filter(|&p| c.gt[p] == g && c.pred[p] == q).count() as f64;
    let iou = |g: u16, q: u16| inter(g, q) / (0..n).filter(|&p| c.gt[p] == g || c.pred[p] == q).count() as f64;
    let diff = |g: u16, q: u16, rcnn: bool| {
        let (mut s, mut k, mut all) = (0.0, 0.0, 0.0);
        for p in (0..n).filter(|&p| c.gt[p] == g && c.pred[p] == q) {
            all += 1.0;
            let dg = c.depth[p] as f64;
            if dg > 1e-4 {
                s += (dg - depth_of(&c.pred_planes[&q], &ray(c, p))).abs();
                k += 1.0;
            }
        }
        match (rcnn, all > 0.0, k > 0.0) {
            (true, true, _) => s / all,
            (true, false, _) => 1e6,
            (false, _, true) => s / k,
            (false, _, false) => 1.0,
        }
    };
    let dir = |pl: &Plane| {
        let p = -pl.n.into_inner() / pl.d;
        p / p.norm()
    };
    let first = |g: u16| pl.iter().copied().find(|&q| iou(g, q) > 0.5);
    let mut r = Recall {
        planes: gl.len(),
        depth_hits: vec![0; 13],
        depth_pixel: None,
        normal_hits: vec![0; 13],
        normal_pixel: None,
        offset_hits: vec![0; 13],
        offset_pixel: None,
        rcnn_plane: None,
        rcnn_pixel: None,
    };
    let (mut dp, mut np, mut op) = (vec![0.0; 13], vec![0.0; 13], vec![0.0; 13]);
    for &g in &gl {
        let Some(q) = first(g) else { continue };
        let i = inter(g, q);
        let d = diff(g, q, false);
        let ang = dir(&c.gt_planes[&g]).dot(&dir(&c.pred_planes[&q])).clamp(-1.0, 1.0).acos().to_degrees();
        let off = (1.0 / (-c.gt_planes[&g].n.into_inner() / c.gt_planes[&g].d).norm()
            - 1.0 / (-c.pred_planes[&q].n.into_inner() / c.pred_planes[&q].d).norm())
        .abs()
            * 1000.0;
        for k in 0..13 {
            if d <= k as f64 * 0.05 {
                r.depth_hits[k] += 1;
                dp[k] += i;
            }
            if ang < k as f64 * 2.5 {
                r.normal_hits[k] += 1;
                np[k] += i;
            }
            if off < k as f64 * 25.0 {
                r.offset_hits[k] += 1;
                op[k] += i;
            }
        }
    }
    if total > 0.0 {
        r.depth_pixel = Some(dp.iter().map(|x| x / total).collect());
        r.normal_pixel = Some(np.iter().map(|x| x / total).collect());
        r.offset_pixel = Some(op.iter().map(|x| x / total).collect());
        let mut plane = vec![0.0; 21];
        let mut pixel = vec![0.0; 21];
        for &g in &gl {
            let matched: Vec<u16> = pl.iter().copied().filter(|&q| iou(g, q) > 0.5).collect();
            let min = matched.iter().map(|&q| diff(g, q, true)).fold(1e6, f64::min);
            for k in 0..21 {
                let t = k as f64 * 0.05;
                plane[k] += (min <= t) as u8 as f64 / gl.len() as f64;
                let cov: f64 = matched.iter().filter(|&&q| diff(g, q, true) <= t).map(|&q| inter(g, q)).sum();
                pixel[k] += cov.min(area(g)) / total;
            }
        }
        r.rcnn_plane = Some(plane);
        r.rcnn_pixel = Some(pixel);
    }
    r
}

fn near(a: f64, b: f64, what: &str) {
    assert!((a - b).abs() <= 1e-9, "{what}: library {a} vs direct {b}");
}

fn near_vec(a: &[f64], b: &[f64], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}");
    for (k, (x, y)) in a.iter().zip(b).enumerate() {
        near(*x, *y, &format!("{what}[{k}]"));
    }
}

#[test]
fn fifty_random_pairs_match_a_direct_implementation() {
    let mut rng = Pcg64::seed_from_u64(20240611);
    let cases: Vec<Case> = (0..50).map(|_| random_case(&mut rng)).collect();
    let inputs: Vec<FrameInput> = cases.iter().enumerate().map(|(i, c)| input(c, i)).collect();
    let report = evaluate_frames(&inputs, &EvalOptions::default());
    assert_eq!(report.frames.len(), 50, "{:?}", report.skipped);
    let recalls: Vec<Recall> = cases.iter().map(recall).collect();
    let mut matched_somewhere = 0;
    for (i, (c, f)) in cases.iter().zip(&report.frames).enumerate() {
        let n = c.w * c.h;
        let all = vec![true; n];
        let s = f.planerecover_seg.unwrap();
        near(s.ri, ri_pairs(&c.gt, &c.pred, &all).unwrap(), &format!("frame {i} RI"));
        near(s.voi, voi_exact(&c.gt, &c.pred), &format!("frame {i} VOI"));
        near(
            s.sc,
            sc_masks(&c.gt, &c.pred, &all, &|l, g| {
                (0..n).filter(|&p| if g { c.gt[p] == l } else { c.pred[p] == l }).count() as f64
            }),
            &format!("frame {i} SC"),
        );
        for (name, valid, got) in [
            ("PlaneTR", (0..n).map(|p| c.gt[p] != 0).collect::<Vec<_>>(), f.planetr_seg),
            ("PlaneRCNN", (0..n).map(|p| c.depth[p] > 1e-4).collect::<Vec<_>>(), f.planercnn_seg),
        ] {
            let Some(ri) = ri_pairs(&c.gt, &c.pred, &valid) else {
                assert_eq!(got, None, "frame {i} {name}");
                continue;
            };
            let got = got.unwrap();
            near(got.ri, ri, &format!("frame {i} {name} RI"));
            near(got.voi, voi_thresholded(&c.gt, &c.pred, &valid), &format!("frame {i} {name} VOI"));
            let whole = name == "PlaneRCNN";
            let weight = |l: u16, g: bool| {
                let area = (0..n)
                    .filter(|&p| (whole || valid[p]) && if g { c.gt[p] == l } else { c.pred[p] == l })
                    .count() as f64;
                area.max(1e-4)
            };
            near(got.sc, sc_masks(&c.gt, &c.pred, &valid, &weight), &format!("frame {i} {name} SC"));
        }
        let r = &recalls[i];
        assert_eq!(f.recall.gt_planes, r.planes);
        assert_eq!(f.recall.depth_plane_hits.as_ref(), Some(&r.depth_hits), "frame {i}");
        assert_eq!(f.recall.normal_plane_hits, r.normal_hits, "frame {i}");
        assert_eq!(f.recall.offset_plane_hits, r.offset_hits, "frame {i}");
        for (name, a, b) in [
            ("depth pixel", &f.recall.depth_pixel, &r.depth_pixel),
            ("normal pixel", &f.recall.normal_pixel, &r.normal_pixel),
            ("offset pixel", &f.recall.offset_pixel, &r.offset_pixel),
            ("planercnn plane", &f.recall.planercnn_plane, &r.rcnn_plane),
            ("planercnn pixel", &f.recall.planercnn_pixel, &r.rcnn_pixel),
        ] {
            assert_eq!(a.is_some(), b.is_some(), "frame {i} {name}");
            if let (Some(a), Some(b)) = (a, b) {
                near_vec(a, b, &format!("frame {i} {name}"));
            }
        }
        matched_somewhere += r.depth_hits[12] as usize;
    }
    // The cases must exercise the curves, not only their zeros.
    let normal_matched: u32 = recalls.iter().map(|r| r.normal_hits[12]).sum();
    let total_planes: usize = recalls.iter().map(|r| r.planes).sum();
    assert!(
        matched_somewhere > 20,
        "only {matched_somewhere} recalled planes ({normal_matched} matched, {total_planes} planes)"
    );

    // Dataset pooling: per-plane pooled over images, per-pixel averaged per image.
    let curves = report.curves();
    let curve = |name: &str| curves.iter().find(|c| c.name == name).unwrap().values.clone().unwrap();
    let planes: usize = recalls.iter().map(|r| r.planes).sum();
    let pooled = |get: &dyn Fn(&Recall) -> &Vec<u32>| -> Vec<f64> {
        (0..13).map(|k| recalls.iter().map(|r| get(r)[k] as f64).sum::<f64>() / planes as f64).collect()
    };
    let per_image = |get: &dyn Fn(&Recall) -> &Option<Vec<f64>>, len: usize| -> Vec<f64> {
        let with: Vec<&Vec<f64>> = recalls.iter().filter_map(|r| get(r).as_ref()).collect();
        (0..len).map(|k| with.iter().map(|v| v[k]).sum::<f64>() / with.len() as f64).collect()
    };
    near_vec(&curve("planetr.depth_recall.per_plane"), &pooled(&|r| &r.depth_hits), "pooled depth");
    near_vec(&curve("planetr.normal_recall.per_plane"), &pooled(&|r| &r.normal_hits), "pooled normal");
    near_vec(&curve("planerectr.offset_recall.per_plane"), &pooled(&|r| &r.offset_hits), "pooled offset");
    near_vec(&curve("planetr.depth_recall.per_pixel"), &per_image(&|r| &r.depth_pixel, 13), "pixel depth");
    near_vec(&curve("planetr.normal_recall.per_pixel"), &per_image(&|r| &r.normal_pixel, 13), "pixel normal");
    near_vec(&curve("planerectr.offset_recall.per_pixel"), &per_image(&|r| &r.offset_pixel, 13), "pixel offset");
    near_vec(&curve("planercnn.depth_recall.per_plane"), &per_image(&|r| &r.rcnn_plane, 21), "rcnn plane");
    near_vec(&curve("planercnn.depth_recall.per_pixel"), &per_image(&|r| &r.rcnn_pixel, 21), "rcnn pixel");
}

#[test]
fn optimal_matching_ignores_label_values() {
    let mut rng = Pcg64::seed_from_u64(7);
    for i in 0..30 {
        let c = random_case(&mut rng);
        // New, scattered label values for both maps (0 stays non-planar).
        let relabel = |labels: &[u16], rng: &mut Pcg64, max: u16| -> HashMap<u16, u16> {
            let set: BTreeSet<u16> = labels.iter().copied().filter(|&l| l != 0).collect();
            let mut used = BTreeSet::new();
            set.into_iter()
                .map(|l| loop {
                    let v = rng.random_range(1..=max);
                    if used.insert(v) {
                        break (l, v);
                    }
                })
                .collect()
        };
        let gm = relabel(&c.gt, &mut rng, 60000);
        let pm = relabel(&c.pred, &mut rng, 255);
        let mut p = input(&c, i);
        p.gt.data = c.gt.iter().map(|l| gm.get(l).copied().unwrap_or(0)).collect();
        p.pred.data = c.pred.iter().map(|l| pm.get(l).copied().unwrap_or(0)).collect();
        p.gt_planes = c.gt_planes.iter().filter_map(|(l, pl)| gm.get(l).map(|&v| (v, *pl))).collect();
        p.pred_planes = c.pred_planes.iter().map(|(l, pl)| (pm[l], *pl)).collect();
        let a = &evaluate_frames(&[input(&c, i)], &EvalOptions::default()).frames[0];
        let b = &evaluate_frames(&[p], &EvalOptions::default()).frames[0];
        assert_eq!(a.matched, b.matched, "case {i}");
        for (x, y) in [
            (a.dice, b.dice),
            (a.abs_rel, b.abs_rel),
            (a.orientation_error_rad, b.orientation_error_rad),
            (a.offset_error_m, b.offset_error_m),
        ] {
            assert_eq!(x.is_some(), y.is_some(), "case {i}");
            if let (Some(x), Some(y)) = (x, y) {
                assert!((x - y).abs() < 1e-12, "case {i}: {x} vs {y}");
            }
        }
    }
}
