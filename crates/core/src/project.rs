//! The one way into a project: `planeforge.toml` plus a command's overrides, resolved once into
//! what every entry point (CLI, label server, benchmarks, experiments, tests) runs on — settings,
//! scene, key-frame labels, metric scale (or why it cannot be resolved yet) and the `out/` folder.
use crate::error::{Error, Result};
use crate::propagate::keys::{load_key_labels, KeyFrameLabels};
use crate::propagate::run::FrameMessage;
use crate::propagate::{FrameSource, SceneSource};
use crate::scale::{self, Metric};
use crate::scene::Scene;
use crate::settings::Settings;
use std::path::{Path, PathBuf};

/// A command's changes to `planeforge.toml`, as `table.key = value` pairs applied in order over the
/// file before it is checked. Flags such as `--ahead 5` become `propagate.ahead = 5`; `--set
/// KEY=VALUE` gives any key (the value in TOML syntax, a bare word taken as a string).
#[derive(Clone, Debug, Default)]
pub struct Overrides {
    entries: Vec<(String, toml::Value)>,
    out: Option<PathBuf>,
}

impl Overrides {
    pub fn none() -> Overrides {
        Overrides::default()
    }

    /// Sets `key` (`table.key`) to `value`.
    pub fn set(&mut self, key: &str, value: impl Into<toml::Value>) -> &mut Overrides {
        self.entries.push((key.to_string(), value.into()));
        self
    }

    /// Adds one `TABLE.KEY=VALUE` assignment (the form of `--set`).
    pub fn assign(&mut self, assignment: &str) -> Result<&mut Overrides> {
        let (key, value) = parse_assignment(assignment)?;
        self.entries.push((key, value));
        Ok(self)
    }

    /// Writes results to `dir` instead of `PROJECT/out`.
    pub fn out_dir(&mut self, dir: impl Into<PathBuf>) -> &mut Overrides {
        self.out = Some(dir.into());
        self
    }

    pub fn entries(&self) -> &[(String, toml::Value)] {
        &self.entries
    }
}

/// Parses `TABLE.KEY=VALUE`: VALUE in TOML syntax (`40`, `true`, `"claim"`, `[1, 2]`), a value
/// that is not valid TOML taken as a string (`propagate.method=classic`).
pub fn parse_assignment(assignment: &str) -> Result<(String, toml::Value)> {
    let Some((key, raw)) = assignment.split_once('=') else {
        return Err(Error::Invalid(format!("{assignment:?}: expected TABLE.KEY=VALUE, e.g. fit.max_depth_m=40")));
    };
    let key = key.trim();
    let raw = raw.trim();
    let parts: Vec<&str> = key.split('.').collect();
    if parts.len() != 2 || parts.iter().any(|p| p.is_empty()) {
        return Err(Error::Invalid(format!("{assignment:?}: expected TABLE.KEY=VALUE, e.g. fit.max_depth_m=40")));
    }
    let value = match toml::from_str::<toml::Table>(&format!("v = {raw}")) {
        Ok(mut t) => t.remove("v").unwrap_or_else(|| toml::Value::String(raw.to_string())),
        Err(_) => toml::Value::String(raw.to_string()),
    };
    Ok((key.to_string(), value))
}

/// The metric scale, or why it cannot be resolved yet (e.g. `camera_height` before a road is
/// labelled). Never silently replaced by model units.
#[derive(Clone, Debug)]
pub enum ScaleState {
    Resolved(Metric),
    Unresolved(String),
}

/// `out/`: the only reader and writer of a project's results.
#[derive(Clone, Debug)]
pub struct OutDir {
    dir: PathBuf,
}

impl OutDir {
    pub fn new(dir: impl Into<PathBuf>) -> OutDir {
        OutDir { dir: dir.into() }
    }
    pub fn path(&self) -> &Path {
        &self.dir
    }
    /// A writer of frame results into this folder.
    pub fn writer(&self) -> Result<crate::out::OutWriter> {
        crate::out::OutWriter::new(&self.dir)
    }
}

/// An opened project.
pub struct Project {
    pub settings: Settings,
    pub scene: Scene,
    /// Key-frame labels in frame order.
    pub keys: Vec<KeyFrameLabels>,
    /// Problems found reading the labels (unreadable files, files naming no frame).
    pub label_notes: Vec<FrameMessage>,
    scale: ScaleState,
    /// How the scale was found, for the user.
    pub scale_notes: Vec<String>,
    out: OutDir,
}

impl Project {
    /// Opens `dir` with `overrides` applied: settings validated, scene and labels read, scale
    /// resolved where it can be.
    pub fn open(dir: &Path, overrides: &Overrides) -> Result<Project> {
        let settings = Settings::load_with(dir, overrides.entries())?;
        let scene = settings.open_scene()?;
        let out = OutDir::new(overrides.out.clone().unwrap_or_else(|| settings.out_dir()));
        let mut project = Project {
            settings,
            scene,
            keys: Vec::new(),
            label_notes: Vec::new(),
            scale: ScaleState::Unresolved("not resolved yet".into()),
            scale_notes: Vec::new(),
            out,
        };
        project.reload_labels();
        Ok(project)
    }

    /// Reads the key-frame labels again and resolves the scale against them (labels decide the
    /// scale when it comes from the camera height).
    pub fn reload_labels(&mut self) {
        let frames_only = SceneSource::new(&self.scene, Metric::identity());
        let (keys, notes) = load_key_labels(&self.settings.labels_dir(), frames_only.frames());
        self.keys = keys;
        self.label_notes = notes;
        match scale::resolve(
            &self.scene,
            &self.settings.scale,
            &self.settings.project_dir,
            &self.keys,
            &self.settings.fit,
        ) {
            Ok((metric, notes)) => {
                self.scale = ScaleState::Resolved(metric);
                self.scale_notes = notes;
            }
            Err(e) => {
                self.scale = ScaleState::Unresolved(e.to_string());
                self.scale_notes = Vec::new();
            }
        }
    }

    pub fn dir(&self) -> &Path {
        &self.settings.project_dir
    }

    pub fn scale(&self) -> &ScaleState {
        &self.scale
    }

    /// The metric scale, or an error saying why it is not known yet.
    pub fn metric(&self) -> Result<&Metric> {
        match &self.scale {
            ScaleState::Resolved(m) => Ok(m),
            ScaleState::Unresolved(why) => Err(Error::Invalid(format!(
                "{}: the metric scale cannot be resolved: {why}",
                self.settings.project_dir.display()
            ))),
        }
    }

    /// The scene in metres, for fitting and propagation.
    pub fn source(&self) -> Result<SceneSource<'_>> {
        Ok(SceneSource::new(&self.scene, self.metric()?.clone()))
    }

    pub fn out(&self) -> &OutDir {
        &self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn assignments_parse_toml_values_and_bare_words() {
        let (k, v) = parse_assignment("fit.max_depth_m=40").unwrap();
        assert_eq!((k.as_str(), v), ("fit.max_depth_m", toml::Value::Integer(40)));
        let (_, v) = parse_assignment("propagate.method = classic").unwrap();
        assert_eq!(v, toml::Value::String("classic".into()));
        let (_, v) = parse_assignment("propagate.grow=false").unwrap();
        assert_eq!(v, toml::Value::Boolean(false));
        assert!(parse_assignment("max_depth_m=40").is_err());
        assert!(parse_assignment("fit.max_depth_m").is_err());
        assert!(parse_assignment("a.b.c=1").is_err());
    }
}
