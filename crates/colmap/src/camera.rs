//! Camera models 0-17 as COLMAP numbers them; projection and unprojection for 0-10.
//!
//! Pixel convention: the sparse-model one. The image's upper-left corner is (0, 0), so the centre
//! of pixel (c, r) is (c + 0.5, r + 0.5) and the lower-right centre is (W − 0.5, H − 0.5). Keypoints
//! in images.{bin,txt} and the principal point use it. COLMAP's dense fusion back-projects integer
//! (col, row) without the +0.5; callers comparing with fused clouds add the half pixel themselves.
//!
//! Camera frame: +x right, +y down, +z forward. `unproject` returns the ray scaled to z = 1, so a
//! z-depth `d` gives the point `d · ray`.
use crate::distortion;
use crate::error::{Error, Result};
use nalgebra::{Vector2, Vector3};

/// COLMAP camera model ids. Ids ≥ 11 load and write, but projection reports
/// `Error::UnsupportedModel`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CameraModel {
    SimplePinhole,
    Pinhole,
    SimpleRadial,
    Radial,
    OpenCv,
    OpenCvFisheye,
    FullOpenCv,
    Fov,
    SimpleRadialFisheye,
    RadialFisheye,
    ThinPrismFisheye,
    RadTanThinPrismFisheye,
    SimpleDivision,
    Division,
    SimpleFisheye,
    Fisheye,
    Eucm,
    Equirectangular,
}

/// (model, id, name, number of parameters), in id order.
const TABLE: [(CameraModel, i32, &str, usize); 18] = [
    (CameraModel::SimplePinhole, 0, "SIMPLE_PINHOLE", 3),
    (CameraModel::Pinhole, 1, "PINHOLE", 4),
    (CameraModel::SimpleRadial, 2, "SIMPLE_RADIAL", 4),
    (CameraModel::Radial, 3, "RADIAL", 5),
    (CameraModel::OpenCv, 4, "OPENCV", 8),
    (CameraModel::OpenCvFisheye, 5, "OPENCV_FISHEYE", 8),
    (CameraModel::FullOpenCv, 6, "FULL_OPENCV", 12),
    (CameraModel::Fov, 7, "FOV", 5),
    (CameraModel::SimpleRadialFisheye, 8, "SIMPLE_RADIAL_FISHEYE", 4),
    (CameraModel::RadialFisheye, 9, "RADIAL_FISHEYE", 5),
    (CameraModel::ThinPrismFisheye, 10, "THIN_PRISM_FISHEYE", 12),
    (CameraModel::RadTanThinPrismFisheye, 11, "RAD_TAN_THIN_PRISM_FISHEYE", 16),
    (CameraModel::SimpleDivision, 12, "SIMPLE_DIVISION", 4),
    (CameraModel::Division, 13, "DIVISION", 5),
    (CameraModel::SimpleFisheye, 14, "SIMPLE_FISHEYE", 3),
    (CameraModel::Fisheye, 15, "FISHEYE", 4),
    (CameraModel::Eucm, 16, "EUCM", 6),
    (CameraModel::Equirectangular, 17, "EQUIRECTANGULAR", 2),
];

impl CameraModel {
    /// Every model, in id order.
    pub const ALL: [CameraModel; 18] = {
        let mut all = [CameraModel::SimplePinhole; 18];
        let mut i = 0;
        while i < 18 {
            all[i] = TABLE[i].0;
            i += 1;
        }
        all
    };

    pub fn from_id(id: i32) -> Option<CameraModel> {
        usize::try_from(id).ok().and_then(|i| TABLE.get(i)).map(|e| e.0)
    }
    pub fn id(self) -> i32 {
        TABLE[self as usize].1
    }
    pub fn from_name(name: &str) -> Option<CameraModel> {
        TABLE.iter().find(|e| e.2 == name).map(|e| e.0)
    }
    pub fn name(self) -> &'static str {
        TABLE[self as usize].2
    }
    pub fn num_params(self) -> usize {
        TABLE[self as usize].3
    }
    /// Models with one focal length `f` (params start `f, cx, cy`).
    pub fn has_single_focal(self) -> bool {
        use CameraModel::*;
        matches!(
            self,
            SimplePinhole
                | SimpleRadial
                | Radial
                | SimpleRadialFisheye
                | RadialFisheye
                | SimpleDivision
                | SimpleFisheye
        )
    }
    /// Whether `project`/`unproject` are implemented (ids 0-10).
    pub fn supports_projection(self) -> bool {
        self.id() <= 10
    }
}

impl std::fmt::Display for CameraModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A camera as stored in cameras.{bin,txt}.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    pub id: u32,
    pub model: CameraModel,
    pub width: u64,
    pub height: u64,
    pub params: Vec<f64>,
}

/// Focal lengths, principal point and the model's remaining parameters.
struct Intrinsics<'a> {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    extra: &'a [f64],
}

