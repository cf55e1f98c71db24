//! Finding the parts of a COLMAP workspace: images, the sparse model, dense maps.
use crate::error::{Error, Result};
use crate::model::{model_format, Format};
use crate::{binary, dense::MapKind, fsio, text};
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
    ///
    /// The root of a model directory given directly is its parent, or its grandparent when the
    /// model sits in a numbered folder (`sparse/0` → the folder holding `sparse`). `images/` is
    /// looked for in the root, then beside it (`<root>/../images`, the layout of a dataset with the
    /// reconstruction in a subfolder); when neither exists `images_dir` is `<root>/images`, which
    /// may not exist.
    pub fn discover(path: &Path, model: Option<&str>) -> Result<Workspace> {
        if !path.is_dir() {
            return Err(Error::Io {
                path: path.to_path_buf(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "workspace directory not found"),
            });
        }
        let sparse = path.join("sparse");
        let (root, sparse_dir) = if let Some(name) = model {
            let dir = sparse.join(name);
            if model_format(&dir).is_none() {
                return Err(Error::Invalid(format!(
                    "{}: no COLMAP model `{name}` (expected cameras, images and points3D as .bin or .txt)",
                    dir.display()
                )));
            }
            (path.to_path_buf(), dir)
        } else if model_format(path).is_some() {
            (root_of_model(path), path.to_path_buf())
        } else if model_format(&sparse).is_some() {
            (path.to_path_buf(), sparse)
        } else {
            match best_numbered_model(&sparse)? {
                Some(dir) => (path.to_path_buf(), dir),
                None => {
                    return Err(Error::Invalid(format!(
                        "{}: no COLMAP model found: expected cameras, images and points3D (.bin or .txt) in it, \
                         in sparse/, or in sparse/<n>/",
                        path.display()
                    )))
                }
            }
        };
        let mut images_dir = root.join("images");
        if !images_dir.is_dir() {
            if let Some(beside) = root.parent().map(|p| p.join("images")).filter(|d| d.is_dir()) {
                images_dir = beside;
            }
        }
        let stereo = root.join("stereo");
        let stereo_dir = stereo.is_dir().then_some(stereo);
        Ok(Workspace { root, images_dir, sparse_dir, stereo_dir })
    }

    /// Number of registered images of the model in use, read from the images file's count
    /// (binary) or by counting its records (text).
    pub fn num_registered_images(&self) -> Result<usize> {
        count_registered(&self.sparse_dir)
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

fn root_of_model(dir: &Path) -> PathBuf {
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let parent = dir.parent().map(Path::to_path_buf).unwrap_or_else(|| dir.to_path_buf());
    let numbered = !name.is_empty() && name.bytes().all(|b| b.is_ascii_digit());
    if numbered {
        parent.parent().map(Path::to_path_buf).unwrap_or(parent)
    } else {
        parent
    }
}

fn count_registered(dir: &Path) -> Result<usize> {
    match model_format(dir) {
        Some(Format::Binary) => {
            let p = dir.join("images.bin");
            let bytes = fsio::read(&p)?;
            binary::count_images_binary(&bytes).map(|n| n as usize).ok_or_else(|| Error::Binary {
                path: p,
                offset: 0,
                msg: "truncated: expected 8 bytes for the number of images".into(),
            })
        }
        Some(Format::Text) => Ok(text::count_images_text(&fsio::read_text(&dir.join("images.txt"))?)),
        None => Ok(0),
    }
}

/// Among `sparse/0`, `sparse/1`, …: the model with the most registered images (lowest number on ties).
fn best_numbered_model(sparse: &Path) -> Result<Option<PathBuf>> {
    let Ok(entries) = std::fs::read_dir(sparse) else {
        return Ok(None);
    };
    let mut candidates: Vec<(u64, PathBuf)> = entries
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let n = name.parse::<u64>().ok().filter(|_| name.bytes().all(|b| b.is_ascii_digit()))?;
            let dir = e.path();
            model_format(&dir).map(|_| (n, dir))
        })
        .collect();
    candidates.sort();
    let mut best: Option<(usize, PathBuf)> = None;
    for (_, dir) in candidates {
        let n = count_registered(&dir)?;
        if best.as_ref().is_none_or(|(m, _)| n > *m) {
            best = Some((n, dir));
        }
    }
    Ok(best.map(|(_, d)| d))
}
