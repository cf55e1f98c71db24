//! Propagation measured against the exact ground truth of a synthetic street (`colmap` noise, a key
//! frame every 10th): per-plane DICE by distance to the key frame and by class, counting every
//! labelled plane (a plane the run dropped scores 0) next to the planes the run kept, normal and
//! offset errors of the camera-frame planes, and the default method against the dissertation's.
//! The counting rule is written in `street_eval`.
//!
//! The full-size numbers of the README come from `cargo test -p planeforge-core --release --test
//! propagate_synth full_size_numbers -- --ignored --nocapture` (the default `planeforge synth`
//! street: 100 frames at 1280×720, on which the acceptance numbers are defined); the CI test runs
//! the same measurement on a smaller street and asserts the acceptance bounds.
//!
//! Two settings: ±5 — a key frame every 10th with the default window (5 ahead, 4 behind); 6-15 —
//! a key frame every 30th with a ±15 window, so that frames lie up to 15 from their key frame.
//!
//! Why the CI street is 640×360 and not smaller: DICE is a boundary measure, and the key-frame
//! polygons are drawn to about a pixel. At 480×270 the windows, reveals and doors that pass the
//! size rule are mostly under 200 pixels, and there the key frames' own polygons only reach a DICE
//! of 0.946 against the ground truth. At 640×360 the key frames' own polygons reach about 0.96,
//! closer to the full-size street.
mod street_eval;

use planeforge_core::propagate::{KeyFrameLabels, Method, PropagateSettings};
use planeforge_core::synth::NoisePreset;
use std::path::Path;
use street_eval::{evaluate, make_street, open, open_with, run, tables, Stats, BINS};

/// Keys every 30th frame, window ±15: every frame's planes come from one key frame up to 15 away.
fn reach_keys(keys: &[KeyFrameLabels]) -> Vec<KeyFrameLabels> {
    keys.iter().filter(|k| k.frame % 30 == 0).cloned().collect()
}

struct Measured {
    method: Method,
    /// Default window, a key frame every 10th.
    near: Stats,
    /// A key frame every 30th, ±15.
    far: Stats,
}

fn measure(dir: &Path, min_area: usize) -> Vec<Measured> {
    measure_methods(dir, min_area, &[Method::Claim, Method::Classic])
}

fn measure_methods(dir: &Path, min_area: usize, methods: &[Method]) -> Vec<Measured> {
    let set = std::env::var("SET").unwrap_or_default();
    let assignments: Vec<&str> = set.split(',').filter(|a| !a.is_empty()).collect();
    let p = open_with(dir, &assignments);
    assert!(p.label_notes.is_empty(), "{:?}", p.label_notes);
    let max_depth = p.settings.fit.max_depth_m as f32;
    let mut out = Vec::new();
    for &method in methods {
        let base = PropagateSettings { method, ..p.settings.propagate.clone() };
        let r5 = run(&p, &p.keys, &base);
        for m in &r5.messages {
            eprintln!("  note: {m}");
        }
        let near = evaluate(&p, &r5, &p.keys, &base, min_area, max_depth);
        let far_settings = PropagateSettings { ahead: 15, behind: 15, ..base.clone() };
        let rk = reach_keys(&p.keys);
        let r15 = run(&p, &rk, &far_settings);
        let far = evaluate(&p, &r15, &rk, &far_settings, min_area, max_depth);
        eprint!("{}", tables(&format!("{} ±5", method.as_str()), &near, &BINS[..2]));
        eprint!("{}", tables(&format!("{} 6-15", method.as_str()), &far, &BINS[2..]));
        let (precision, recall, flagged, bad) = near.review_calibration(0.9);
        eprintln!(
            "{} review flag: {flagged} flagged, {bad} with a plane below 0.9 DICE: precision {precision:.2}, recall \
             {recall:.2}; wrongly labelled pixels {:.2} % of the frames",
            method.as_str(),
            100.0 * near.wrong_share()
        );
        if std::env::var("LOW").is_ok() {
            for q in near.pairs.iter().filter(|q| q.dice < 0.9) {
                eprintln!(
                    "  low: frame {} plane {} {} d {} kept {} dice {:.3}",
                    q.frame, q.plane_id, q.class, q.distance, q.kept, q.dice
                );
            }
        }
        out.push(Measured { method, near, far });
    }
    eprintln!("| method | DICE key frames | DICE ±5 | DICE 6-15 | normal error (°) | offset error |");
    eprintln!("|---|---|---|---|---|---|");
    for m in &out {
        eprintln!(
            "| {} | {:.3} ({:.3}) | {:.3} ({:.3}) | {:.3} ({:.3}) | {:.3} | {:.2} % |",
            m.method.as_str(),
            m.near.dice(0, 0, false),
            m.near.dice(0, 0, true),
            m.near.dice(1, 5, false),
            m.near.dice(1, 5, true),
            m.far.dice(6, 15, false),
            m.far.dice(6, 15, true),
            m.near.normal(),
            100.0 * m.near.offset()
        );
    }
    eprintln!("(all labelled planes; kept only in brackets)");
    out
}

