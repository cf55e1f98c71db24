//! Reading evaluation folders: an `out/` prediction against a synthetic `gt/` folder gives the
//! same numbers as the in-memory frames, and bad input is reported, never averaged away.
use planeforge_core::eval::fixture::Street;
use planeforge_core::eval::{evaluate, evaluate_frames, DepthSource, EvalOptions};
use planeforge_core::records::FramePlanes;
use std::path::Path;

fn street(dir: &Path) -> Street {
    let s = Street::new(6, 64, 40, 3);
    s.write(&dir.join("out"), &dir.join("gt")).unwrap();
    s
}

fn close(a: Option<f64>, b: Option<f64>, what: &str) {
    match (a, b) {
        (Some(x), Some(y)) => assert!((x - y).abs() < 1e-9, "{what}: {x} vs {y}"),
        _ => assert_eq!(a.is_some(), b.is_some(), "{what}"),
    }
}

#[test]
fn folders_give_the_in_memory_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let s = street(dir.path());
    let opts = EvalOptions::default();
    let disk = evaluate(&dir.path().join("out"), &dir.path().join("gt"), &opts).unwrap();
    let rays = s.rays();
    let mem = evaluate_frames(&(0..6).map(|k| s.input(k, &rays)).collect::<Vec<_>>(), &opts);
    assert_eq!(disk.frames.len(), 6, "{:?}", disk.skipped);
    assert!(disk.skipped.is_empty() && disk.missing_prediction.is_empty() && disk.missing_ground_truth.is_empty());
    for (a, b) in disk.frames.iter().zip(&mem.frames) {
        assert_eq!(a.depth_source, DepthSource::Map);
        assert_eq!(a.key_distance, b.key_distance);
        assert_eq!((a.gt_planes, a.pred_planes, a.matched), (b.gt_planes, b.pred_planes, b.matched));
        close(a.dice, b.dice, "dice");
        close(a.abs_rel, b.abs_rel, "abs_rel");
        close(a.orientation_error_rad, b.orientation_error_rad, "orientation");
        close(a.planerecover_seg.map(|s| s.voi), b.planerecover_seg.map(|s| s.voi), "voi");
        close(a.planerecover_depth.map(|e| e.rmse), b.planerecover_depth.map(|e| e.rmse), "rmse");
        assert_eq!(a.recall.depth_plane_hits, b.recall.depth_plane_hits);
    }
    // The street's prediction is close but not exact: the numbers are neither perfect nor empty.
    let dice = disk.metrics().into_iter().find(|m| m.name == "dissertation.dice").unwrap();
    assert!(dice.value.unwrap() > 50.0 && dice.value.unwrap() < 100.0, "{dice:?}");
    assert_eq!(disk.by_key_distance().iter().map(|r| r.frames).sum::<usize>(), 6);
    // Every metric carries its name and definition into the JSON; the CSV has one line a frame.
    let json = disk.to_json();
    let metrics = json["metrics"].as_array().unwrap();
    assert!(metrics.iter().all(|m| m["name"].is_string() && !m["definition"].as_str().unwrap().is_empty()));
    assert!(metrics.iter().any(|m| m["name"] == "planerecover.ri"));
    assert_eq!(disk.per_frame_csv().lines().count(), 7);
}

#[test]
fn out_style_ground_truth_needs_a_model_for_depth() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path());
    let out = dir.path().join("out");
    let plain = evaluate(&out, &out, &EvalOptions::default()).unwrap();
    assert!(plain.frames.iter().all(|f| f.depth_source == DepthSource::None && f.dice == Some(1.0)));
    let abs_rel = plain.metrics().into_iter().find(|m| m.name == "dissertation.abs_rel").unwrap();
    assert_eq!((abs_rel.value, abs_rel.images, abs_rel.undefined), (None, 0, 6));
    assert!(plain.to_table().contains("none (no intrinsics): 6"));
    let opts = EvalOptions { sparse: Some(dir.path().join("gt/sparse/0")), ..Default::default() };
    let with = evaluate(&out, &out, &opts).unwrap();
    assert!(with.frames.iter().all(|f| f.depth_source == DepthSource::GtPlanes && f.abs_rel.unwrap() < 1e-12));
}

