//! The one way into a project: `planeforge.toml` plus a command's overrides, resolved once into
//! what every entry point (CLI, label server, benchmarks, experiments, tests) runs on — settings,
//! scene, key-frame labels, metric scale (or why it cannot be resolved yet) and the `out/` folder
//! ([`OutDir`], its only reader and writer).
use crate::error::{Error, Result};
use crate::propagate::keys::{load_key_labels, KeyFrameLabels};
use crate::propagate::run::{FrameMessage, Progress, Report};
use crate::propagate::{FrameSource, SceneSource};
use crate::scale::{self, Metric};
use crate::scene::{Scene, SceneOptions};
use crate::settings::Settings;
use std::path::{Path, PathBuf};

pub use crate::out::{FrameRecord, FrameState, OutDir, RunInfo, RunRecord, RunWriter, ScaleUsed, RUN_RECORD};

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

    /// Adds every `--set` assignment of a command line.
    pub fn assign_all<S: AsRef<str>>(&mut self, assignments: &[S]) -> Result<&mut Overrides> {
        for a in assignments {
            self.assign(a.as_ref())?;
        }
        Ok(self)
    }

    /// Sets every key of one section (`"propagate"`, `"fit"`, …) to the values of `section`, as a
    /// program that builds its settings in code (a benchmark, a test) does.
    pub fn section<T: serde::Serialize>(&mut self, table: &str, section: &T) -> Result<&mut Overrides> {
        let values = toml::Table::try_from(section).map_err(|e| Error::Invalid(format!("[{table}]: {e}")))?;
        for (key, value) in values {
            self.entries.push((format!("{table}.{key}"), value));
        }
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

/// The key-frame labels as they are on disk now, and the scale resolved against them.
#[derive(Clone, Debug)]
pub struct KeyState {
    /// Key-frame labels in frame order.
    pub keys: Vec<KeyFrameLabels>,
    /// Problems found reading the labels (unreadable files, files naming no frame).
    pub notes: Vec<FrameMessage>,
    pub scale: ScaleState,
    /// How the scale was found, for the user.
    pub scale_notes: Vec<String>,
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
        let scene = open_scene(&settings)?;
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
        let state = self.read_keys();
        self.keys = state.keys;
        self.label_notes = state.notes;
        self.scale = state.scale;
        self.scale_notes = state.scale_notes;
    }

    /// The key-frame labels as they are on disk now and the scale resolved against them, without
    /// changing the project (the label server keeps them beside it and replaces them on a save).
    pub fn read_keys(&self) -> KeyState {
        let frames_only = SceneSource::new(&self.scene, Metric::identity());
        let (keys, notes) = load_key_labels(&self.settings.labels_dir(), frames_only.frames());
        let (scale, scale_notes) = self.resolve_scale(&keys);
        KeyState { keys, notes, scale, scale_notes }
    }

    /// The scale for these key frames (the project's own labels, or a candidate set).
    pub fn resolve_scale(&self, keys: &[KeyFrameLabels]) -> (ScaleState, Vec<String>) {
        match scale::resolve(&self.scene, &self.settings.scale, &self.settings.project_dir, keys, &self.settings.fit) {
            Ok((metric, notes)) => (ScaleState::Resolved(metric), notes),
            Err(e) => (ScaleState::Unresolved(e.to_string()), Vec::new()),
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
        scale_of(&self.scale, self.dir())
    }

    /// Whether `[scale]` (or the workspace) says how model units become metres; without it the
    /// resolved scale is model units, which exporters refuse.
    pub fn scale_given(&self) -> bool {
        let s = &self.settings.scale;
        s.factor.is_some() || s.camera_height.is_some() || s.poses.is_some() || self.scene.scale != 1.0
    }

    /// The scene in metres, for fitting and propagation.
    pub fn source(&self) -> Result<SceneSource<'_>> {
        Ok(SceneSource::new(&self.scene, self.metric()?.clone()))
    }

    pub fn out(&self) -> &OutDir {
        &self.out
    }

    /// A sink that writes one propagation run into `out/` with its run record: the frames go to a
    /// folder beside the results and replace them only when every one was written.
    pub fn run_writer(&self) -> Result<RunWriter> {
        self.run_writer_with(self.metric()?)
    }

    fn run_writer_with(&self, metric: &Metric) -> Result<RunWriter> {
        let settings = serde_json::to_value(&self.settings)
            .map_err(|e| Error::format(self.settings.config_path(), format!("settings: {e}")))?;
        Ok(self.out.run(settings, ScaleUsed::of(metric, self.scale_given())))
    }

    /// Fits the key frames and propagates them to `targets` (every frame when None) into `out/`,
    /// with the labels and scale the project holds. Fails when there is no key frame, when the
    /// scale cannot be resolved, or when a frame could not be written (then `out/` is unchanged).
    pub fn propagate(&self, targets: Option<&[usize]>, progress: &(dyn Fn(Progress) + Sync)) -> Result<Report> {
        self.propagate_with(&self.keys, &self.scale, targets, progress)
    }

    /// [`Project::propagate`] with key labels and scale read separately (see [`Project::read_keys`]).
    pub fn propagate_with(
        &self,
        keys: &[KeyFrameLabels],
        scale: &ScaleState,
        targets: Option<&[usize]>,
        progress: &(dyn Fn(Progress) + Sync),
    ) -> Result<Report> {
        if keys.is_empty() {
            return Err(Error::Invalid(format!(
                "{}: no label file names a frame of the workspace; nothing to propagate",
                self.settings.labels_dir().display()
            )));
        }
        let metric = scale_of(scale, self.dir())?;
        let source = SceneSource::new(&self.scene, metric.clone());
        let sink = self.run_writer_with(metric)?;
        crate::propagate::propagate(
            &source,
            keys,
            &self.settings.fit,
            &self.settings.propagate,
            targets,
            &sink,
            progress,
        )
    }

    /// Frame indices of `list`: comma-separated stems or image names, and ranges `A..B` (the frames
    /// from A to B in sequence order).
    pub fn parse_frames(&self, list: &str) -> Result<Vec<usize>> {
        let find = |s: &str| -> Result<usize> {
            self.scene.find(s.trim()).ok_or_else(|| Error::Invalid(format!("no frame is named {:?}", s.trim())))
        };
        let mut out = Vec::new();
        for item in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            match item.split_once("..") {
                Some((a, b)) => {
                    let (a, b) = (find(a)?, find(b)?);
                    let (lo, hi) = if a <= b { (a, b) } else { (b, a) };
                    out.extend(lo..=hi);
                }
                None => out.push(find(item)?),
            }
        }
        out.sort_unstable();
        out.dedup();
        if out.is_empty() {
            return Err(Error::Invalid(format!("{list:?} names no frame")));
        }
        Ok(out)
    }
}

fn scale_of<'a>(scale: &'a ScaleState, dir: &Path) -> Result<&'a Metric> {
    match scale {
        ScaleState::Resolved(m) => Ok(m),
        ScaleState::Unresolved(why) => {
            Err(Error::Invalid(format!("{}: the metric scale cannot be resolved: {why}", dir.display())))
        }
    }
}

/// The project's scene. The scale is `[scale] factor` when set; with `camera_height` or `poses` it
/// stays 1.0 here, because those need fitted planes or an alignment, resolved by [`Project`].
fn open_scene(settings: &Settings) -> Result<Scene> {
    let options = SceneOptions {
        model: settings.model().map(str::to_string),
        depth_kind: Some(settings.depth_kind()?),
        timestamps: settings.timestamps_path(),
        scale: settings.scale.factor,
    };
    Scene::open(&settings.workspace_path(), &options)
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
