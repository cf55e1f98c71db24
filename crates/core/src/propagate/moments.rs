//! Weighted first and second moments of 3-D points, so that a plane can be refitted over many
//! frames without keeping their points: the least-squares plane is the weighted centroid and the
//! smallest eigenvector of the weighted covariance. Sums are kept relative to a fixed origin near
//! the points to avoid cancellation.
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
}

impl Moments {
    pub fn new(origin: Vector3<f64>) -> Moments {
        Moments { origin, count: 0, w: 0.0, s: Vector3::zeros(), ss: Matrix3::zeros() }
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

    /// Adds another set of moments (any origin).
    pub fn merge(&mut self, other: &Moments) {
        let delta = other.origin - self.origin;
        self.count += other.count;
        self.ss +=
            other.ss + other.s * delta.transpose() + delta * other.s.transpose() + other.w * delta * delta.transpose();
        self.s += other.s + other.w * delta;
        self.w += other.w;
    }

    /// The weighted least-squares plane; None with fewer than 3 points or a degenerate spread.
    pub fn plane(&self) -> Option<Plane> {
        if self.count < 3 || !(self.w > 0.0) {
            return None;
        }
        let mean = self.s / self.w;
        let cov = self.ss / self.w - mean * mean.transpose();
        let eig = SymmetricEigen::new(cov);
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
    fn collinear_points_give_no_plane() {
        let mut m = Moments::new(Vector3::zeros());
        for i in 0..10 {
            m.add(&Vector3::new(i as f64, 2.0 * i as f64, 1.0), 1.0);
        }
        assert!(m.plane().is_none());
    }
}
