//! The car camera: COLMAP intrinsics like a real rig and the per-pixel ray table. Pixel (c, r)
//! shows the ray through its centre (c + 0.5, r + 0.5), unprojected through the camera model,
//! so lens distortion of SIMPLE_RADIAL cameras is in the rendered images and maps alike.
use crate::error::{Error, Result};
use nalgebra::{Vector2, Vector3};
use planeforge_colmap::{Camera, CameraModel};

/// Lens model of the synthetic camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Lens {
    Pinhole,
    /// COLMAP SIMPLE_RADIAL with radial coefficient k (negative = barrel).
    SimpleRadial {
        k: f64,
    },
}

/// Intrinsics and the ray of every pixel.
pub struct Rig {
    pub camera: Camera,
    pub width: usize,
    pub height: usize,
    pub focal: f64,
    /// Camera-frame rays (x, y, 1), row-major.
    pub rays: Vec<Vector3<f64>>,
}

/// COLMAP camera for the synthetic rig: focal `focal` px, principal point a little off centre
/// as calibrated rigs have.
pub fn camera(width: usize, height: usize, focal: f64, lens: Lens) -> Camera {
    let cx = width as f64 * 0.5021;
    let cy = height as f64 * 0.4987;
    let (model, params) = match lens {
        Lens::Pinhole => (CameraModel::Pinhole, vec![focal, focal * 1.0004, cx, cy]),
        Lens::SimpleRadial { k } => (CameraModel::SimpleRadial, vec![focal, cx, cy, k]),
    };
    Camera { id: 1, model, width: width as u64, height: height as u64, params }
}

impl Rig {
    pub fn new(width: usize, height: usize, focal: f64, lens: Lens) -> Result<Rig> {
        if width < 8 || height < 8 || width > 16384 || height > 16384 {
            return Err(Error::Invalid(format!("image size {width}×{height} must be between 8 and 16384 pixels")));
        }
        if !(focal > 1.0 && focal.is_finite()) {
            return Err(Error::Invalid(format!("focal length {focal} px must be a positive number")));
        }
        let camera = camera(width, height, focal, lens);
        let mut rays = Vec::with_capacity(width * height);
        for r in 0..height {
            for c in 0..width {
                let ray = camera.unproject(&Vector2::new(c as f64 + 0.5, r as f64 + 0.5))?;
                rays.push(ray);
            }
        }
        Ok(Rig { camera, width, height, focal, rays })
    }
}
