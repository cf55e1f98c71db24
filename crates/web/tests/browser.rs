//! The UI in real headless Chromium, driven by browser-tests/label.js (playwright-core). Without
//! node, chromium or playwright-core the test is skipped with a note, except under CI=true where
//! it fails.
mod common;
use planeforge_core::records::GtPlanes;
use std::path::{Path, PathBuf};
use std::process::Command;

fn chromium() -> PathBuf {
    std::env::var_os("PLANEFORGE_CHROMIUM").map(PathBuf::from).unwrap_or_else(|| PathBuf::from("/usr/bin/chromium"))
}

fn driver_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("browser-tests")
}

/// What is missing to run the browser test, if anything.
fn missing() -> Option<String> {
    if !chromium().is_file() {
        return Some(format!("no chromium at {}", chromium().display()));
    }
    let probe = Command::new("node").arg("-e").arg("require('playwright-core')").current_dir(driver_dir()).output();
    match probe {
        Err(e) => Some(format!("node: {e}")),
        Ok(o) if !o.status.success() => Some(format!(
            "playwright-core not found by node: {}",
            String::from_utf8_lossy(&o.stderr).lines().next().unwrap_or("")
        )),
        Ok(_) => None,
    }
}

#[test]
fn label_ui_in_headless_chromium() {
    if let Some(why) = missing() {
        if std::env::var("CI").is_ok_and(|v| v == "true") {
            panic!("browser test cannot run under CI: {why}");
        }
        eprintln!("note: browser test skipped: {why}");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    common::street(dir.path(), 6);
    let addr = common::serve(dir.path());
    // A bare street: no labels, no normal maps.
    let bare = tempfile::tempdir().unwrap();
    common::street(bare.path(), 3);
    for e in std::fs::read_dir(bare.path().join("labels")).unwrap() {
        std::fs::remove_file(e.unwrap().path()).unwrap();
    }
    std::fs::remove_dir_all(bare.path().join("colmap/stereo/normal_maps")).unwrap();
    let bare_addr = common::serve(bare.path());
    let stem = "000001";
    let gt: GtPlanes = serde_json::from_slice(&std::fs::read(dir.path().join("gt/planes.json")).unwrap()).unwrap();
    let seg = image::open(dir.path().join(format!("gt/segmentation/{stem}.png"))).unwrap().to_luma16();
    let (x, y) = common::ROAD_SEED;
    let id = seg.get_pixel(x, y).0[0] as u32;
    assert!(id > 0, "no plane under the seed");
    let plane = gt.planes.iter().find(|p| p.id == id - 1).expect("gt plane");
    // Plane ids are sequence-wide: the generated key frames (0 and 4) already use some.
    let mut used = Vec::new();
    let mut road_plane = None;
    for key in ["000000", "000004"] {
        let f: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.path().join(format!("labels/{key}.json"))).unwrap()).unwrap();
        for s in f["shapes"].as_array().unwrap() {
            let id = s["plane_id"].as_u64().unwrap();
            used.push(id);
            if s["label"] == "road" && road_plane.is_none() {
                road_plane = Some(id);
            }
        }
    }
    let first_free = used.iter().max().unwrap() + 1;
    let road_plane = road_plane.expect("a road plane in the generated key frames");
    let spec = serde_json::json!({
        "first_free_plane": first_free,
        "road_plane": road_plane,
        "stem": stem,
        "seed": [x as f64 + 0.5, y as f64 + 0.5],
        "negative": [x as f64 - 29.5, y as f64 + 0.5],
        "facade_seed": [165.5, 30.5],
        "key_stem": "000000",
        "key_index": 0,
        "gt_normal": plane.n,
        "review_stem": "000002",
    });
    let shots = Path::new(env!("CARGO_TARGET_TMPDIR")).join("label-ui-screenshots");
    let out = Command::new("node")
        .arg(driver_dir().join("label.js"))
        .arg(format!("http://{addr}/"))
        .arg(format!("http://{bare_addr}/"))
        .arg(&shots)
        .arg(spec.to_string())
        .current_dir(driver_dir())
        .output()
        .expect("node");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "browser test failed:\n{stdout}\n{stderr}");
    let summary: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap_or("{}")).unwrap();
    assert_eq!(summary["ok"], true);
    assert!(summary["fit_normal_error_deg"].as_f64().unwrap() < 2.0);
    eprintln!("browser test: {summary}; screenshots in {}", shots.display());
    // The saved files are what the UI showed.
    let labels: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join(format!("labels/{stem}.json"))).unwrap()).unwrap();
    let shapes = labels["shapes"].as_array().unwrap();
    assert!(shapes.len() >= 3, "{} shapes saved", shapes.len());
    let facade: Vec<_> = shapes.iter().filter(|s| s["plane_id"] == first_free).collect();
    assert_eq!(facade.len(), 2, "the drawn plane: a region and a hole");
    // Picked as facade, renamed "wall" in one tab; the other tab's stale "roof" was refused.
    assert!(facade.iter().all(|s| s["label"] == "wall"), "{facade:?}");
    assert_eq!(facade[1]["role"], "hole");
    let road: Vec<_> = shapes.iter().filter(|s| s["plane_id"] == road_plane).collect();
    assert!(!road.is_empty() && road.iter().all(|s| s["label"] == "road"));
    assert_eq!(facade.len() + road.len(), shapes.len());
    let review: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("review.json")).unwrap()).unwrap();
    assert_eq!(review["frames"]["000002"], "rejected");
}
