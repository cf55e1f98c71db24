//! Camera models 0-17 as COLMAP numbers them; projection and unprojection for 0-10.
use crate::error::Result;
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

impl CameraModel {
    pub fn from_id(id: i32) -> Option<CameraModel> {
        todo!("{id}")
    }
    pub fn id(self) -> i32 {
        todo!()
    }
    pub fn from_name(name: &str) -> Option<CameraModel> {
        todo!("{name}")
    }
    pub fn name(self) -> &'static str {
        todo!()
    }
    pub fn num_params(self) -> usize {
        todo!()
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

impl Camera {
    /// Camera-frame point → pixel (sparse-model convention, centre of pixel (c, r) at (c+0.5, r+0.5)).
    pub fn project(&self, x_cam: &Vector3<f64>) -> Result<Vector2<f64>> {
        todo!("{x_cam}")
    }
    /// Pixel → ray (x, y, 1) in the camera frame (z = 1, so depth·ray is the point at z-depth `depth`).
    pub fn unproject(&self, pixel: &Vector2<f64>) -> Result<Vector3<f64>> {
        todo!("{pixel}")
    }
    /// (fx, fy, cx, cy) for every model that has them.
    pub fn focal_principal(&self) -> Result<(f64, f64, f64, f64)> {
        todo!()
    }
    /// The same camera for an image scaled to `width`×`height` (dense maps smaller than the image).
    pub fn scaled_to(&self, width: u64, height: u64) -> Camera {
        todo!("{width}{height}")
    }
}
