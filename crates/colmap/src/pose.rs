use nalgebra::{Matrix3, Point3, UnitQuaternion, Vector3};

/// A rigid transform stored as COLMAP stores image poses: `cam_from_world`,
/// X_cam = R·X_world + t.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub rotation: UnitQuaternion<f64>,
    pub translation: Vector3<f64>,
}

impl Pose {
    pub fn identity() -> Self {
        Pose { rotation: UnitQuaternion::identity(), translation: Vector3::zeros() }
    }

    /// From COLMAP's file order: qw, qx, qy, qz, tx, ty, tz (the quaternion is normalised).
    ///
    /// A quaternion whose norm is already 1 to rounding is kept bit for bit, so a model read,
    /// written and read again gives identical poses.
    pub fn from_qt(q: [f64; 4], t: [f64; 3]) -> Self {
        let quat = nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]);
        let n2 = quat.norm_squared();
        let rotation = if (n2 - 1.0).abs() <= 8.0 * f64::EPSILON {
            UnitQuaternion::new_unchecked(quat)
        } else {
            UnitQuaternion::from_quaternion(quat)
        };
        Pose { rotation, translation: Vector3::new(t[0], t[1], t[2]) }
    }

    /// (qw, qx, qy, qz) in COLMAP's file order.
    pub fn qvec(&self) -> [f64; 4] {
        let q = self.rotation.quaternion();
        [q.w, q.i, q.j, q.k]
    }

    pub fn rotation_matrix(&self) -> Matrix3<f64> {
        self.rotation.to_rotation_matrix().into_inner()
    }

    /// World point → camera frame.
    pub fn transform(&self, x_world: &Point3<f64>) -> Point3<f64> {
        self.rotation * x_world + self.translation
    }

    /// Camera centre in the world frame, C = −Rᵀt.
    pub fn center(&self) -> Point3<f64> {
        Point3::from(-(self.rotation.inverse() * self.translation))
    }

    pub fn inverse(&self) -> Pose {
        let r = self.rotation.inverse();
        Pose { rotation: r, translation: -(r * self.translation) }
    }

    /// `self ∘ other`: apply `other` first.
    pub fn compose(&self, other: &Pose) -> Pose {
        Pose {
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }
}