impl Camera {
    fn intrinsics(&self) -> Result<Intrinsics<'_>> {
        let n = self.model.num_params();
        if self.params.len() != n {
            return Err(Error::Invalid(format!(
                "camera {}: model {} needs {n} parameters, has {}",
                self.id,
                self.model,
                self.params.len()
            )));
        }
        let p = &self.params;
        if self.model == CameraModel::Equirectangular {
            return Err(Error::Invalid(format!(
                "camera {}: EQUIRECTANGULAR is not a perspective camera and has no focal length",
                self.id
            )));
        }
        Ok(if self.model.has_single_focal() {
            Intrinsics { fx: p[0], fy: p[0], cx: p[1], cy: p[2], extra: &p[3..] }
        } else {
            Intrinsics { fx: p[0], fy: p[1], cx: p[2], cy: p[3], extra: &p[4..] }
        })
    }

    fn projection_intrinsics(&self) -> Result<Intrinsics<'_>> {
        if !self.model.supports_projection() {
            return Err(Error::UnsupportedModel(self.model.name().to_string()));
        }
        let k = self.intrinsics()?;
        if !(k.fx.is_finite() && k.fy.is_finite() && k.fx != 0.0 && k.fy != 0.0) {
            return Err(Error::Invalid(format!("camera {}: focal length must be finite and non-zero", self.id)));
        }
        Ok(k)
    }

    /// Camera-frame point → pixel (sparse-model convention, centre of pixel (c, r) at (c+0.5, r+0.5)).
    pub fn project(&self, x_cam: &Vector3<f64>) -> Result<Vector2<f64>> {
        let k = self.projection_intrinsics()?;
        if x_cam.z.is_nan() || x_cam.z < f64::EPSILON || !x_cam.x.is_finite() || !x_cam.y.is_finite() {
            return Err(Error::Invalid(format!(
                "point ({}, {}, {}) is not in front of camera {}",
                x_cam.x, x_cam.y, x_cam.z, self.id
            )));
        }
        let (u, v) = (x_cam.x / x_cam.z, x_cam.y / x_cam.z);
        let [xd, yd] = distortion::distort(self.model, k.extra, [u, v]);
        Ok(Vector2::new(k.fx * xd + k.cx, k.fy * yd + k.cy))
    }

    /// Pixel → ray (x, y, 1) in the camera frame (z = 1, so depth·ray is the point at z-depth `depth`).
    pub fn unproject(&self, pixel: &Vector2<f64>) -> Result<Vector3<f64>> {
        let k = self.projection_intrinsics()?;
        if !pixel.x.is_finite() || !pixel.y.is_finite() {
            return Err(Error::Invalid(format!("pixel ({}, {}) is not finite", pixel.x, pixel.y)));
        }
        let xd = [(pixel.x - k.cx) / k.fx, (pixel.y - k.cy) / k.fy];
        // Solve to 1e-9 px so a round trip is far inside the 1e-6 px promise.
        let tol = 1e-9 / k.fx.abs().max(k.fy.abs());
        match distortion::undistort(self.model, k.extra, xd, tol) {
            Some([x, y]) => Ok(Vector3::new(x, y, 1.0)),
            None => Err(Error::Invalid(format!(
                "pixel ({}, {}) is outside the valid domain of camera {} ({}): undistortion did not converge",
                pixel.x, pixel.y, self.id, self.model
            ))),
        }
    }

    /// (fx, fy, cx, cy) for every model that has them.
    pub fn focal_principal(&self) -> Result<(f64, f64, f64, f64)> {
        let k = self.intrinsics()?;
        Ok((k.fx, k.fy, k.cx, k.cy))
    }

    /// The same camera for an image scaled to `width`×`height` (dense maps smaller than the image).
    ///
    /// Focal lengths and principal point scale by (width / self.width, height / self.height), as
    /// COLMAP's fusion does; with the corner-origin pixel convention no half-pixel shift is needed.
    /// Single-focal models use the mean of the two factors. Distortion parameters act on normalised
    /// coordinates and stay as they are.
    pub fn scaled_to(&self, width: u64, height: u64) -> Camera {
        let mut out = self.clone();
        out.width = width;
        out.height = height;
        if self.width == 0 || self.height == 0 || self.params.len() != self.model.num_params() {
            return out;
        }
        let sx = width as f64 / self.width as f64;
        let sy = height as f64 / self.height as f64;
        let p = &mut out.params;
        if self.model == CameraModel::Equirectangular {
            p[0] *= sx;
            p[1] *= sy;
        } else if self.model.has_single_focal() {
            p[0] *= 0.5 * (sx + sy);
            p[1] *= sx;
            p[2] *= sy;
        } else {
            p[0] *= sx;
            p[1] *= sy;
            p[2] *= sx;
            p[3] *= sy;
        }
        out
    }
}
