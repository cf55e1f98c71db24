//! Region fitting on synthetic depth maps built from known planes, with noise and outliers.
use nalgebra::{UnitQuaternion, Vector2, Vector3};
use planeforge_colmap::{Camera, CameraModel, DenseMap, DepthMap, NormalMap, Pose};
use planeforge_core::fit::{
    fit_region, fit_world_plane, normals_from_depth, region_points, FitFailure, FitSettings, FrameRegion,
};
use planeforge_core::labels::raster::Mask;
use planeforge_core::Plane;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

const W: usize = 160;
const H: usize = 120;

fn camera() -> Camera {
    Camera {
        id: 1,
        model: CameraModel::Pinhole,
        width: W as u64,
        height: H as u64,
        params: vec![100.0, 100.0, 80.0, 60.0],
    }
}

fn gauss(rng: &mut Pcg64) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn ray(c: usize, r: usize) -> Vector3<f64> {
    camera().unproject(&Vector2::new(c as f64 + 0.5, r as f64 + 0.5)).unwrap()
}

/// Depth of `plane` (camera frame) at every pixel, σ = `rel_noise`·z, a fraction `outliers` of
/// pixels replaced by uniform depths in [1, 60], 0 where the plane is behind the camera.
fn depth_map(plane: &Plane, rel_noise: f64, outliers: f64, seed: u64) -> DepthMap {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut data = vec![0f32; W * H];
    for r in 0..H {
        for c in 0..W {
            let Some(z) = plane.ray_depth(&ray(c, r)) else { continue };
            let z = if rng.random::<f64>() < outliers {
                rng.random_range(1.0..60.0)
            } else {
                z * (1.0 + rel_noise * gauss(&mut rng))
            };
            data[r * W + c] = z as f32;
        }
    }
    DepthMap::new(W, H, data)
}

fn normal_map(n: &Vector3<f64>, noise: f64, seed: u64) -> NormalMap {
    let mut rng = Pcg64::seed_from_u64(seed);
    let mut data = vec![0f32; 3 * W * H];
    for i in 0..W * H {
        let v = (n + Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * noise).normalize();
        for k in 0..3 {
            data[k * W * H + i] = v[k] as f32;
        }
    }
    NormalMap(DenseMap { width: W, height: H, channels: 3, data })
}

fn rect_mask(c0: usize, r0: usize, c1: usize, r1: usize) -> Mask {
    let mut m = Mask::new(W, H);
    for r in r0..r1 {
        for c in c0..c1 {
            m.set(r, c, true);
        }
    }
    m
}

fn angle_deg(a: &Plane, b: &Plane) -> f64 {
    a.n.dot(&b.n).abs().min(1.0).acos().to_degrees()
}

fn rel_offset_err(a: &Plane, b: &Plane) -> f64 {
    let d = if a.n.dot(&b.n) >= 0.0 { a.d - b.d } else { a.d + b.d };
    (d / b.d).abs()
}

/// A facade 8–14 m away, turned 20° about the vertical axis.
fn facade() -> Plane {
    Plane::new(Vector3::new(-0.34, 0.02, -0.94), 10.0).unwrap()
}

#[test]
fn fits_a_noisy_facade_with_outliers() {
    let truth = facade();
    let depth = depth_map(&truth, 0.003, 0.2, 1);
    let mask = rect_mask(20, 10, 140, 110);
    for normals in [None, Some(normal_map(&truth.n, 0.05, 2))] {
        let fit = fit_region(&mask, &depth, normals.as_ref(), &camera(), 1.0, &FitSettings::default()).unwrap();
        assert!(angle_deg(&fit.plane_cam, &truth) < 0.5, "normal error {}°", angle_deg(&fit.plane_cam, &truth));
        assert!(
            rel_offset_err(&fit.plane_cam, &truth) < 0.005,
            "offset error {}",
            rel_offset_err(&fit.plane_cam, &truth)
        );
        // Oriented towards the camera.
        assert!(fit.plane_cam.d > 0.0);
        assert_eq!(fit.labelled, 120 * 100);
        // Outliers beyond max_depth (50 m) are not kept.
        let near = (10..110).flat_map(|r| (20..140).map(move |c| (r, c))).filter(|&(r, c)| depth.depth(r, c) <= 50.0);
        assert_eq!(fit.kept, near.count());
        // Of the kept pixels 0.8 / (0.8 + 0.2·49/59) = 83 % are on the plane; the 1 %·z + 2 cm
        // threshold is ≈ 3σ at 0.3 %·z. Normals estimated from this depth are spoiled near outliers
        // that pass the depth-jump test, which costs a few per cent of the plane's pixels.
        let lo = if normals.is_some() { 0.8 } else { 0.77 };
        assert!(fit.inlier_ratio > lo && fit.inlier_ratio < 0.85, "inlier ratio {}", fit.inlier_ratio);
        assert_eq!(fit.inlier_mask.count(), fit.inliers);
        assert!(fit.rms > 0.01 && fit.rms < 0.05, "rms {}", fit.rms);
    }
}

