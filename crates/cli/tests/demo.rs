//! `planeforge demo` end to end on a short street: every step runs, the export and the report
//! exist, and the propagation it reports is close to the ground truth at the key frames.
use std::process::Command;

#[test]
fn demo_runs_every_step_and_reports_the_propagation_quality() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_planeforge"))
        .args(["demo", "--frames", "21", "--seed", "2", "--dir"])
        .arg(dir.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("by distance from the key frame"), "{stdout}");

    // Export: PlaneRecover's lists name every frame once.
    let lists: Vec<_> = std::fs::read_dir(dir.path().join("export"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".txt"))
        .collect();
    let lines: usize =
        lists.iter().map(|n| std::fs::read_to_string(dir.path().join("export").join(n)).unwrap().lines().count()).sum();
    assert_eq!(lines, 21, "{lists:?}");
    assert!(dir.path().join("preview/index.html").is_file());

    // The report: all 21 frames evaluated; at the key frames (traced from the ground truth) the
    // propagated planes match it closely.
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("eval.json")).unwrap()).unwrap();
    assert_eq!(report["frames"]["evaluated"], 21);
    assert_eq!(report["frames"]["skipped"].as_array().map(Vec::len), Some(0));
    let rows = report["by_key_distance"].as_array().unwrap();
    let key = rows.iter().find(|r| r["key_distance"] == 0).unwrap();
    assert_eq!(key["frames"], 3);
    let dice = key["dice"].as_f64().unwrap();
    let orient = key["orientation_error_rad"].as_f64().unwrap().to_degrees();
    assert!(dice >= 0.75, "key-frame DICE {dice}");
    assert!(orient <= 5.0, "key-frame orientation error {orient}°");
    let far = rows.iter().map(|r| r["key_distance"].as_i64().unwrap()).max().unwrap();
    assert_eq!(far, 5, "frames 5 ahead of a key frame are the farthest");
}