#[test]
#[ignore = "full-size measurement for the README (minutes); run with --release --ignored --nocapture"]
fn full_size_numbers() {
    let dir = tempfile::tempdir().unwrap();
    make_street(dir.path(), 100, 1280, 720, 1, NoisePreset::Colmap);
    let rows = measure(dir.path(), 1280 * 720 / 2500);
    let c = &rows[0];
    let all = |s: &Stats, lo, hi| s.dice(lo, hi, false);
    // The targets at the size they are defined on.
    assert!(all(&c.near, 0, 0) >= 0.97, "claim DICE in the key frames, all labelled: {}", all(&c.near, 0, 0));
    assert!(all(&c.near, 1, 5) >= 0.90, "claim DICE ±5, all labelled planes: {}", all(&c.near, 1, 5));
    assert!(all(&c.far, 6, 15) >= 0.85, "claim DICE 6-15, all labelled planes: {}", all(&c.far, 6, 15));
    assert!(
        c.near.normal() <= 0.5 && c.near.offset() <= 0.005,
        "plane errors {}° {}",
        c.near.normal(),
        c.near.offset()
    );
    assert_classes(&c.near);
    let (precision, recall, _, bad) = c.near.review_calibration(0.9);
    assert!(bad > 0 && recall >= 0.8 && precision >= 0.5, "review flag: precision {precision}, recall {recall}");
}

/// Every class at ±5 reaches 0.85 DICE over all labelled planes.
fn assert_classes(near: &Stats) {
    for class in near.classes() {
        let m = near.mean(|p| p.distance > 0 && p.class == class);
        assert!(m.value() >= 0.85, "claim DICE ±5 of {class}: {} over {}", m.value(), m.n);
    }
}

/// Measures a street already on disk: `DIR=S cargo test -p planeforge-core --release --test
/// propagate_synth street_in_dir -- --ignored --nocapture` (claim only; `CLASSIC=1` adds classic).
#[test]
#[ignore = "measures the street in $DIR"]
fn street_in_dir() {
    let dir = std::path::PathBuf::from(std::env::var("DIR").expect("DIR"));
    let p = open(&dir);
    let (w, h) = (p.scene.frames[0].camera.width as usize, p.scene.frames[0].camera.height as usize);
    let methods: &[Method] =
        if std::env::var("CLASSIC").is_ok() { &[Method::Claim, Method::Classic] } else { &[Method::Claim] };
    measure_methods(&dir, w * h / 2500, methods);
}

#[test]
fn small_street_meets_the_acceptance_numbers() {
    let dir = tempfile::tempdir().unwrap();
    // 41 frames: keys 0..=40 every 10th for ±5; keys 0 and 30 reach frames up to 15 away.
    make_street(dir.path(), 41, 640, 360, 3, NoisePreset::Colmap);
    let rows = measure(dir.path(), 640 * 360 / 2500);
    let (c, k) = (&rows[0], &rows[1]);
    let all = |s: &Stats, lo, hi| s.dice(lo, hi, false);
    assert!(all(&c.near, 1, 5) >= 0.90, "claim DICE ±5, all labelled planes: {}", all(&c.near, 1, 5));
    // The key frames' own polygons reach about 0.96 against the ground truth at this size (see the
    // module); the 0.97 of the issue is asserted at full size.
    assert!(all(&c.near, 0, 0) >= 0.955, "claim DICE in the key frames, all labelled: {}", all(&c.near, 0, 0));
    assert!(all(&c.far, 6, 15) >= 0.85, "claim DICE 6-15, all labelled planes: {}", all(&c.far, 6, 15));
    assert_classes(&c.near);
    // The review flag marks the frames a person would reject (some counted plane below 0.9 DICE).
    let (precision, recall, _, bad) = c.near.review_calibration(0.9);
    assert!(bad > 0 && recall >= 0.8 && precision >= 0.5, "review flag: precision {precision}, recall {recall}");
    assert!(c.near.normal() <= 0.5, "claim normal error {}°", c.near.normal());
    assert!(c.near.offset() <= 0.005, "claim offset error {}", c.near.offset());
    assert!(all(&c.near, 1, 5) > all(&k.near, 1, 5), "claim does not beat classic at ±5");
    assert!(all(&c.far, 6, 15) > all(&k.far, 6, 15), "claim does not beat classic at 6-15");
}