#[test]
fn road_to_the_horizon_far_pixels_are_dropped() {
    // Road 1.5 m below the camera, visible from ≈ 2.5 m to infinity below the horizon row 60.
    let road = Plane::new(Vector3::new(0.0, -1.0, 0.0), 1.5).unwrap();
    let depth = depth_map(&road, 0.002, 0.0, 3);
    let mask = rect_mask(0, 61, W, H);
    let settings = FitSettings { max_depth_m: 20.0, min_kept_fraction: 0.6, ..FitSettings::default() };
    let fit = fit_region(&mask, &depth, None, &camera(), 1.0, &settings).unwrap();
    let near = (61..H).flat_map(|r| (0..W).map(move |c| (r, c))).filter(|&(r, c)| depth.depth(r, c) <= 20.0).count();
    assert_eq!(fit.kept, near);
    assert!(fit.kept < fit.labelled);
    assert!(angle_deg(&fit.plane_cam, &road) < 0.3, "{}°", angle_deg(&fit.plane_cam, &road));
    assert!(rel_offset_err(&fit.plane_cam, &road) < 0.01);
    // Only rows close to the horizon: most of the labelled area is beyond 20 m → dropped (60 % rule).
    // Rows 61–71 reach from 100 m down to 13 m; only rows 67–71 (≤ 20 m) stay: ≈ 41 %.
    let far_mask = rect_mask(0, 61, W, 72);
    match fit_region(&far_mask, &depth, None, &camera(), 1.0, &settings) {
        Err(FitFailure::TooLittleKept(k)) => assert!(k < 0.6, "{k}"),
        other => panic!("expected TooLittleKept, got {other:?}"),
    }
    // The same rows pass when the rule is relaxed.
    let relaxed = FitSettings { min_kept_fraction: 0.0, ..settings.clone() };
    let kept = (61..72).flat_map(|r| (0..W).map(move |c| (r, c))).filter(|&(r, c)| depth.depth(r, c) <= 20.0).count();
    match fit_region(&far_mask, &depth, None, &camera(), 1.0, &relaxed) {
        Ok(f) => {
            assert_eq!(f.kept, kept);
            assert!(f.kept_fraction < 0.6);
            assert!(angle_deg(&f.plane_cam, &road) < 1.0, "{}°", angle_deg(&f.plane_cam, &road));
        }
        Err(e) => panic!("{e:?}"),
    }
}

#[test]
fn sixty_percent_rule_on_the_exact_boundary_and_missing_depth() {
    let truth = facade();
    let clean = depth_map(&truth, 0.0, 0.0, 4);
    let mask = rect_mask(30, 20, 130, 30); // 1000 px
                                           // Push the first `k` labelled pixels beyond max_depth.
    let with_far = |k: usize| {
        let mut d = clean.clone();
        let mut n = 0;
        for r in 20..30 {
            for c in 30..130 {
                if n < k {
                    d.0.data[r * W + c] = 100.0;
                    n += 1;
                }
            }
        }
        d
    };
    let s = FitSettings::default();
    assert!(fit_region(&mask, &with_far(400), None, &camera(), 1.0, &s).is_ok()); // keeps 60 %
    assert_eq!(
        fit_region(&mask, &with_far(401), None, &camera(), 1.0, &s).unwrap_err(),
        FitFailure::TooLittleKept(0.599)
    );
    // Missing depth is not a removal by default (sparse LiDAR would drop every plane)...
    let mut holes = clean.clone();
    for r in 20..30 {
        for c in (30..130).filter(|c| c % 2 == 0) {
            holes.0.data[r * W + c] = 0.0;
        }
    }
    let fit = fit_region(&mask, &holes, None, &camera(), 1.0, &s).unwrap();
    assert_eq!((fit.labelled, fit.with_depth, fit.kept, fit.kept_fraction), (1000, 500, 500, 1.0));
    // ...unless asked for.
    let strict = FitSettings { missing_depth_counts_as_removed: true, ..s.clone() };
    assert_eq!(fit_region(&mask, &holes, None, &camera(), 1.0, &strict).unwrap_err(), FitFailure::TooLittleKept(0.5));
}

