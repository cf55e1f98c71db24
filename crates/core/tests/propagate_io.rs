//! Propagation as a whole: the out/ files it writes, one answer for frames two key frames reach,
//! identical bytes for identical inputs, and bad input (broken label files, polygons outside the
//! image or without depth, frames without maps) reported per frame while the rest is processed.
use planeforge_core::labels::{LabelFile, Shape};
use planeforge_core::out::read_frame;
use planeforge_core::project::{FrameState, Overrides, Project};
use planeforge_core::propagate::{self, PropagateSettings};
use planeforge_core::synth::{self, NoisePreset, SynthConfig};
use std::path::Path;

fn street(dir: &Path) {
    let config = SynthConfig {
        seed: 11,
        frames: 12,
        width: 192,
        height: 108,
        noise: NoisePreset::Colmap,
        keyframe_every: 5,
        shadows: false,
        ..SynthConfig::default()
    };
    synth::generate(&config, dir, &mut |_| {}).expect("synthetic street");
}

/// Runs propagation on a project into `out`, returning the report.
fn run(dir: &Path, out: &Path, settings: &PropagateSettings) -> propagate::Report {
    let mut overrides = Overrides::none();
    overrides.section("propagate", settings).expect("settings").out_dir(out);
    let project = Project::open(dir, &overrides).expect("project");
    let mut notes = project.label_notes.clone();
    let mut report = project.propagate(None, &|_| {}).expect("run");
    notes.append(&mut report.messages);
    report.messages = notes;
    report
}

fn shape(label: &str, pts: &[[f64; 2]], id: u32) -> Shape {
    serde_json::from_value(serde_json::json!({
        "label": label, "points": pts, "group_id": id, "shape_type": "polygon", "plane_id": id
    }))
    .expect("shape")
}

#[test]
fn writes_consistent_out_files_and_reports_bad_input() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    street(dir);
    // Bad input: a broken label file, a label file for no frame, a key frame whose polygons lie
    // outside the image, are degenerate or cover only sky, and a frame without its depth maps.
    std::fs::write(dir.join("labels/broken.json"), "{\"version\": \"5\", \"shapes\": [ oops ]}").unwrap();
    let mut stray = LabelFile::new("nothing.png", 192, 108);
    stray.shapes.push(shape("road", &[[0.0, 60.0], [100.0, 60.0], [100.0, 100.0]], 1));
    stray.write(&dir.join("labels/not_a_frame.json")).unwrap();
    let mut odd = LabelFile::read(&dir.join("labels/000010.json")).unwrap();
    odd.shapes.push(shape("facade", &[[500.0, 500.0], [600.0, 500.0], [600.0, 600.0]], 90_001));
    odd.shapes.push(shape("facade", &[[10.0, 10.0], [20.0, 20.0], [30.0, 30.0]], 90_002));
    odd.shapes.push(shape("facade", &[[80.0, 0.0], [110.0, 0.0], [110.0, 2.0], [80.0, 2.0]], 90_003));
    // A bow-tie over the road: filled even-odd, reported, and still fitted.
    odd.shapes.push(shape("road", &[[60.0, 90.0], [130.0, 105.0], [130.0, 90.0], [60.0, 105.0]], 90_004));
    odd.write(&dir.join("labels/000010.json")).unwrap();
    for kind in ["geometric", "photometric"] {
        std::fs::remove_file(dir.join(format!("colmap/stereo/depth_maps/000003.png.{kind}.bin"))).unwrap();
    }

    let settings = PropagateSettings { ahead: 5, behind: 5, ..PropagateSettings::default() };
    let out = dir.join("out");
    let report = run(dir, &out, &settings);
    let text: Vec<String> = report.messages.iter().map(|m| m.to_string()).collect();
    let has = |needle: &str| text.iter().any(|t| t.contains(needle));
    assert!(has("broken.json") && has("line 1"), "{text:#?}");
    assert!(has("not_a_frame.json"), "{text:#?}");
    assert!(has("plane 90001") && has("outside the image"), "{text:#?}");
    assert!(has("plane 90002") && has("degenerate"), "{text:#?}");
    let about = |id: &str, needle: &str| text.iter().any(|t| t.contains(id) && t.contains(needle));
    assert!(about("plane 90003", "valid depth") || about("plane 90003", "not fitted"), "{text:#?}");
    assert!(about("plane 90004", "intersects itself"), "{text:#?}");
    // Every message about a frame names it.
    assert!(report.messages.iter().all(|m| m.frame.is_none() || !m.name.is_empty()), "{text:#?}");
    assert!(has("000003.png: no depth map"), "{text:#?}");
    // Every other frame is written (12 frames, keys 0, 5, 10 reach all of them).
    assert_eq!(report.frames_scheduled, 12);
    assert_eq!(report.frames_written, 11);
    assert!(!out.join("segmentation/000003.png").exists());
    // The run record says which frames were written and why one was not.
    let record = planeforge_core::project::OutDir::new(&out).record().unwrap().expect("run record");
    assert_eq!(record.written().len(), 11);
    let skipped = &record.frames["000003"];
    assert_eq!(skipped.state, FrameState::Skipped);
    assert!(skipped.reason.as_deref().is_some_and(|r| r.contains("no depth map")), "{skipped:?}");

    for i in (0..12).filter(|&i| i != 3) {
        let stem = format!("{i:06}");
        let (labels, planes) = read_frame(&out, &stem).expect("frame files");
        assert_eq!((labels.width(), labels.height()), (192, 108));
        assert_eq!((planes.width, planes.height), (192, 108));
        // Labels are 1..N, each with its record, and the pixel counts match the image.
        for (k, rec) in planes.labels.iter().enumerate() {
            assert_eq!(rec.label as usize, k + 1);
            let count = labels.as_raw().iter().filter(|&&v| v as u32 == rec.label).count() as u64;
            assert_eq!(count, rec.pixels, "{stem} label {}", rec.label);
            let n = (rec.n_cam[0].powi(2) + rec.n_cam[1].powi(2) + rec.n_cam[2].powi(2)).sqrt();
            assert!((n - 1.0).abs() < 1e-9);
            assert!((0.0..=1.0).contains(&rec.inlier_ratio));
        }
        assert!(labels.as_raw().iter().all(|&v| (v as usize) <= planes.labels.len()));
        let q = &planes.quality;
        assert!((0.0..=1.0).contains(&q.planar_fraction) && q.planar_fraction > 0.2, "{stem}: {q:?}");
        // With ±5 frame windows and keys every 5th frame, frames between two keys take both.
        if i % 5 != 0 && i < 10 {
            assert_eq!(q.source_key_frames.len(), 2, "{stem}: {q:?}");
            let nearest = if i % 5 <= 2 { i - i % 5 } else { i + 5 - i % 5 };
            assert_eq!(q.source_key_frames[0], format!("{nearest:06}"), "{stem}: nearest key first");
            assert_eq!(q.key_distance, i as i64 - nearest as i64);
        }
        if i % 5 == 0 {
            assert_eq!(q.key_distance, 0);
        }
    }

    // Same inputs → the same bytes.
    let again = dir.join("out2");
    run(dir, &again, &settings);
    for sub in ["segmentation/000007.png", "planes/000007.json", "planes/000010.json"] {
        assert_eq!(std::fs::read(out.join(sub)).unwrap(), std::fs::read(again.join(sub)).unwrap(), "{sub}");
    }
}
