//! Sparse reconstruction: cameras, images, points3D, read from and written to text or binary.
use crate::{camera::Camera, error::Result, pose::Pose};
use nalgebra::{Vector2, Vector3};
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Clone, Debug, PartialEq)]
pub struct Point2D {
    pub xy: Vector2<f64>,
    /// None where COLMAP stores -1 (text) or u64::MAX (binary).
    pub point3d_id: Option<u64>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub id: u32,
    pub cam_from_world: Pose,
    pub camera_id: u32,
    pub name: String,
    pub points2d: Vec<Point2D>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TrackElement {
    pub image_id: u32,
    pub point2d_idx: u32,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Point3D {
    pub id: u64,
    pub xyz: Vector3<f64>,
    pub rgb: [u8; 3],
    pub error: f64,
    pub track: Vec<TrackElement>,
}

/// One sparse model. Maps are ordered by id so writes are deterministic.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Reconstruction {
    pub cameras: BTreeMap<u32, Camera>,
    pub images: BTreeMap<u32, Image>,
    pub points3d: BTreeMap<u64, Point3D>,
}

impl Reconstruction {
    /// Reads a model directory, binary when all three `.bin` exist, else text.
    pub fn read(dir: &Path) -> Result<Reconstruction> {
        todo!("{}", dir.display())
    }
    pub fn read_text(dir: &Path) -> Result<Reconstruction> {
        todo!("{}", dir.display())
    }
    pub fn read_binary(dir: &Path) -> Result<Reconstruction> {
        todo!("{}", dir.display())
    }
    /// Writes cameras/images/points3D `.txt` into `dir` (created if missing), atomically per file.
    pub fn write_text(&self, dir: &Path) -> Result<()> {
        todo!("{}", dir.display())
    }
    /// Writes cameras/images/points3D `.bin` into `dir` (created if missing), atomically per file.
    pub fn write_binary(&self, dir: &Path) -> Result<()> {
        todo!("{}", dir.display())
    }
    pub fn num_observations(&self) -> usize {
        self.points3d.values().map(|p| p.track.len()).sum()
    }
    pub fn mean_track_length(&self) -> f64 {
        if self.points3d.is_empty() {
            0.0
        } else {
            self.num_observations() as f64 / self.points3d.len() as f64
        }
    }
    pub fn mean_reprojection_error(&self) -> f64 {
        if self.points3d.is_empty() {
            0.0
        } else {
            self.points3d.values().map(|p| p.error).sum::<f64>() / self.points3d.len() as f64
        }
    }
}
