//! Lens distortion of camera models 0-10 in normalised coordinates, and its inverse.
//!
//! `distort` maps normalised coordinates (X/Z, Y/Z) to the distorted coordinates that the focal
//! lengths and principal point turn into pixels. Fisheye models (5, 8, 9, 10) first map to
//! equidistant coordinates (θ = atan r along the same direction); their polynomial then acts on
//! those, as in current COLMAP (3.8 wrote the same maths as a correction of (u, v)).
//!
//! `undistort` inverts it: FOV in closed form, the others by Newton's method on F(x) = x0,
//! starting at x0, with a trust-region clamp on the step (radius max(0.1·‖x‖, 0.1)) and a central
//! difference Jacobian. A result is returned only when ‖F(x) − x0‖ is within the requested
//! tolerance, so a pixel outside the model's valid domain is an error rather than a wrong ray.
use crate::camera::CameraModel;

type P2 = [f64; 2];

fn norm(p: P2) -> f64 {
    p[0].hypot(p[1])
}

fn is_fisheye(model: CameraModel) -> bool {
    use CameraModel::*;
    matches!(model, OpenCvFisheye | SimpleRadialFisheye | RadialFisheye | ThinPrismFisheye)
}

/// The distortion F(p) = p + d(p) in the model's own domain (normalised or equidistant).
/// `extra` has the model's parameters after focal length and principal point.
fn apply(model: CameraModel, e: &[f64], p: P2) -> P2 {
    use CameraModel::*;
    let [u, v] = p;
    let r2 = u * u + v * v;
    let get = |i: usize| e.get(i).copied().unwrap_or(0.0);
    match model {
        SimpleRadial | SimpleRadialFisheye => {
            let s = 1.0 + get(0) * r2;
            [u * s, v * s]
        }
        Radial | RadialFisheye => {
            let s = 1.0 + r2 * (get(0) + get(1) * r2);
            [u * s, v * s]
        }
        OpenCv => {
            let (k1, k2, p1, p2) = (get(0), get(1), get(2), get(3));
            let s = 1.0 + r2 * (k1 + k2 * r2);
            let uv = u * v;
            [u * s + 2.0 * p1 * uv + p2 * (r2 + 2.0 * u * u), v * s + 2.0 * p2 * uv + p1 * (r2 + 2.0 * v * v)]
        }
        FullOpenCv => {
            let (k1, k2, p1, p2, k3, k4, k5, k6) = (get(0), get(1), get(2), get(3), get(4), get(5), get(6), get(7));
            let num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
            let den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6));
            let s = num / den;
            let uv = u * v;
            [u * s + 2.0 * p1 * uv + p2 * (r2 + 2.0 * u * u), v * s + 2.0 * p2 * uv + p1 * (r2 + 2.0 * v * v)]
        }
        OpenCvFisheye => {
            let s = 1.0 + r2 * (get(0) + r2 * (get(1) + r2 * (get(2) + r2 * get(3))));
            [u * s, v * s]
        }
        ThinPrismFisheye => {
            let (k1, k2, p1, p2, k3, k4, sx1, sy1) = (get(0), get(1), get(2), get(3), get(4), get(5), get(6), get(7));
            let s = 1.0 + r2 * (k1 + r2 * (k2 + r2 * (k3 + r2 * k4)));
            let uv = u * v;
            [
                u * s + 2.0 * p1 * uv + p2 * (r2 + 2.0 * u * u) + sx1 * r2,
                v * s + 2.0 * p2 * uv + p1 * (r2 + 2.0 * v * v) + sy1 * r2,
            ]
        }
        _ => p,
    }
}

fn has_distortion(model: CameraModel) -> bool {
    use CameraModel::*;
    !matches!(model, SimplePinhole | Pinhole | SimpleFisheye | Fisheye)
}

/// Normalised → equidistant: same direction, length θ = atan r.
fn to_equidistant(p: P2) -> P2 {
    let r = norm(p);
    if r > f64::EPSILON {
        let s = r.atan() / r;
        [p[0] * s, p[1] * s]
    } else {
        p
    }
}

/// Equidistant → normalised; None beyond the forward hemisphere.
fn from_equidistant(p: P2) -> Option<P2> {
    let theta = norm(p);
    if theta.is_nan() || theta >= std::f64::consts::FRAC_PI_2 {
        return None;
    }
    if theta > f64::EPSILON {
        let s = theta.tan() / theta;
        Some([p[0] * s, p[1] * s])
    } else {
        Some(p)
    }
}

/// FOV: distorted = (u, v)·atan(2r·tan(ω/2))/(r·ω). The series branches are exact to double
/// precision within their thresholds (the dropped terms are below 1e-16 relative).
fn fov_distort(omega: f64, p: P2) -> P2 {
    let r = norm(p);
    let w2 = omega * omega;
    let factor = if omega.abs() < 1e-8 {
        1.0 + w2 / 12.0 - r * r * w2 / 3.0
    } else if r < 1e-8 {
        let t = (omega / 2.0).tan();
        2.0 * t / omega * (1.0 - 4.0 * r * r * t * t / 3.0)
    } else {
        (2.0 * r * (omega / 2.0).tan()).atan() / (r * omega)
    };
    [p[0] * factor, p[1] * factor]
}

fn fov_undistort(omega: f64, p: P2) -> Option<P2> {
    let r = norm(p);
    let w2 = omega * omega;
    let factor = if omega.abs() < 1e-8 {
        1.0 + r * r * w2 / 3.0 - w2 / 12.0
    } else if r < 1e-8 {
        omega / (2.0 * (omega / 2.0).tan()) * (1.0 + r * r * w2 / 3.0)
    } else {
        if (r * omega.abs()).is_nan() || r * omega.abs() >= std::f64::consts::FRAC_PI_2 {
            return None;
        }
        (r * omega).tan() / (2.0 * r * (omega / 2.0).tan())
    };
    let out = [p[0] * factor, p[1] * factor];
    (out[0].is_finite() && out[1].is_finite()).then_some(out)
}

