//! Every labelled plane comes out, from the evidence there is: one key frame of a small scene with
//! exact geometry (camera at the origin looking down +z, a facade at x = 3 m), its depth map and
//! sparse points made to order.
//! - a facade with 5 % of its pixels with depth and 12 sparse points inside its polygon is fitted
//!   from the points, within 1° of the truth;
//! - a facade running from 40 m to 400 m (most of its area beyond the 50 m limit) keeps its pixels
//!   nearer than the limit in the default method, and the classic method's 60 % rule drops it;
//! - a facade with neither depth nor points is reported in one sentence saying what to do.
mod small_scene;

use nalgebra::Vector3;
use planeforge_core::colmap::DepthMap;
use planeforge_core::fit::FitSettings;
use planeforge_core::labels::labelme::{LabelFile, Shape};
use planeforge_core::propagate::source::SparseObservation;
use planeforge_core::propagate::{self, FrameInfo, FrameMaps, FrameSource, KeyFrameLabels, Method, PropagateSettings};
use planeforge_core::sink::FrameResult;
use small_scene::{pinhole, still_frames, Collect};

const W: usize = 640;
const H: usize = 480;
const F: f64 = 600.0;
/// The facade plane: x = 3 m.
const X: f64 = 3.0;

fn ray(c: f64, r: f64) -> Vector3<f64> {
    Vector3::new((c - W as f64 / 2.0) / F, (r - H as f64 / 2.0) / F, 1.0)
}

/// Image position of a facade point at height `y` (down) and depth `z`.
fn project(y: f64, z: f64) -> [f64; 2] {
    [W as f64 / 2.0 + F * X / z, H as f64 / 2.0 + F * y / z]
}

/// The facade between depths `z0` and `z1`, from 3 m above the camera to 1.5 m below it.
fn polygon(z0: f64, z1: f64) -> Vec<[f64; 2]> {
    vec![project(-3.0, z0), project(-3.0, z1), project(1.5, z1), project(1.5, z0)]
}

struct OneFrame {
    frames: Vec<FrameInfo>,
    depth: Vec<f32>,
    sparse: Vec<SparseObservation>,
}

impl OneFrame {
    /// Depth on the facade inside `poly` where `keep(pixel index)`, none elsewhere.
    fn new(poly: &[[f64; 2]], keep: impl Fn(usize) -> bool, sparse: Vec<SparseObservation>) -> OneFrame {
        let mut depth = vec![0.0f32; W * H];
        for r in 0..H {
            for c in 0..W {
                let d = ray(c as f64 + 0.5, r as f64 + 0.5);
                if d.x > 0.0 && inside(poly, c as f64 + 0.5, r as f64 + 0.5) && keep(r * W + c) {
                    depth[r * W + c] = (X / d.x) as f32;
                }
            }
        }
        let frames = still_frames(1, W, H);
        OneFrame { frames, depth, sparse }
    }
}

fn inside(poly: &[[f64; 2]], x: f64, y: f64) -> bool {
    let mut odd = false;
    for i in 0..poly.len() {
        let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
        if (a[1] > y) != (b[1] > y) && x < a[0] + (y - a[1]) / (b[1] - a[1]) * (b[0] - a[0]) {
            odd = !odd;
        }
    }
    odd
}

impl FrameSource for OneFrame {
    fn frames(&self) -> &[FrameInfo] {
        &self.frames
    }
    fn load(&self, _index: usize, _second: bool) -> planeforge_core::Result<Option<FrameMaps>> {
        let camera = pinhole(W, H, F);
        Ok(Some(FrameMaps {
            camera,
            depth: DepthMap::new(W, H, self.depth.clone()),
            normals: None,
            second_depth: None,
        }))
    }
    fn sparse(&self, _index: usize) -> Vec<SparseObservation> {
        self.sparse.clone()
    }
}

fn key(poly: Vec<[f64; 2]>) -> Vec<KeyFrameLabels> {
    let mut file = LabelFile::new("000000.png", W as u32, H as u32);
    file.shapes.push(Shape::region("facade", 1, poly));
    vec![KeyFrameLabels { frame: 0, path: "000000.json".into(), file }]
}

