//! RANSAC and least squares on synthetic point sets with known planes, noise and outliers.
use nalgebra::Vector3;
use planeforge_core::ransac::{
    iterations_needed, least_squares_plane, least_squares_plane_multi, ransac_plane, PointMoments, RansacParams,
    Tolerance,
};
use planeforge_core::Plane;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

fn gauss(rng: &mut Pcg64) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Two unit vectors spanning the plane orthogonal to n.
fn basis(n: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let a = if n.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let u = n.cross(&a).normalize();
    (u, n.cross(&u))
}

/// `inliers` points on `plane` (within ±`extent` of its point nearest the origin, Gaussian noise
/// along the normal) followed by `outliers` uniform in a box of side `box_side` around it.
fn cloud(plane: &Plane, inliers: usize, outliers: usize, noise: f64, extent: f64, seed: u64) -> Vec<Vector3<f64>> {
    let mut rng = Pcg64::seed_from_u64(seed);
    let n = plane.n.into_inner();
    let o = -plane.d * n;
    let (u, v) = basis(&n);
    let mut pts = Vec::new();
    for _ in 0..inliers {
        let (a, b) = (rng.random_range(-extent..extent), rng.random_range(-extent..extent));
        pts.push(o + u * a + v * b + n * (noise * gauss(&mut rng)));
    }
    for _ in 0..outliers {
        pts.push(
            o + Vector3::new(rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0), rng.random_range(-5.0..5.0)),
        );
    }
    pts
}

fn angle_deg(a: &Plane, b: &Plane) -> f64 {
    a.n.dot(&b.n).abs().min(1.0).acos().to_degrees()
}

/// Offset difference with both planes oriented the same way.
fn offset_err(a: &Plane, b: &Plane) -> f64 {
    if a.n.dot(&b.n) >= 0.0 {
        (a.d - b.d).abs()
    } else {
        (a.d + b.d).abs()
    }
}

fn tilted() -> Plane {
    Plane::new(Vector3::new(0.3, -0.8, 0.5), 4.0).unwrap()
}

#[test]
fn finds_a_tilted_plane_among_30_percent_outliers() {
    let truth = tilted();
    let (ni, no) = (7000, 3000);
    let pts = cloud(&truth, ni, no, 0.01, 5.0, 1);
    let res = ransac_plane(&pts, Tolerance::Fixed(0.02), None, &RansacParams::default()).unwrap();
    assert!(angle_deg(&res.plane, &truth) < 0.1, "normal error {}°", angle_deg(&res.plane, &truth));
    assert!(offset_err(&res.plane, &truth) < 0.003, "offset error {}", offset_err(&res.plane, &truth));
    // Against the generator's labels: recall bounded by the 2σ threshold (95.4 %), precision by
    // outliers that fall within 2 cm of the plane (≈ 0.4 % of 3000·(0.04/10)).
    let tp = res.inliers.iter().filter(|&&i| (i as usize) < ni).count();
    let recall = tp as f64 / ni as f64;
    let precision = tp as f64 / res.inliers.len() as f64;
    assert!(recall > 0.93 && precision > 0.99, "recall {recall} precision {precision}");
    assert!((res.rms - 0.0088).abs() < 0.001, "rms {} (truncated N(0, 1 cm) has RMS ≈ 8.8 mm)", res.rms);
    assert!(res.plane.d >= 0.0);
    // The confidence bound stops long before max_iterations at 70 % inliers (bound ≈ 17 at p = 0.999).
    assert!(res.iterations < 100, "{} iterations", res.iterations);
}

#[test]
fn subset_scoring_and_full_scoring_agree() {
    let truth = tilted();
    let pts = cloud(&truth, 14000, 6000, 0.01, 5.0, 2);
    let full = RansacParams { score_sample: 0, ..RansacParams::default() };
    let a = ransac_plane(&pts, Tolerance::Fixed(0.02), None, &full).unwrap();
    let b = ransac_plane(&pts, Tolerance::Fixed(0.02), None, &RansacParams::default()).unwrap();
    assert!(angle_deg(&a.plane, &b.plane) < 0.02);
    assert!((a.inliers.len() as f64 - b.inliers.len() as f64).abs() < 0.002 * pts.len() as f64);
}