#[test]
fn bad_input_is_counted_or_refused() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path());
    let (out, gt) = (dir.path().join("out"), dir.path().join("gt"));
    // A missing ground-truth frame and a missing prediction.
    std::fs::remove_file(gt.join("segmentation/000005.png")).unwrap();
    std::fs::remove_file(out.join("segmentation/000004.png")).unwrap();
    // A label without parameters.
    let p1 = out.join("planes/000001.json");
    let mut fp: FramePlanes = serde_json::from_slice(&std::fs::read(&p1).unwrap()).unwrap();
    let dropped = fp.labels.remove(0).label;
    std::fs::write(&p1, serde_json::to_vec(&fp).unwrap()).unwrap();
    // A prediction at another size.
    let p2 = out.join("planes/000002.json");
    let mut fp2: FramePlanes = serde_json::from_slice(&std::fs::read(&p2).unwrap()).unwrap();
    fp2.width = 32;
    fp2.height = 20;
    std::fs::write(&p2, serde_json::to_vec(&fp2).unwrap()).unwrap();
    image::GrayImage::new(32, 20).save(out.join("segmentation/000002.png")).unwrap();
    // No planes file at all.
    std::fs::remove_file(out.join("planes/000003.json")).unwrap();

    let report = evaluate(&out, &gt, &EvalOptions::default()).unwrap();
    assert_eq!(report.frames.iter().map(|f| f.stem.as_str()).collect::<Vec<_>>(), ["000000"]);
    assert_eq!(report.missing_prediction, ["000004"]);
    assert_eq!(report.missing_ground_truth, ["000005"]);
    let reasons: Vec<&str> = report.skipped.iter().map(|s| s.reason.as_str()).collect();
    assert_eq!(report.skipped.len(), 3, "{reasons:?}");
    assert!(reasons[0].contains(&format!("predicted label(s) {dropped} have no plane parameters")), "{reasons:?}");
    assert!(reasons[1].contains("prediction is 32x20 but ground truth is 64x40"), "{reasons:?}");
    assert!(reasons[2].contains("000003.json is missing"), "{reasons:?}");
    let table = report.to_table();
    assert!(table.contains("1 evaluated, 3 skipped, 1 without prediction, 1 without ground truth"), "{table}");

    // Resizing turns the size mismatch into a scored frame; strict mode refuses the rest.
    let resized = evaluate(&out, &gt, &EvalOptions { resize_pred: true, ..Default::default() }).unwrap();
    assert!(resized.frames.iter().any(|f| f.stem == "000002"));
    let err = evaluate(&out, &gt, &EvalOptions { strict: true, ..Default::default() }).unwrap_err().to_string();
    assert!(err.contains("000001") && err.contains("no plane parameters"), "{err}");

    // Unreadable files are errors naming the file.
    std::fs::write(out.join("planes/000000.json"), b"{\"image\": 3").unwrap();
    let err = evaluate(&out, &gt, &EvalOptions::default()).unwrap_err().to_string();
    assert!(err.contains("000000.json") && err.contains("line 1"), "{err}");
    image::RgbImage::new(64, 40).save(gt.join("segmentation/000001.png")).unwrap();
    std::fs::remove_file(out.join("planes/000000.json")).unwrap();
    let err = evaluate(&out, &gt, &EvalOptions::default()).unwrap_err().to_string();
    assert!(err.contains("000001.png") && err.contains("single-channel"), "{err}");
    let err = evaluate(&out, &dir.path().join("out/planes"), &EvalOptions::default()).unwrap_err().to_string();
    assert!(err.contains("segmentation"), "{err}");
}

/// The ground-truth restrictions (`gt_plane_ids`, `max_gt_depth`, `min_gt_pixels`) read from
/// folders equal the same edits made by hand to the in-memory frames, and they change the numbers.
#[test]
fn restricted_ground_truth_equals_the_hand_edited_frames() {
    let dir = tempfile::tempdir().unwrap();
    let s = street(dir.path());
    let rays = s.rays();
    let inputs: Vec<_> = (0..6).map(|k| s.input(k, &rays)).collect();
    // Every other plane present anywhere in the street counts; a far limit and a size floor too.
    let present: std::collections::BTreeSet<u16> =
        inputs.iter().flat_map(|f| f.gt.data.iter().copied()).filter(|&l| l > 0).collect();
    let ids: std::collections::BTreeSet<u32> = present.iter().step_by(2).map(|&l| u32::from(l) - 1).collect();
    let all_depths: Vec<f32> = inputs.iter().flat_map(|f| f.gt_depth.clone().unwrap()).filter(|z| *z > 0.0).collect();
    let far = {
        let mut z = all_depths.clone();
        z.sort_by(f32::total_cmp);
        f64::from(z[z.len() * 3 / 4])
    };
    let min_pixels = 40;
    let opts = EvalOptions {
        gt_plane_ids: Some(ids.clone()),
        max_gt_depth: Some(far),
        min_gt_pixels: min_pixels,
        ..Default::default()
    };
    let disk = evaluate(&dir.path().join("out"), &dir.path().join("gt"), &opts).unwrap();
    let edited: Vec<_> = inputs
        .iter()
        .map(|f| {
            let mut f = f.clone();
            let depth = f.gt_depth.clone().unwrap();
            for (l, z) in f.gt.data.iter_mut().zip(&depth) {
                if *l > 0 && (!ids.contains(&(u32::from(*l) - 1)) || f64::from(*z) > far) {
                    *l = 0;
                }
            }
            let mut count = std::collections::HashMap::new();
            for &l in &f.gt.data {
                *count.entry(l).or_insert(0usize) += 1;
            }
            for l in &mut f.gt.data {
                if count[l] < min_pixels {
                    *l = 0;
                }
            }
            f
        })
        .collect();
    let mem = evaluate_frames(&edited, &EvalOptions::default());
    let plain = evaluate_frames(&inputs, &EvalOptions::default());
    assert_eq!(disk.frames.len(), 6);
    let mut changed = false;
    for ((a, b), c) in disk.frames.iter().zip(&mem.frames).zip(&plain.frames) {
        assert_eq!((a.gt_planes, a.matched), (b.gt_planes, b.matched));
        close(a.dice, b.dice, "dice");
        close(a.abs_rel, b.abs_rel, "abs_rel");
        close(a.planerecover_seg.map(|s| s.ri), b.planerecover_seg.map(|s| s.ri), "ri");
        changed |= a.gt_planes < c.gt_planes;
    }
    assert!(changed, "the restriction removed no plane");
}
