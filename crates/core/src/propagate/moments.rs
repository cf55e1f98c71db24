//! Weighted first and second moments of 3-D points and of their surface normals, so that a plane
//! can be refitted over many frames without keeping their points.
//!
//! The fit minimises Σ wᵢ (n·xᵢ + d)² + Σ vⱼ |n − nⱼ|² over unit n: point-to-plane distances
//! weighted by the inverse depth variance, plus agreement with the map normals weighted by the
//! inverse normal variance. Near n ≈ nⱼ, |n − nⱼ|² ≈ nᵀ(I − nⱼnⱼᵀ)n, so the whole cost is the
//! quadratic form nᵀ(S + V·I − N)n (S: weighted scatter of the points, N = Σ vⱼ nⱼnⱼᵀ, V = Σ vⱼ)
//! and n is its smallest eigenvector; d puts the plane through the weighted centroid. Depth alone
//! leaves a narrow strip (a kerb face, a window reveal) free to turn about its long axis; the
//! normals fix that turn, while for a wide plane the points dominate. Sums are kept relative to a
//! fixed origin near the points to avoid cancellation.
use crate::plane::Plane;
use nalgebra::{Matrix3, SymmetricEigen, Vector3};

#[derive(Clone, Debug, PartialEq)]
pub struct Moments {
    origin: Vector3<f64>,
    /// Number of points added (unweighted).
    pub count: u64,
    w: f64,
    s: Vector3<f64>,
    ss: Matrix3<f64>,
    /// Σ v·n·nᵀ and Σ v of the normals added.
    nn: Matrix3<f64>,
    v: f64,
}

impl Moments {
    pub fn new(origin: Vector3<f64>) -> Moments {
        Moments { origin, count: 0, w: 0.0, s: Vector3::zeros(), ss: Matrix3::zeros(), nn: Matrix3::zeros(), v: 0.0 }
    }

    pub fn origin(&self) -> Vector3<f64> {
        self.origin
    }

    #[inline]
    pub fn add(&mut self, p: &Vector3<f64>, weight: f64) {
        let q = p - self.origin;
        self.count += 1;
        self.w += weight;
        self.s += weight * q;
        self.ss += weight * q * q.transpose();
    }

    /// Adds a surface normal (any orientation) with weight `weight` (1/variance in rad⁻²).
    #[inline]
    pub fn add_normal(&mut self, n: &Vector3<f64>, weight: f64) {
        let len2 = n.norm_squared();
        if !(len2 > 0.25 && len2.is_finite()) {
            return;
        }
        self.nn += (weight / len2) * n * n.transpose();
        self.v += weight;
    }

    /// Adds another set of moments (any origin).
    pub fn merge(&mut self, other: &Moments) {
        let delta = other.origin - self.origin;
        self.count += other.count;
        self.ss +=
            other.ss + other.s * delta.transpose() + delta * other.s.transpose() + other.w * delta * delta.transpose();
        self.s += other.s + other.w * delta;
        self.w += other.w;
        self.nn += other.nn;
        self.v += other.v;
    }

    /// The weighted least-squares plane; None with fewer than 3 points or a degenerate spread.
    pub fn plane(&self) -> Option<Plane> {
        if self.count < 3 || !(self.w > 0.0) {
            return None;
        }
        let mean = self.s / self.w;
        let scatter = self.ss - self.w * mean * mean.transpose();
        let m = scatter + Matrix3::identity() * self.v - self.nn;
        let eig = SymmetricEigen::new(m);
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        let (l0, l1) = (eig.eigenvalues[order[0]], eig.eigenvalues[order[1]]);
        if !(l1 > 0.0) || !(l0 <= 0.5 * l1) {
            return None;
        }
        let n: Vector3<f64> = eig.eigenvectors.column(order[0]).into_owned();
        let c = mean + self.origin;
        Plane::new(n, -n.dot(&c))
    }

    /// Weighted centroid.
    pub fn centroid(&self) -> Option<Vector3<f64>> {
        (self.w > 0.0).then(|| self.s / self.w + self.origin)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merged_moments_fit_the_plane_of_all_points() {
        let plane = Plane::new(Vector3::new(0.2, -0.9, 0.3), 4.0).expect("plane");
        let (u, v) = super::super::extent::basis(&plane.n);
        let x0 = -plane.d * plane.n.into_inner();
        let mut a = Moments::new(x0 + 100.0 * u);
        let mut b = Moments::new(Vector3::new(-50.0, 3.0, 7.0));
        let mut all = Moments::new(Vector3::zeros());
        for i in 0..400 {
            let (s, t) = ((i % 20) as f64 * 0.7, (i / 20) as f64 * 0.45);
            let p = x0 + s * u + t * v;
            let w = 1.0 + (i % 3) as f64;
            if i % 2 == 0 {
                a.add(&p, w);
            } else {
                b.add(&p, w);
            }
            all.add(&p, w);
        }
        a.merge(&b);
        assert_eq!(a.count, 400);
        for m in [&a, &all] {
            let p = m.plane().expect("fit").facing_origin();
            let q = plane.facing_origin();
            assert!((p.n.into_inner() - q.n.into_inner()).norm() < 1e-9, "normal {:?}", p.n);
            assert!((p.d - q.d).abs() < 1e-9, "offset {}", p.d);
        }
    }

    #[test]
    fn normals_fix_the_turn_of_a_narrow_strip() {
        // Points along a line (x axis) with a little noise across: depth alone cannot tell the
        // plane's turn about x; normals pointing along +y (with 5° noise) can.
        let mut m = Moments::new(Vector3::zeros());
        for i in 0..200 {
            let t = i as f64 * 0.01;
            let wobble = if i % 2 == 0 { 0.002 } else { -0.002 };
            m.add(&Vector3::new(t, 0.0, wobble), 1.0);
            let a = (5.0f64).to_radians() * if i % 3 == 0 { 1.0 } else { -0.5 };
            m.add_normal(&Vector3::new(0.0, a.cos(), a.sin()), 1.0 / (0.17f64 * 0.17));
        }
        let p = m.plane().expect("plane");
        let err = p.n.dot(&Vector3::y()).abs().acos().to_degrees();
        assert!(err < 1.0, "normal off by {err}°");
    }

    #[test]
    fn collinear_points_give_no_plane() {
        let mut m = Moments::new(Vector3::zeros());
        for i in 0..10 {
            m.add(&Vector3::new(i as f64, 2.0 * i as f64, 1.0), 1.0);
        }
        assert!(m.plane().is_none());
    }
}