#[test]
fn metric_settings_apply_to_model_units() {
    // The same facade in a model whose unit is 0.5 m: depths double, scale = 0.5 m per unit.
    let truth = facade();
    let metres = depth_map(&truth, 0.0, 0.0, 5);
    let model = DepthMap::new(W, H, metres.0.data.iter().map(|z| z * 2.0).collect());
    let mask = rect_mask(20, 10, 140, 110);
    let near_rows = FitSettings { max_depth_m: 11.0, min_kept_fraction: 0.0, ..FitSettings::default() };
    let a = fit_region(&mask, &metres, None, &camera(), 1.0, &near_rows).unwrap();
    let b = fit_region(&mask, &model, None, &camera(), 0.5, &near_rows).unwrap();
    assert_eq!(a.kept, b.kept);
    assert!(a.kept < a.labelled);
    assert!(angle_deg(&a.plane_cam, &b.plane_cam) < 1e-3);
    assert!((b.plane_cam.d - 2.0 * a.plane_cam.d).abs() < 1e-3 * a.plane_cam.d);
}

#[test]
fn bad_input_fails_cleanly() {
    let truth = facade();
    let depth = depth_map(&truth, 0.001, 0.0, 6);
    let s = FitSettings::default();
    // Empty mask, a mask of another size reaching outside the map, all-zero and NaN depth.
    assert_eq!(fit_region(&Mask::new(W, H), &depth, None, &camera(), 1.0, &s).unwrap_err(), FitFailure::NoDepth);
    let mut big = Mask::new(2 * W, 2 * H);
    for r in H..2 * H {
        for c in W..2 * W {
            big.set(r, c, true);
        }
    }
    assert_eq!(fit_region(&big, &depth, None, &camera(), 1.0, &s).unwrap_err(), FitFailure::NoDepth);
    let mask = rect_mask(20, 10, 140, 110);
    let zeros = DepthMap::new(W, H, vec![0.0; W * H]);
    assert_eq!(fit_region(&mask, &zeros, None, &camera(), 1.0, &s).unwrap_err(), FitFailure::NoDepth);
    let nans = DepthMap::new(W, H, vec![f32::NAN; W * H]);
    assert_eq!(fit_region(&mask, &nans, None, &camera(), 1.0, &s).unwrap_err(), FitFailure::NoDepth);
    let infs = DepthMap::new(W, H, vec![f32::INFINITY; W * H]);
    assert_eq!(fit_region(&mask, &infs, None, &camera(), 1.0, &s).unwrap_err(), FitFailure::NoDepth);
    // Half the depths NaN: the rest still fits.
    let mut half = depth.clone();
    half.0.data.iter_mut().step_by(2).for_each(|z| *z = f32::NAN);
    let fit = fit_region(&mask, &half, None, &camera(), 1.0, &s).unwrap();
    assert!(angle_deg(&fit.plane_cam, &truth) < 0.5);
    // A map whose buffer is shorter than its size says: no depth, no panic.
    let short = DepthMap(DenseMap { width: W, height: H, channels: 1, data: vec![5.0; 10] });
    assert_eq!(fit_region(&mask, &short, None, &camera(), 1.0, &s).unwrap_err(), FitFailure::NoDepth);
    assert!(normals_from_depth(&short, &camera()).0.data.iter().all(|&v| v == 0.0));
    // A normal map of the wrong size is ignored rather than indexed out of bounds.
    let small = NormalMap(DenseMap { width: 4, height: 4, channels: 3, data: vec![0.0; 48] });
    assert!(fit_region(&mask, &depth, Some(&small), &camera(), 1.0, &s).is_ok());
    // Points on a line (one depth row seen edge-on is not a plane): a one-pixel-high mask on a
    // plane containing the camera's x axis direction gives collinear points → Degenerate.
    let mut line = Mask::new(W, H);
    (0..W).for_each(|c| line.set(60, c, true));
    let flat = DepthMap::new(W, H, vec![5.0; W * H]);
    assert_eq!(fit_region(&line, &flat, None, &camera(), 1.0, &s).unwrap_err(), FitFailure::Degenerate);
}