#[test]
fn same_seed_same_result_and_other_seeds_also_succeed() {
    let truth = tilted();
    let pts = cloud(&truth, 3000, 2000, 0.01, 5.0, 3);
    let p = RansacParams { seed: 7, ..RansacParams::default() };
    let a = ransac_plane(&pts, Tolerance::Fixed(0.02), None, &p).unwrap();
    let b = ransac_plane(&pts, Tolerance::Fixed(0.02), None, &p).unwrap();
    assert_eq!(a.plane.to_array(), b.plane.to_array());
    assert_eq!(a.inliers, b.inliers);
    assert_eq!(a.iterations, b.iterations);
    for seed in 0..10 {
        let r = ransac_plane(&pts, Tolerance::Fixed(0.02), None, &RansacParams { seed, ..p.clone() }).unwrap();
        assert!(angle_deg(&r.plane, &truth) < 0.2, "seed {seed}: {}°", angle_deg(&r.plane, &truth));
    }
}

#[test]
fn per_point_tolerance_keeps_noisier_far_points() {
    // A ground plane y = 1.5 seen from 2 to 40 m, noise σ = 0.5 % of the depth.
    let mut rng = Pcg64::seed_from_u64(4);
    let truth = Plane::new(Vector3::new(0.0, -1.0, 0.0), 1.5).unwrap();
    let mut pts = Vec::new();
    let mut tol = Vec::new();
    for _ in 0..4000 {
        let z: f64 = rng.random_range(2.0..40.0);
        let x: f64 = rng.random_range(-10.0..10.0);
        pts.push(Vector3::new(x, 1.5 + 0.005 * z * gauss(&mut rng), z));
        tol.push(0.015 * z);
    }
    for _ in 0..1000 {
        pts.push(Vector3::new(rng.random_range(-10.0..10.0), rng.random_range(-5.0..1.0), rng.random_range(2.0..40.0)));
        tol.push(0.015 * pts.last().unwrap().z);
    }
    let per = ransac_plane(&pts, Tolerance::PerPoint(&tol), None, &RansacParams::default()).unwrap();
    let fixed = ransac_plane(&pts, Tolerance::Fixed(0.03), None, &RansacParams::default()).unwrap();
    let recall =
        |r: &planeforge_core::ransac::RansacResult| r.inliers.iter().filter(|&&i| i < 4000).count() as f64 / 4000.0;
    assert!(recall(&per) > 0.98, "per-point recall {}", recall(&per));
    assert!(recall(&fixed) < 0.6, "fixed recall {}", recall(&fixed));
    assert!(angle_deg(&per.plane, &truth) < 0.1, "{}°", angle_deg(&per.plane, &truth));
    assert!(offset_err(&per.plane, &truth) < 0.01);
}

#[test]
fn normals_that_disagree_make_outliers() {
    // Floor z = 5 (normals along −z) and a wall x = 0 whose points lie within 1 cm of the floor's
    // height: by distance alone the wall strip belongs to the floor, by normal it does not.
    let mut rng = Pcg64::seed_from_u64(5);
    let mut pts = Vec::new();
    let mut normals = Vec::new();
    for _ in 0..2000 {
        pts.push(Vector3::new(rng.random_range(0.0..4.0), rng.random_range(-2.0..2.0), 5.0 + 0.003 * gauss(&mut rng)));
        normals.push(Vector3::new(0.02 * gauss(&mut rng), 0.02 * gauss(&mut rng), -1.0));
    }
    for _ in 0..500 {
        pts.push(Vector3::new(0.002 * gauss(&mut rng), rng.random_range(-2.0..2.0), rng.random_range(4.99..5.01)));
        normals.push(Vector3::new(1.0, 0.0, 0.0));
    }
    // Some floor points with unknown normals (zero vectors) still count.
    normals[0] = Vector3::zeros();
    normals[1] = Vector3::new(f64::NAN, 0.0, 0.0);
    let with = ransac_plane(&pts, Tolerance::Fixed(0.02), Some(&normals), &RansacParams::default()).unwrap();
    let without = ransac_plane(&pts, Tolerance::Fixed(0.02), None, &RansacParams::default()).unwrap();
    let wall_in = |r: &planeforge_core::ransac::RansacResult| r.inliers.iter().filter(|&&i| i >= 2000).count();
    assert_eq!(wall_in(&with), 0);
    assert!(wall_in(&without) > 400, "{}", wall_in(&without));
    assert!(with.inliers.contains(&0) && with.inliers.contains(&1));
    assert!(with.plane.n.z.abs() > 0.9999);
}

