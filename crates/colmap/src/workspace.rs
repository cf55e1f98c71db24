//! Finding the parts of a COLMAP workspace: images, the sparse model, dense maps.
use crate::{dense::MapKind, error::Result};
use std::path::{Path, PathBuf};

/// A located workspace. `sparse_dir` is the model folder actually used.
#[derive(Clone, Debug)]
pub struct Workspace {
    pub root: PathBuf,
    pub images_dir: PathBuf,
    pub sparse_dir: PathBuf,
    /// `stereo/` if it exists.
    pub stereo_dir: Option<PathBuf>,
}

impl Workspace {
    /// Accepts a workspace root (with `sparse/` holding a model directly or `sparse/0`, `sparse/1`, …)
    /// or a model directory itself. With several models, `model` names one (e.g. "1");
    /// otherwise the one with the most registered images is used.
    pub fn discover(path: &Path, model: Option<&str>) -> Result<Workspace> {
        todo!("{}{model:?}", path.display())
    }
    /// `stereo/depth_maps/<image name>.<kind>.bin`
    pub fn depth_map_path(&self, image_name: &str, kind: MapKind) -> Option<PathBuf> {
        self.stereo_dir.as_ref().map(|s| s.join("depth_maps").join(format!("{image_name}.{}.bin", kind.as_str())))
    }
    /// `stereo/normal_maps/<image name>.<kind>.bin`
    pub fn normal_map_path(&self, image_name: &str, kind: MapKind) -> Option<PathBuf> {
        self.stereo_dir.as_ref().map(|s| s.join("normal_maps").join(format!("{image_name}.{}.bin", kind.as_str())))
    }
}
