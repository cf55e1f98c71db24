//! Sparse reconstruction: cameras, images, points3D, read from and written to text or binary.
use crate::error::{Error, Result};
use crate::{binary, camera::Camera, fsio, pose::Pose, text};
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
    ///
    /// `rigs.*` and `frames.*` (COLMAP ≥ 3.12) are ignored: their writers still store the composed
    /// `cam_from_world` in the images file.
    pub fn read(dir: &Path) -> Result<Reconstruction> {
        match model_format(dir) {
            Some(Format::Binary) => Reconstruction::read_binary(dir),
            Some(Format::Text) => Reconstruction::read_text(dir),
            None => Err(Error::Invalid(format!(
                "{}: no COLMAP model: expected cameras, images and points3D as .bin or .txt",
                dir.display()
            ))),
        }
    }
    pub fn read_text(dir: &Path) -> Result<Reconstruction> {
        let (c, i, p) = (dir.join("cameras.txt"), dir.join("images.txt"), dir.join("points3D.txt"));
        let rec = Reconstruction {
            cameras: text::parse_cameras_text(&fsio::read_text(&c)?, &c)?,
            images: text::parse_images_text(&fsio::read_text(&i)?, &i)?,
            points3d: text::parse_points3d_text(&fsio::read_text(&p)?, &p)?,
        };
        rec.validate(&i, &p)?;
        Ok(rec)
    }
    pub fn read_binary(dir: &Path) -> Result<Reconstruction> {
        let (c, i, p) = (dir.join("cameras.bin"), dir.join("images.bin"), dir.join("points3D.bin"));
        let rec = Reconstruction {
            cameras: binary::parse_cameras_binary(&fsio::read(&c)?, &c)?,
            images: binary::parse_images_binary(&fsio::read(&i)?, &i)?,
            points3d: binary::parse_points3d_binary(&fsio::read(&p)?, &p)?,
        };
        rec.validate(&i, &p)?;
        Ok(rec)
    }
    /// Writes cameras/images/points3D `.txt` into `dir` (created if missing), atomically per file.
    pub fn write_text(&self, dir: &Path) -> Result<()> {
        // Format everything first so a value that cannot be written leaves the directory untouched.
        let c = text::cameras_to_text(&self.cameras)?;
        let i = text::images_to_text(&self.images)?;
        let p = text::points3d_to_text(&self.points3d)?;
        fsio::create_dir(dir)?;
        fsio::write_atomic(&dir.join("cameras.txt"), c.as_bytes())?;
        fsio::write_atomic(&dir.join("images.txt"), i.as_bytes())?;
        fsio::write_atomic(&dir.join("points3D.txt"), p.as_bytes())
    }
    /// Writes cameras/images/points3D `.bin` into `dir` (created if missing), atomically per file.
    pub fn write_binary(&self, dir: &Path) -> Result<()> {
        let c = binary::cameras_to_binary(&self.cameras)?;
        let i = binary::images_to_binary(&self.images)?;
        let p = binary::points3d_to_binary(&self.points3d)?;
        fsio::create_dir(dir)?;
        fsio::write_atomic(&dir.join("cameras.bin"), &c)?;
        fsio::write_atomic(&dir.join("images.bin"), &i)?;
        fsio::write_atomic(&dir.join("points3D.bin"), &p)
    }

    /// Cross-file references: every image's camera exists, every track element names an existing
    /// image and keypoint. Errors name the file holding the dangling reference.
    pub fn validate(&self, images_path: &Path, points_path: &Path) -> Result<()> {
        for im in self.images.values() {
            if !self.cameras.contains_key(&im.camera_id) {
                return Err(Error::Invalid(format!(
                    "{}: image {} ({}) refers to camera {}, which is not in the cameras file",
                    images_path.display(),
                    im.id,
                    im.name,
                    im.camera_id
                )));
            }
        }
        for p in self.points3d.values() {
            for t in &p.track {
                let ok = self.images.get(&t.image_id).is_some_and(|im| (t.point2d_idx as usize) < im.points2d.len());
                if !ok {
                    return Err(Error::Invalid(format!(
                        "{}: point {} has track element (image {}, keypoint {}) that is not in the images file",
                        points_path.display(),
                        p.id,
                        t.image_id,
                        t.point2d_idx
                    )));
                }
            }
        }
        Ok(())
    }

    /// Number of 2-D keypoints over all images (with or without a 3-D point).
    pub fn num_points2d(&self) -> usize {
        self.images.values().map(|i| i.points2d.len()).sum()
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

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Binary,
    Text,
}

/// Which complete model `dir` holds: binary when all three `.bin` exist, else text when all three
/// `.txt` exist.
pub fn model_format(dir: &Path) -> Option<Format> {
    let all = |ext: &str| ["cameras", "images", "points3D"].iter().all(|n| dir.join(format!("{n}.{ext}")).is_file());
    if all("bin") {
        Some(Format::Binary)
    } else if all("txt") {
        Some(Format::Text)
    } else {
        None
    }
}