#[test]
fn bad_input_fails_cleanly() {
    let params = RansacParams::default();
    let few = vec![Vector3::new(0.0, 0.0, 1.0), Vector3::new(1.0, 0.0, 1.0)];
    assert!(ransac_plane(&few, Tolerance::Fixed(0.02), None, &params).is_none());
    let line: Vec<_> = (0..100).map(|i| Vector3::new(i as f64, 2.0 * i as f64, 1.0)).collect();
    assert!(ransac_plane(&line, Tolerance::Fixed(0.02), None, &params).is_none());
    assert!(least_squares_plane(&line).is_none());
    let nan = vec![Vector3::new(f64::NAN, 0.0, 0.0); 50];
    assert!(ransac_plane(&nan, Tolerance::Fixed(0.02), None, &params).is_none());
    let pts = cloud(&tilted(), 500, 0, 0.001, 3.0, 6);
    assert!(ransac_plane(&pts, Tolerance::PerPoint(&[0.01; 10]), None, &params).is_none());
    assert!(ransac_plane(&pts, Tolerance::Fixed(0.02), Some(&pts[..10]), &params).is_none());
    // NaN points and NaN tolerances mixed into a good set: never inliers, the plane is still found.
    let mut mixed = pts.clone();
    let mut tol = vec![0.01; mixed.len()];
    for k in 0..100 {
        mixed.push(Vector3::new(f64::NAN, k as f64, f64::INFINITY));
        tol.push(0.01);
    }
    tol[3] = f64::NAN;
    tol[4] = -1.0;
    let r = ransac_plane(&mixed, Tolerance::PerPoint(&tol), None, &params).unwrap();
    assert!(r.inliers.iter().all(|&i| (i as usize) < 500 && i != 3 && i != 4));
    assert!(angle_deg(&r.plane, &tilted()) < 0.05);
    assert!(r.rms.is_finite());
}

#[test]
fn least_squares_recovers_exact_planes() {
    let truth = tilted();
    let pts = cloud(&truth, 50, 0, 0.0, 2.0, 7);
    let p = least_squares_plane(&pts).unwrap();
    assert!(angle_deg(&p, &truth) < 1e-9);
    assert!(offset_err(&p, &truth) < 1e-9);
    assert!(p.d >= 0.0);
    // Far from the origin (world coordinates of a street): still exact.
    let far = Plane::new(Vector3::new(0.0, 0.0, 1.0), -1.0e4).unwrap();
    let pts = cloud(&far, 50, 0, 0.0, 2.0, 8);
    let p = least_squares_plane(&pts).unwrap();
    assert!(angle_deg(&p, &far) < 1e-7 && offset_err(&p, &far) < 1e-6);
    assert!(least_squares_plane(&pts[..2]).is_none());
}

#[test]
fn several_frames_refine_one_plane() {
    let truth = tilted();
    let a = cloud(&truth, 300, 0, 0.01, 4.0, 9);
    let b = cloud(&truth, 300, 0, 0.01, 4.0, 10);
    let both: Vec<_> = a.iter().chain(&b).copied().collect();
    let multi = least_squares_plane_multi(&[&a, &b]).unwrap();
    let single = least_squares_plane(&both).unwrap();
    assert!(angle_deg(&multi, &single) < 1e-9 && offset_err(&multi, &single) < 1e-9);
    assert!(angle_deg(&multi, &truth) < 0.1);
    let mut ma = PointMoments::default();
    a.iter().for_each(|p| ma.add(p));
    let mut mb = PointMoments::default();
    b.iter().for_each(|p| mb.add(p));
    ma.merge(&mb);
    let merged = ma.plane().unwrap();
    assert!(angle_deg(&merged, &truth) < 0.1);
    let msd = ma.mean_squared_distance(&truth).unwrap();
    assert!((msd.sqrt() - 0.01).abs() < 0.002, "rms {}", msd.sqrt());
}

#[test]
fn confidence_bound_matches_the_formula() {
    // log(1 − 0.99) / log(1 − 0.5³) = 34.49.
    assert!((iterations_needed(0.5, 0.99) - 34.4878).abs() < 1e-3);
    assert_eq!(iterations_needed(1.0, 0.99), 1.0);
    assert!(iterations_needed(0.0, 0.99).is_infinite());
}
