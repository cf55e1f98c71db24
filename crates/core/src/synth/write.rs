//! Where a synthetic street's files go and how each is encoded. Layout of `S/`:
//!
//! ```text
//! S/planeforge.toml                          project settings (workspace "colmap", metric scale)
//! S/synth.json                               the generator settings that made S
//! S/colmap/images/000000.png …               rendered frames (8-bit RGB PNG)
//! S/colmap/sparse/0/{cameras,images,points3D}.{bin,txt}   noisy model, model units
//! S/colmap/stereo/{depth_maps,normal_maps}/000000.png.{geometric,photometric}.bin
//! S/colmap/stereo/{patch-match,fusion}.cfg
//! S/gt/planes.json  S/gt/scale.json          planes (world, metres), metres per model unit
//! S/gt/segmentation/000000.png               16-bit, plane id + 1, 0 = non-planar
//! S/gt/depth/000000.png.bin  S/gt/normal/000000.png.bin   exact maps, metres, camera frame
//! S/gt/sparse/0/…                            true metric poses, same image ids and names
//! S/labels/000000.json                       key-frame LabelMe polygons
//! ```
use crate::atomic::write_atomic;
use crate::error::{Error, Result};
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};
use std::path::{Path, PathBuf};

/// Paths inside a synthetic street folder.
#[derive(Clone, Debug)]
pub struct Layout {
    pub root: PathBuf,
}

impl Layout {
    pub fn new(root: &Path) -> Layout {
        Layout { root: root.to_path_buf() }
    }
    pub fn colmap(&self) -> PathBuf {
        self.root.join("colmap")
    }
    pub fn images(&self) -> PathBuf {
        self.colmap().join("images")
    }
    pub fn sparse(&self) -> PathBuf {
        self.colmap().join("sparse").join("0")
    }
    pub fn stereo(&self) -> PathBuf {
        self.colmap().join("stereo")
    }
    pub fn depth_map(&self, name: &str, kind: &str) -> PathBuf {
        self.stereo().join("depth_maps").join(format!("{name}.{kind}.bin"))
    }
    pub fn normal_map(&self, name: &str, kind: &str) -> PathBuf {
        self.stereo().join("normal_maps").join(format!("{name}.{kind}.bin"))
    }
    pub fn gt(&self) -> PathBuf {
        self.root.join("gt")
    }
    pub fn gt_segmentation(&self, stem: &str) -> PathBuf {
        self.gt().join("segmentation").join(format!("{stem}.png"))
    }
    pub fn gt_depth(&self, name: &str) -> PathBuf {
        self.gt().join("depth").join(format!("{name}.bin"))
    }
    pub fn gt_normal(&self, name: &str) -> PathBuf {
        self.gt().join("normal").join(format!("{name}.bin"))
    }
    pub fn gt_sparse(&self) -> PathBuf {
        self.gt().join("sparse").join("0")
    }
    pub fn labels(&self) -> PathBuf {
        self.root.join("labels")
    }
    pub fn label(&self, stem: &str) -> PathBuf {
        self.labels().join(format!("{stem}.json"))
    }

    /// Creates every folder the generator writes into.
    pub fn create_dirs(&self) -> Result<()> {
        for d in [
            self.images(),
            self.sparse(),
            self.stereo().join("depth_maps"),
            self.stereo().join("normal_maps"),
            self.gt().join("segmentation"),
            self.gt().join("depth"),
            self.gt().join("normal"),
            self.gt_sparse(),
            self.labels(),
        ] {
            std::fs::create_dir_all(&d).map_err(|e| Error::io(&d, e))?;
        }
        Ok(())
    }
}

/// Image name of frame `i`: zero-padded index, PNG.
pub fn image_name(i: usize) -> String {
    format!("{i:06}.png")
}

/// PNG bytes with fast compression (the generator writes gigabytes; size matters less).
fn png(data: &[u8], w: usize, h: usize, color: ExtendedColorType, path: &Path) -> Result<Vec<u8>> {
    let mut buf = Vec::with_capacity(data.len() / 2);
    PngEncoder::new_with_quality(&mut buf, CompressionType::Fast, FilterType::Sub)
        .write_image(data, w as u32, h as u32, color)
        .map_err(|source| Error::Image { path: path.to_path_buf(), source })?;
    Ok(buf)
}

pub fn write_rgb_png(path: &Path, rgb: &[u8], w: usize, h: usize) -> Result<()> {
    write_atomic(path, &png(rgb, w, h, ExtendedColorType::Rgb8, path)?)
}

pub fn write_u16_png(path: &Path, values: &[u16], w: usize, h: usize) -> Result<()> {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_ne_bytes()).collect();
    write_atomic(path, &png(&bytes, w, h, ExtendedColorType::L16, path)?)
}
