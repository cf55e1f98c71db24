//! Planes as the project names them: unit normal `n` and offset `d` with n·X + d = 0.
use nalgebra::{Point3, Unit, Vector3};
use planeforge_colmap::Pose;
use serde::{Deserialize, Serialize};

/// Global plane id, stable across a sequence.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(transparent)]
pub struct PlaneId(pub u32);

/// n·X + d = 0, in the world frame unless a name says `_cam`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    pub n: Unit<Vector3<f64>>,
    pub d: f64,
}

impl Plane {
    /// Normalises (n, d) so that n is unit; None for a zero normal.
    pub fn new(n: Vector3<f64>, d: f64) -> Option<Plane> {
        let norm = n.norm();
        if !(norm > 1e-12) || !d.is_finite() {
            return None;
        }
        Some(Plane { n: Unit::new_unchecked(n / norm), d: d / norm })
    }

    /// Signed distance of a point (positive on the side `n` points to).
    pub fn signed_distance(&self, x: &Point3<f64>) -> f64 {
        self.n.dot(&x.coords) + self.d
    }

    /// The same plane in another frame, given that frame's `cam_from_world`-style pose
    /// (X' = R·X + t): n' = R·n, d' = d − n'·t.
    pub fn transformed(&self, pose: &Pose) -> Plane {
        let n = pose.rotation * self.n.into_inner();
        Plane { n: Unit::new_unchecked(n), d: self.d - n.dot(&pose.translation) }
    }

    /// World plane → camera frame of a camera with `cam_from_world`.
    pub fn to_cam(&self, cam_from_world: &Pose) -> Plane {
        self.transformed(cam_from_world)
    }

    /// Camera-frame plane → world frame.
    pub fn to_world(&self, cam_from_world: &Pose) -> Plane {
        self.transformed(&cam_from_world.inverse())
    }

    /// Depth t along a camera-frame ray r (X = t·r) where it meets this camera-frame plane;
    /// with r = (x, y, 1) this is z-depth. None when parallel or behind.
    pub fn ray_depth(&self, ray: &Vector3<f64>) -> Option<f64> {
        let denom = self.n.dot(ray);
        if denom.abs() < 1e-12 {
            return None;
        }
        let t = -self.d / denom;
        (t > 0.0).then_some(t)
    }

    /// The plane with its offset scaled (coordinates multiplied by `s`).
    pub fn scaled(&self, s: f64) -> Plane {
        Plane { n: self.n, d: self.d * s }
    }

    /// Orientation made unique: the normal points towards the origin of its frame (d ≥ 0).
    pub fn facing_origin(&self) -> Plane {
        if self.d < 0.0 {
            Plane { n: -self.n, d: -self.d }
        } else {
            *self
        }
    }

    pub fn to_array(&self) -> [f64; 4] {
        [self.n.x, self.n.y, self.n.z, self.d]
    }
}
