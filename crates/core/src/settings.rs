//! `planeforge.toml` and command-line flags, resolved once into the struct the program runs on.
//! Every key has a documented default; relative paths resolve against the project folder.
use crate::error::Result;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub const CONFIG_FILE: &str = "planeforge.toml";

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorkspaceSettings {
    /// COLMAP workspace (relative to the project folder). Default "colmap".
    pub path: PathBuf,
    /// Sparse sub-model to use (`sparse/<model>`); empty = the one with most registered images.
    pub model: Option<String>,
    /// "geometric" (default) or "photometric".
    pub depth: String,
    /// Optional timestamps file ordering frames; default: natural sort of image names.
    pub timestamps: Option<PathBuf>,
}

impl Default for WorkspaceSettings {
    fn default() -> Self {
        WorkspaceSettings { path: PathBuf::from("colmap"), model: None, depth: "geometric".into(), timestamps: None }
    }
}

/// How model units become metres. Exactly one of the three may be set.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScaleSettings {
    /// Metres per model unit.
    pub factor: Option<f64>,
    /// Camera height above the road in metres (road plane fitted in key frames).
    pub camera_height: Option<f64>,
    /// COLMAP model or poses file with metric poses (similarity alignment).
    pub poses: Option<PathBuf>,
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Settings {
    /// The project folder (not stored in the file).
    #[serde(skip)]
    pub project_dir: PathBuf,
    pub workspace: WorkspaceSettings,
    pub scale: ScaleSettings,
    pub fit: crate::fit::FitSettings,
    pub propagate: crate::propagate::PropagateSettings,
}

impl Settings {
    /// Reads `PROJECT/planeforge.toml`.
    pub fn load(project_dir: &Path) -> Result<Settings> {
        todo!("{}", project_dir.display())
    }
    /// Writes `PROJECT/planeforge.toml` atomically, with a comment on every key.
    pub fn save(&self) -> Result<()> {
        todo!()
    }
    pub fn workspace_path(&self) -> PathBuf {
        self.project_dir.join(&self.workspace.path)
    }
    pub fn labels_dir(&self) -> PathBuf {
        self.project_dir.join("labels")
    }
    pub fn out_dir(&self) -> PathBuf {
        self.project_dir.join("out")
    }
}