/// Runs the key frame; returns the report and the frame's output.
fn run(source: &OneFrame, keys: &[KeyFrameLabels], method: Method) -> (propagate::Report, Vec<FrameResult>) {
    let settings = PropagateSettings { method, ..PropagateSettings::default() };
    let sink = Collect::default();
    let report = propagate::propagate(source, keys, &FitSettings::default(), &settings, None, &sink, &|_| {})
        .expect("propagate");
    (report, sink.0.into_inner().unwrap())
}

#[test]
fn facade_with_little_depth_is_fitted_from_its_sparse_points() {
    let poly = polygon(8.0, 30.0);
    // 12 sparse points spread over the wall (a grid of heights and depths).
    let sparse: Vec<SparseObservation> = (0..12)
        .map(|i| {
            let (y, z) = ([-2.5, -1.0, 0.5, 1.2][i % 4], [9.0, 14.0, 20.0][i / 4]);
            SparseObservation { pixel: project(y, z), point_cam: Vector3::new(X, y, z), track: 3 }
        })
        .collect();
    assert!(sparse.iter().all(|s| inside(&poly, s.pixel[0], s.pixel[1])));
    // 5 % of its pixels have depth (±5 cm, alternating by pixel): too little to fit it from.
    let mut source = OneFrame::new(&poly, |i| i % 20 == 0, sparse);
    for (i, z) in source.depth.iter_mut().enumerate() {
        if *z > 0.0 {
            *z += if (i / 20) % 2 == 0 { 0.05 } else { -0.05 };
        }
    }
    let (report, _) = run(&source, &key(poly), Method::Claim);
    let p = report.plane_map.planes.iter().find(|p| p.id == 1);
    let p = p.unwrap_or_else(|| panic!("the facade is not in the plane map: {:?}", report.messages));
    let err = p.plane.n.dot(&Vector3::x()).abs().acos().to_degrees();
    assert!(err <= 1.0, "normal {err:.2}° off ({}); messages {:?}", p.fit_note, report.messages);
    assert!(p.fit_note.contains("sparse points"), "fitted from {}", p.fit_note);
    let off = (p.plane.signed_distance(&Vector3::new(X, 0.0, 10.0).into())).abs();
    assert!(off < 0.1, "offset {off:.3} m off");
}

#[test]
fn facade_crossing_the_depth_limit_keeps_its_near_pixels() {
    let poly = polygon(40.0, 400.0);
    let source = OneFrame::new(&poly, |_| true, Vec::new());
    let near = source.depth.iter().filter(|&&z| z > 0.0 && z <= 50.0).count();
    let labelled = source.depth.iter().filter(|&&z| z > 0.0).count();
    assert!(near * 10 < labelled * 6, "the test needs most of the facade beyond 50 m: {near} of {labelled}");
    let keys = key(poly);

    let (report, out) = run(&source, &keys, Method::Claim);
    assert_eq!(out.len(), 1);
    let label = out[0].planes.labels.iter().find(|l| l.plane_id == 1).map(|l| l.label as u8);
    let label = label.unwrap_or_else(|| panic!("the facade was dropped: {:?}", report.messages));
    let kept_near = (0..W * H)
        .filter(|&i| source.depth[i] > 0.0 && source.depth[i] <= 50.0 && out[0].labels.as_raw()[i] == label)
        .count();
    assert!(kept_near as f64 >= 0.95 * near as f64, "{kept_near} of its {near} pixels nearer than 50 m kept");
    let kept_far = (0..W * H).filter(|&i| source.depth[i] > 50.5 && out[0].labels.as_raw()[i] == label).count();
    assert_eq!(kept_far, 0, "pixels beyond the limit are removed");

    let (_, classic) = run(&source, &keys, Method::Classic);
    assert!(
        classic.iter().all(|r| r.planes.labels.iter().all(|l| l.plane_id != 1)),
        "the classic method keeps the dissertation's 60 % rule"
    );
}

#[test]
fn facade_with_no_depth_and_no_points_gets_an_actionable_message() {
    let poly = polygon(8.0, 30.0);
    let source = OneFrame::new(&poly, |_| false, Vec::new());
    let (report, _) = run(&source, &key(poly), Method::Claim);
    let m = report
        .messages
        .iter()
        .find(|m| m.message.contains("plane 1"))
        .unwrap_or_else(|| panic!("no message about the facade: {:?}", report.messages));
    assert!(m.message.contains("cannot be fitted"), "{}", m.message);
    assert!(m.message.contains("label it in another key frame"), "not actionable: {}", m.message);
    assert!(report.plane_map.planes.iter().all(|p| p.id != 1));
}
