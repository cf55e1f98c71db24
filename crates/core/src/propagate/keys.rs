//! Key frames: the frames with a label file `labels/<stem>.json`.
use super::run::FrameMessage;
use super::source::FrameInfo;
use crate::labels::LabelFile;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// One key frame's labels.
#[derive(Clone, Debug)]
pub struct KeyFrameLabels {
    /// Index of the frame in the sequence.
    pub frame: usize,
    pub path: PathBuf,
    pub file: LabelFile,
}

/// Reads every `*.json` in `labels_dir` whose stem (or `imagePath` file name) names a frame.
/// Unreadable files and files that match no frame become messages; the rest are returned in
/// frame order.
pub fn load_key_labels(labels_dir: &Path, frames: &[FrameInfo]) -> (Vec<KeyFrameLabels>, Vec<FrameMessage>) {
    let mut messages = Vec::new();
    let mut keys = Vec::new();
    let entries = match std::fs::read_dir(labels_dir) {
        Ok(e) => e,
        Err(e) => {
            messages.push(FrameMessage::general(format!("{}: {e}", labels_dir.display())));
            return (keys, messages);
        }
    };
    let mut paths: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json") && p.is_file())
        .collect();
    paths.sort();
    let by_stem: HashMap<&str, usize> = frames.iter().enumerate().map(|(i, f)| (f.stem.as_str(), i)).collect();
    let by_name: HashMap<&str, usize> =
        frames.iter().enumerate().map(|(i, f)| (f.name.rsplit('/').next().unwrap_or(&f.name), i)).collect();
    let mut seen: HashMap<usize, PathBuf> = HashMap::new();
    for path in paths {
        let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let file = match LabelFile::read(&path) {
            Ok(f) => f,
            Err(e) => {
                messages.push(FrameMessage::general(format!("{e}; label file skipped")));
                continue;
            }
        };
        let image_file = file.image_path.replace('\\', "/");
        let image_file = image_file.rsplit('/').next().unwrap_or("").to_string();
        let Some(&frame) = by_stem.get(stem.as_str()).or_else(|| by_name.get(image_file.as_str())) else {
            messages.push(FrameMessage::general(format!(
                "{}: no frame of the model is named {stem:?} (imagePath {:?}); label file skipped",
                path.display(),
                file.image_path
            )));
            continue;
        };
        if let Some(first) = seen.get(&frame) {
            messages.push(FrameMessage::for_frame(
                frame,
                &frames[frame].name,
                format!("{} labels the same frame as {}; skipped", path.display(), first.display()),
            ));
            continue;
        }
        let f = &frames[frame];
        if file.image_width == 0 || file.image_height == 0 {
            messages.push(FrameMessage::for_frame(
                frame,
                &f.name,
                format!("{}: imageWidth/imageHeight are 0; label file skipped", path.display()),
            ));
            continue;
        }
        if (file.image_width, file.image_height) != (f.image_width, f.image_height) {
            messages.push(FrameMessage::for_frame(
                frame,
                &f.name,
                format!(
                    "{}: labels drawn on a {}×{} image, the camera is {}×{}; polygons are rescaled",
                    path.display(),
                    file.image_width,
                    file.image_height,
                    f.image_width,
                    f.image_height
                ),
            ));
        }
        seen.insert(frame, path.clone());
        keys.push(KeyFrameLabels { frame, path, file });
    }
    keys.sort_by_key(|k| k.frame);
    (keys, messages)
}