#[test]
fn normals_from_sparse_depth() {
    let truth = facade();
    let mut depth = depth_map(&truth, 0.0, 0.0, 7);
    // LiDAR-like: every other row missing, 30 % random holes.
    let mut rng = Pcg64::seed_from_u64(8);
    for r in 0..H {
        for c in 0..W {
            if r % 2 == 1 || rng.random::<f64>() < 0.3 {
                depth.0.data[r * W + c] = 0.0;
            }
        }
    }
    let nm = normals_from_depth(&depth, &camera());
    let (mut good, mut valid) = (0, 0);
    for r in 3..H - 3 {
        for c in 3..W - 3 {
            let n = nm.normal(r, c);
            let n = Vector3::new(n[0] as f64, n[1] as f64, n[2] as f64);
            if depth.depth(r, c) <= 0.0 {
                assert_eq!(n, Vector3::zeros());
                continue;
            }
            valid += 1;
            if n != Vector3::zeros() {
                assert!((n.norm() - 1.0).abs() < 1e-5);
                // Facing the camera.
                assert!(n.dot(&ray(c, r)) < 0.0);
                let err = n.dot(&truth.n).min(1.0).acos().to_degrees();
                assert!(err < 0.5, "({c}, {r}): {err}°");
                good += 1;
            }
        }
    }
    // Without a valid sample 2 rows up or down (0.3² = 9 % of the pixels) there is no normal.
    assert!(good as f64 > 0.88 * valid as f64, "{good} of {valid}");
}

#[test]
fn several_frames_give_one_world_plane() {
    // A world facade x = 6 seen by two cameras 2 m apart along the street (world z forward).
    let world = Plane::new(Vector3::new(-1.0, 0.0, 0.0), 6.0).unwrap();
    let poses = [
        Pose { rotation: UnitQuaternion::from_euler_angles(0.0, -0.8, 0.0), translation: Vector3::new(0.0, 0.0, 0.0) },
        Pose {
            rotation: UnitQuaternion::from_euler_angles(0.0, -0.85, 0.0),
            translation: Vector3::new(0.3, 0.0, -2.0),
        },
    ];
    let s = FitSettings::default();
    let mask = rect_mask(0, 0, W, H);
    let pts: Vec<_> = poses
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let cam_plane = world.to_cam(p);
            let depth = depth_map(&cam_plane, 0.003, 0.1, 10 + k as u64);
            region_points(&mask, &depth, None, &camera(), 1.0, &s)
        })
        .collect();
    assert!(pts.iter().all(|p| p.points.len() > 1000));
    let frames: Vec<_> =
        pts.iter().zip(&poses).map(|(p, pose)| FrameRegion { points: p, cam_from_world: pose }).collect();
    let (plane, ratio, rms) = fit_world_plane(&frames, &s).unwrap();
    assert!(angle_deg(&plane, &world) < 0.3, "{}°", angle_deg(&plane, &world));
    assert!(rel_offset_err(&plane, &world) < 0.01);
    assert!(ratio > 0.85 && rms < 0.1, "{ratio} {rms}");
}

/// The road of PandaSet frame 65 from its sparse LiDAR depth (no normal maps: normals come from
/// the depth). The data's README records the reference fit: camera 2.15 m above the road
/// (2.16 m from the road pixels), normal (0.013, −1.000, −0.010) in camera coordinates.
#[test]
fn pandaset_road_from_lidar_depth() {
    use planeforge_core::labels::raster::{rasterise, LabelledPlane};
    let gt = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/pandaset-002-front/gt");
    let depth = DepthMap::read(&gt.join("stereo/depth_maps/65.jpg.geometric.bin")).unwrap();
    let camera = Camera {
        id: 1,
        model: CameraModel::Pinhole,
        width: 960,
        height: 540,
        params: vec![985.00655, 985.00455, 485.0001, 241.6494],
    };
    // Drawn on the image: the road surface in front of the car, left of the parked cars.
    let road = LabelledPlane {
        plane_id: 1,
        class: "road".into(),
        regions: vec![vec![[150.0, 390.0], [560.0, 390.0], [660.0, 539.0], [20.0, 539.0]]],
        holes: vec![],
    };
    let mask = rasterise(&road, 960, 540, 960, 540);
    let reference = Vector3::new(0.013, -1.0, -0.010).normalize();
    for estimate_normals in [true, false] {
        let s = FitSettings { estimate_normals, ..FitSettings::default() };
        let fit = fit_region(&mask, &depth, None, &camera, 1.0, &s).unwrap();
        let err = fit.plane_cam.n.dot(&reference).min(1.0).acos().to_degrees();
        assert!(err < 1.0, "normal {:?}: {err}° from the reference", fit.plane_cam.n);
        assert!((fit.plane_cam.d - 2.15).abs() < 0.05, "camera height {}", fit.plane_cam.d);
        assert!(fit.inlier_ratio > 0.8, "inlier ratio {}", fit.inlier_ratio);
        assert!(fit.with_depth < fit.labelled && fit.kept_fraction == 1.0);
    }
}