/// Normalised coordinates (X/Z, Y/Z) → distorted coordinates (before focal length and principal point).
pub fn distort(model: CameraModel, extra: &[f64], p: P2) -> P2 {
    if model == CameraModel::Fov {
        return fov_distort(extra.first().copied().unwrap_or(0.0), p);
    }
    let q = if is_fisheye(model) || matches!(model, CameraModel::SimpleFisheye | CameraModel::Fisheye) {
        to_equidistant(p)
    } else {
        p
    };
    apply(model, extra, q)
}

/// Distorted coordinates → normalised coordinates, with ‖distort(result) − p‖ ≲ `tol` (in the
/// model's own domain). None outside the model's valid domain.
pub fn undistort(model: CameraModel, extra: &[f64], p: P2, tol: f64) -> Option<P2> {
    if model == CameraModel::Fov {
        return fov_undistort(extra.first().copied().unwrap_or(0.0), p);
    }
    let fisheye = is_fisheye(model) || matches!(model, CameraModel::SimpleFisheye | CameraModel::Fisheye);
    let q = if has_distortion(model) { newton(|x| apply(model, extra, x), p, tol)? } else { p };
    if fisheye {
        from_equidistant(q)
    } else {
        Some(q)
    }
}

fn newton(f: impl Fn(P2) -> P2, target: P2, tol: f64) -> Option<P2> {
    // The residual cannot fall much below rounding of the target itself.
    let tol = tol.max(8.0 * f64::EPSILON * (1.0 + norm(target)));
    let mut x = target;
    for _ in 0..100 {
        let fx = f(x);
        let r = [fx[0] - target[0], fx[1] - target[1]];
        if !(r[0].is_finite() && r[1].is_finite()) {
            return None;
        }
        if norm(r) <= tol {
            return Some(x);
        }
        let mut j = [[0.0; 2]; 2];
        for (i, xi) in x.iter().enumerate() {
            let h = 1e-6 * xi.abs().max(1e-3);
            let mut xp = x;
            let mut xm = x;
            xp[i] += h;
            xm[i] -= h;
            let (fp, fm) = (f(xp), f(xm));
            j[0][i] = (fp[0] - fm[0]) / (2.0 * h);
            j[1][i] = (fp[1] - fm[1]) / (2.0 * h);
        }
        let det = j[0][0] * j[1][1] - j[0][1] * j[1][0];
        if !(det.is_finite() && det.abs() > 1e-300) {
            return None;
        }
        let mut step = [(j[1][1] * r[0] - j[0][1] * r[1]) / det, (j[0][0] * r[1] - j[1][0] * r[0]) / det];
        let radius = (0.1 * norm(x)).max(0.1);
        let len = norm(step);
        if len > radius {
            step = [step[0] * radius / len, step[1] * radius / len];
        }
        x = [x[0] - step[0], x[1] - step[1]];
    }
    let fx = f(x);
    (norm([fx[0] - target[0], fx[1] - target[1]]) <= tol).then_some(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equidistant_mapping_inverts() {
        for p in [[0.0, 0.0], [1e-20, 0.0], [0.3, -0.2], [5.0, 7.0], [-40.0, 3.0]] {
            let q = to_equidistant(p);
            assert!(norm(q) < std::f64::consts::FRAC_PI_2);
            let back = from_equidistant(q).unwrap();
            assert!(
                (back[0] - p[0]).abs() <= 1e-12 * (1.0 + norm(p)) && (back[1] - p[1]).abs() <= 1e-12 * (1.0 + norm(p))
            );
        }
        assert_eq!(from_equidistant([2.0, 0.0]), None);
        assert_eq!(from_equidistant([f64::NAN, 0.0]), None);
    }

    #[test]
    fn fov_series_branches_meet_the_exact_formula() {
        // Just outside the thresholds the exact formula is used; just inside, the series.
        for omega in [0.9, 1e-8 * 0.99, 1e-8 * 1.01] {
            for r in [1e-8 * 0.99, 1e-8 * 1.01, 0.5] {
                let d = fov_distort(omega, [r, 0.0]);
                let back = fov_undistort(omega, d).unwrap();
                assert!((back[0] - r).abs() <= 1e-15 * (1.0 + r), "ω {omega} r {r}: {back:?}");
            }
        }
        // r·factor = atan(2r·tan(ω/2))/ω; at r = 0.8, ω = 0.9: atan(1.6·0.48306)/0.9 = 0.7310992.
        let d = fov_distort(0.9, [0.8, 0.0])[0];
        assert!((d - (1.6 * (0.45f64).tan()).atan() / 0.9).abs() < 1e-15);
        assert!((d - 0.7310992).abs() < 1e-7);
        assert_eq!(fov_undistort(0.9, [2.0, 0.0]), None);
    }

    #[test]
    fn newton_reports_failure() {
        // No solution: the map is bounded by 1.
        assert_eq!(newton(|p| [p[0].tanh(), p[1]], [1.5, 0.0], 1e-12), None);
        assert_eq!(newton(|_| [f64::NAN, 0.0], [0.1, 0.0], 1e-12), None);
        let x = newton(|p| [p[0] + 0.1 * p[0].powi(3), p[1]], [0.5, 0.25], 1e-14).unwrap();
        assert!((x[0] + 0.1 * x[0].powi(3) - 0.5).abs() < 1e-14 && x[1] == 0.25);
    }
}
