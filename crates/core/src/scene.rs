//! The scene view of a COLMAP workspace: cameras, registered images in sequence order, poses,
//! lazy depth/normal maps. Coordinates are model units here; `scale` turns them into metres.
use crate::error::Result;
use planeforge_colmap::{Camera, DepthMap, MapKind, NormalMap, Pose, Workspace};
use std::path::{Path, PathBuf};

/// One registered image, in sequence order.
#[derive(Clone, Debug)]
pub struct Frame {
    /// Position in the sequence (0-based).
    pub index: usize,
    pub image_id: u32,
    /// Name as in the model (relative to the image root), e.g. `000012.png`.
    pub name: String,
    /// Name without extension and directories with `/` replaced by `_`: used for output files.
    pub stem: String,
    pub camera: Camera,
    pub cam_from_world: Pose,
}

/// How to open a scene.
#[derive(Clone, Debug, Default)]
pub struct SceneOptions {
    /// Name of a sparse sub-model (`sparse/<model>`); default: most registered images.
    pub model: Option<String>,
    /// Which dense maps to prefer (geometric by default).
    pub depth_kind: Option<MapKind>,
    /// Optional timestamp file ordering frames instead of the natural sort of names.
    pub timestamps: Option<PathBuf>,
    /// Metres per model unit (1.0 when unknown).
    pub scale: Option<f64>,
}

pub struct Scene {
    pub workspace: Workspace,
    pub frames: Vec<Frame>,
    /// Metres per model unit.
    pub scale: f64,
    pub depth_kind: MapKind,
}

impl Scene {
    pub fn open(path: &Path, options: &SceneOptions) -> Result<Scene> {
        todo!("{}{options:?}", path.display())
    }
    pub fn len(&self) -> usize {
        self.frames.len()
    }
    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }
    /// Index of the frame with this stem or image name.
    pub fn find(&self, stem_or_name: &str) -> Option<usize> {
        self.frames.iter().position(|f| f.stem == stem_or_name || f.name == stem_or_name)
    }
    pub fn image_path(&self, index: usize) -> PathBuf {
        self.workspace.images_dir.join(&self.frames[index].name)
    }
    /// The preferred depth map (falling back to the other kind), None when the frame has none.
    pub fn depth(&self, index: usize) -> Result<Option<DepthMap>> {
        todo!("{index}")
    }
    pub fn depth_of_kind(&self, index: usize, kind: MapKind) -> Result<Option<DepthMap>> {
        todo!("{index}{kind:?}")
    }
    /// Normal map of the preferred kind (falling back to the other), None when absent.
    pub fn normals(&self, index: usize) -> Result<Option<NormalMap>> {
        todo!("{index}")
    }
    /// The frame's camera with intrinsics scaled to a map of `width`×`height`.
    pub fn camera_for_map(&self, index: usize, width: usize, height: usize) -> Camera {
        let cam = &self.frames[index].camera;
        if cam.width == width as u64 && cam.height == height as u64 {
            cam.clone()
        } else {
            cam.scaled_to(width as u64, height as u64)
        }
    }
}
