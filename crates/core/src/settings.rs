//! `planeforge.toml` and command-line flags, resolved once into the struct the program runs on.
//! Every key has a documented default; relative paths resolve against the project folder.
use crate::error::{Error, Result};
use planeforge_colmap::MapKind;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::{Component, Path, PathBuf};

pub const CONFIG_FILE: &str = "planeforge.toml";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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

impl WorkspaceSettings {
    pub fn validate(&self) -> std::result::Result<(), InvalidKey> {
        if let Err(msg) = parse_depth_kind(&self.depth) {
            return Err(InvalidKey::new("workspace", "depth", msg));
        }
        if self.path.as_os_str().is_empty() {
            return Err(InvalidKey::new("workspace", "path", "is empty"));
        }
        Ok(())
    }
}

/// Accepted range of `[scale] factor` (metres per model unit): a reconstruction whose unit is
/// under a micrometre or over a thousand kilometres is a mistake in the factor.
pub const SCALE_FACTOR_RANGE: (f64, f64) = (1e-6, 1e6);
/// Accepted range of `[scale] camera_height`, metres.
pub const CAMERA_HEIGHT_RANGE: (f64, f64) = (0.05, 100.0);

/// How model units become metres. Exactly one of the three may be set.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ScaleSettings {
    /// Metres per model unit.
    pub factor: Option<f64>,
    /// Camera height above the road in metres (road plane fitted in key frames).
    pub camera_height: Option<f64>,
    /// COLMAP model or poses file with metric poses (similarity alignment).
    pub poses: Option<PathBuf>,
}

impl ScaleSettings {
    pub fn validate(&self) -> std::result::Result<(), InvalidKey> {
        let set: Vec<&'static str> = [
            self.factor.map(|_| "factor"),
            self.camera_height.map(|_| "camera_height"),
            self.poses.as_ref().map(|_| "poses"),
        ]
        .into_iter()
        .flatten()
        .collect();
        if set.len() > 1 {
            return Err(InvalidKey::new(
                "scale",
                set[1],
                format!("[scale] sets {}: set at most one of factor, camera_height, poses", set.join(" and ")),
            ));
        }
        for (key, value, (lo, hi), unit) in [
            ("factor", self.factor, SCALE_FACTOR_RANGE, "metres per model unit"),
            ("camera_height", self.camera_height, CAMERA_HEIGHT_RANGE, "metres"),
        ] {
            if let Some(v) = value {
                if !(v > 0.0 && v.is_finite()) {
                    return Err(InvalidKey::new("scale", key, format!("must be a positive number, found {v}")));
                }
                if !(lo..=hi).contains(&v) {
                    return Err(InvalidKey::new(
                        "scale",
                        key,
                        format!("{v} {unit} is outside the accepted range [{lo}, {hi}]"),
                    ));
                }
            }
        }
        if self.poses.as_ref().is_some_and(|p| p.as_os_str().is_empty()) {
            return Err(InvalidKey::new("scale", "poses", "is empty"));
        }
        Ok(())
    }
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
    /// Default settings for a project folder (not written until `save`).
    pub fn for_project(project_dir: &Path) -> Settings {
        Settings { project_dir: project_dir.to_path_buf(), ..Settings::default() }
    }
    /// Reads `PROJECT/planeforge.toml`. Entry points open a project with
    /// [`Project::open`](crate::project::Project::open) instead.
    pub fn load(project_dir: &Path) -> Result<Settings> {
        Settings::load_with(project_dir, &[])
    }
    /// Reads `PROJECT/planeforge.toml` with `table.key = value` overrides applied over the file
    /// before it is checked (a command's flags; see `project::Overrides`). Every error names the
    /// file, and the table, key and line (or the override) it is about.
    pub fn load_with(project_dir: &Path, overrides: &[(String, toml::Value)]) -> Result<Settings> {
        let path = project_dir.join(CONFIG_FILE);
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let syntax = |e: toml::de::Error| {
            let msg = e.message().trim_end().to_string();
            match e.span() {
                Some(span) => {
                    let (line, col) = line_col(&text, span.start);
                    Error::format(&path, format!("line {line} column {col}: {msg}"))
                }
                None => Error::format(&path, msg),
            }
        };
        let mut settings: Settings = if overrides.is_empty() {
            toml::from_str(&text).map_err(syntax)?
        } else {
            let mut table: toml::Table = toml::from_str(&text).map_err(syntax)?;
            for (key, value) in overrides {
                let Some((section, name)) = key.split_once('.') else {
                    return Err(Error::Invalid(format!("override {key:?}: expected TABLE.KEY (e.g. fit.max_depth_m)")));
                };
                let entry = table.entry(section.to_string()).or_insert_with(|| toml::Value::Table(toml::Table::new()));
                let Some(t) = entry.as_table_mut() else {
                    return Err(Error::Invalid(format!("override {key:?}: {section} is not a table")));
                };
                t.insert(name.to_string(), value.clone());
            }
            // A typo or a wrong type in an override is named by the override; one in the file
            // by its line (the file alone is parsed again for its position).
            toml::Value::Table(table).try_into().map_err(|e: toml::de::Error| {
                if let Err(file_error) = toml::from_str::<Settings>(&text) {
                    return syntax(file_error);
                }
                let keys: Vec<&str> = overrides.iter().map(|(k, _)| k.as_str()).collect();
                Error::format(&path, format!("override {}: {}", keys.join(", "), e.message().trim_end()))
            })?
        };
        settings.project_dir = project_dir.to_path_buf();
        if let Err(problem) = settings.validate() {
            let name = format!("{}.{}", problem.table, problem.key);
            let at = if overrides.iter().any(|(k, _)| *k == name) {
                format!("override {name}: ")
            } else {
                line_of_key(&text, problem.table, problem.key).map(|l| format!("line {l}: ")).unwrap_or_default()
            };
            return Err(Error::format(&path, format!("{at}{problem}")));
        }
        Ok(settings)
    }
    /// Writes `PROJECT/planeforge.toml` atomically, with a comment on every key.
    pub fn save(&self) -> Result<()> {
        let path = self.config_path();
        if let Err(problem) = self.validate() {
            return Err(Error::format(&path, problem.to_string()));
        }
        let text = self.to_toml().map_err(|msg| Error::format(&path, msg))?;
        crate::atomic::write_atomic(&path, text.as_bytes())
    }
    pub fn config_path(&self) -> PathBuf {
        self.project_dir.join(CONFIG_FILE)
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
    /// The timestamps file, resolved against the project folder.
    pub fn timestamps_path(&self) -> Option<PathBuf> {
        self.workspace.timestamps.as_ref().map(|p| self.project_dir.join(p))
    }
    /// The metric poses of `[scale] poses`, resolved against the project folder.
    pub fn poses_path(&self) -> Option<PathBuf> {
        self.scale.poses.as_ref().map(|p| self.project_dir.join(p))
    }
    /// The sub-model name, None when unset or empty.
    pub fn model(&self) -> Option<&str> {
        self.workspace.model.as_deref().filter(|m| !m.is_empty())
    }
    pub fn depth_kind(&self) -> Result<MapKind> {
        parse_depth_kind(&self.workspace.depth).map_err(|msg| Error::format(self.config_path(), msg))
    }
    /// Checks every section (see each section's `validate`).
    pub fn validate(&self) -> std::result::Result<(), InvalidKey> {
        self.workspace.validate()?;
        self.scale.validate()?;
        self.fit.validate()?;
        self.propagate.validate()
    }

    /// The commented file. Written by hand rather than by serde so every key carries its meaning
    /// and default, and unset optional keys appear commented out.
    fn to_toml(&self) -> std::result::Result<String, String> {
        let w = &self.workspace;
        let s = &self.scale;
        let mut out = String::new();
        out.push_str(
            "# planeforge project settings. Relative paths resolve against this folder, so the project\n\
             # can be moved together with its COLMAP workspace. A key left out takes its default.\n\n",
        );
        out.push_str("[workspace]\n");
        out.push_str(
            "# COLMAP workspace: a folder with images/ and sparse/ (a model directly, or sparse/0, sparse/1, ...),\n\
             # optionally stereo/ with dense maps. Default \"colmap\".\n",
        );
        writeln!(out, "path = {}", toml_path(&w.path)?).ok();
        out.push_str(
            "# Sparse sub-model to use (sparse/<model>). Default: unset = the one with most registered images.\n",
        );
        opt_line(&mut out, "model", w.model.as_ref().filter(|m| !m.is_empty()).map(|m| toml_str(m)), "\"0\"");
        out.push_str(
            "# Dense maps to prefer: \"geometric\" (filtered, default) or \"photometric\"; the other kind is\n\
             # used for frames that lack the preferred one.\n",
        );
        writeln!(out, "depth = {}", toml_str(&w.depth)).ok();
        out.push_str(
            "# File giving the frame order by time: a JSON list of numbers (indexed by numeric image names, or one\n\
             # per image in name order), a JSON object name -> number, or `name timestamp` lines.\n\
             # Default: unset = natural sort of image names (2.jpg before 10.jpg).\n",
        );
        opt_line(&mut out, "timestamps", w.timestamps.as_deref().map(toml_path).transpose()?, "\"timestamps.json\"");

        out.push_str("\n[scale]\n");
        out.push_str(
            "# How model units become metres; set at most one of the three keys.\n\
             # Default: none set = 1 model unit is taken as 1 metre (right for metric workspaces).\n",
        );
        out.push_str("# Metres per model unit.\n");
        opt_line(&mut out, "factor", s.factor.map(toml_float), "1.0");
        out.push_str("# Height of the camera above the road in metres; the road plane is fitted in the key frames.\n");
        opt_line(&mut out, "camera_height", s.camera_height.map(toml_float), "1.6");
        out.push_str(
            "# COLMAP model folder with metric poses of the same images (scale from a similarity alignment).\n",
        );
        opt_line(&mut out, "poses", s.poses.as_deref().map(toml_path).transpose()?, "\"gt/sparse/0\"");

        sub_table(
            &mut out,
            "fit",
            "Plane fitting of labelled regions.",
            &self.fit,
            &crate::fit::FitSettings::default(),
        )?;
        sub_table(
            &mut out,
            "propagate",
            "Propagation of key-frame planes to the other frames.",
            &self.propagate,
            &crate::propagate::PropagateSettings::default(),
        )?;
        Ok(out)
    }
}

/// Path of `path` relative to `base` (both absolute), or None when they share nothing but the
/// filesystem root: then an absolute path is the more robust thing to store.
pub fn relative_to(path: &Path, base: &Path) -> Option<PathBuf> {
    let p: Vec<Component> = path.components().collect();
    let b: Vec<Component> = base.components().collect();
    if !path.is_absolute() || !base.is_absolute() {
        return None;
    }
    let common = p.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let shares_only_root = p[..common].iter().all(|c| matches!(c, Component::RootDir | Component::Prefix(_)));
    if shares_only_root {
        return None;
    }
    let mut rel = PathBuf::new();
    for c in &b[common..] {
        match c {
            Component::Normal(_) => rel.push(".."),
            Component::CurDir => {}
            _ => return None,
        }
    }
    for c in &p[common..] {
        rel.push(c.as_os_str());
    }
    if rel.as_os_str().is_empty() {
        rel.push(".");
    }
    Some(rel)
}

pub fn parse_depth_kind(s: &str) -> std::result::Result<MapKind, String> {
    match s {
        "geometric" => Ok(MapKind::Geometric),
        "photometric" => Ok(MapKind::Photometric),
        other => Err(format!("depth must be \"geometric\" or \"photometric\", found {other:?}")),
    }
}

/// A settings value that is out of range: which table and key, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct InvalidKey {
    pub table: &'static str,
    pub key: &'static str,
    pub msg: String,
}

impl InvalidKey {
    pub fn new(table: &'static str, key: &'static str, msg: impl Into<String>) -> InvalidKey {
        InvalidKey { table, key, msg: msg.into() }
    }
}

impl std::fmt::Display for InvalidKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "[{}] {}: {}", self.table, self.key, self.msg)
    }
}

impl std::error::Error for InvalidKey {}

impl From<InvalidKey> for Error {
    fn from(e: InvalidKey) -> Error {
        Error::Invalid(e.to_string())
    }
}

fn opt_line(out: &mut String, key: &str, value: Option<String>, example: &str) {
    match value {
        Some(v) => writeln!(out, "{key} = {v}").ok(),
        None => writeln!(out, "# {key} = {example}").ok(),
    };
}

fn toml_str(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

fn toml_float(v: f64) -> String {
    toml::Value::Float(v).to_string()
}

fn toml_path(p: &Path) -> std::result::Result<String, String> {
    p.to_str().map(toml_str).ok_or_else(|| format!("path {} is not valid UTF-8, which TOML cannot hold", p.display()))
}

/// A section owned by another module: keys rendered by serde, each preceded by its meaning (where
/// known here) and its default.
fn sub_table<T: Serialize>(
    out: &mut String,
    name: &str,
    about: &str,
    value: &T,
    default: &T,
) -> std::result::Result<(), String> {
    let table = toml::Table::try_from(value).map_err(|e| format!("[{name}]: {e}"))?;
    let defaults = toml::Table::try_from(default).map_err(|e| format!("[{name}]: {e}"))?;
    writeln!(out, "\n# {about}").ok();
    writeln!(out, "[{name}]").ok();
    for (key, v) in &table {
        let meaning = key_doc(name, key).map(|d| format!("{d} ")).unwrap_or_default();
        match defaults.get(key) {
            Some(d) => writeln!(out, "# {meaning}Default {}.", inline(d)).ok(),
            None => writeln!(out, "# {meaning}Default: unset.").ok(),
        };
        writeln!(out, "{key} = {}", inline(v)).ok();
    }
    Ok(())
}

/// One-line TOML for a value (nested tables become inline tables).
fn inline(v: &toml::Value) -> String {
    match v {
        toml::Value::Table(t) => {
            let parts: Vec<String> = t.iter().map(|(k, v)| format!("{k} = {}", inline(v))).collect();
            format!("{{ {} }}", parts.join(", "))
        }
        toml::Value::Array(a) => {
            let parts: Vec<String> = a.iter().map(inline).collect();
            format!("[{}]", parts.join(", "))
        }
        other => other.to_string(),
    }
}

/// The meaning of every key of `planeforge.toml`, one line each (written above the key by `save`;
/// a test requires one for every serialised key).
pub fn key_doc(table: &str, key: &str) -> Option<&'static str> {
    Some(match (table, key) {
        ("workspace", "path") => "COLMAP workspace, relative to the project folder.",
        ("workspace", "model") => "Sparse sub-model to use (sparse/<model>); unset = the one with most images.",
        ("workspace", "depth") => "Dense maps to prefer: \"geometric\" or \"photometric\".",
        ("workspace", "timestamps") => "File giving the frame order by time; unset = natural sort of image names.",
        ("scale", "factor") => "Metres per model unit.",
        ("scale", "camera_height") => "Height of the camera above the road in metres.",
        ("scale", "poses") => "COLMAP model folder with metric poses of the same images.",
        ("fit", "max_depth_m") => "Pixels farther than this (metres) are removed from a plane.",
        ("fit", "min_kept_fraction") => "A plane keeping less than this fraction of its labelled area is dropped.",
        ("fit", "threshold_rel") => {
            "Inlier threshold relative to depth (distance <= threshold_rel*depth + threshold_abs_m)."
        }
        ("fit", "threshold_abs_m") => "Absolute part of the inlier threshold, metres.",
        ("fit", "ransac_iterations") => "RANSAC iterations per plane.",
        ("fit", "seed") => "Seed of the random generator (same seed, same planes).",
        ("fit", "normal_cos_min") => "Smallest |cos| between a pixel's normal and the plane for an inlier.",
        ("fit", "pixel_offset") => "Sub-pixel position back-projected: 0.5 = pixel centre, 0 = COLMAP MVS.",
        ("fit", "estimate_normals") => "Without a normal map, estimate normals from the depth around each pixel.",
        ("fit", "missing_depth_counts_as_removed") => {
            "Count labelled pixels without depth as removed for the kept-fraction rule."
        }
        ("fit", "min_points") => "Fewer kept pixels than this and the region has no plane.",
        ("propagate", "method") => "\"claim\" or \"classic\" propagation.",
        ("propagate", "ahead") => "Frames after each key frame that take its planes.",
        ("propagate", "behind") => "Frames before each key frame that take its planes.",
        ("propagate", "depth_rel") => {
            "A pixel lies on a plane when |map depth - plane depth| <= depth_rel*depth + depth_abs_m."
        }
        ("propagate", "depth_abs_m") => "Absolute part of that tolerance, metres.",
        ("propagate", "normal_max_deg") => "Largest angle between a pixel's normal and the plane normal, degrees.",
        ("propagate", "normal_sigma_deg") => {
            "Noise of a map normal, degrees (weight of normals against depths in refits)."
        }
        ("propagate", "normals_from_depth") => "Estimate normals from depth when the workspace has no normal maps.",
        ("propagate", "min_inlier_ratio") => {
            "A key-frame region is one plane only when at least this fraction of its pixels with depth lie on it ..."
        }
        ("propagate", "min_support") => "... and those pixels are at least this fraction of its labelled pixels.",
        ("propagate", "consensus_max_deg") => {
            "Key-frame fits of one plane id differing from the best-supported one by more than this (degrees) do not set it."
        }
        ("propagate", "fill_holes") => "Fill pixels without depth inside a plane's extent with the nearest plane.",
        ("propagate", "see_through") => {
            "Give a plane the pixels behind it inside its extent that its own pixels enclose (glass, uncut openings)."
        }
        ("propagate", "fill_colour_max") => {
            "Holes in the depth are judged by the image: largest colour step (8-bit) a fill crosses; 0 = depth alone."
        }
        ("propagate", "fill_run_px") => "Growth into holes stops this many pixels from the nearest pixel with depth.",
        ("propagate", "fatten_px") => {
            "Depth maps bleed an occluder's depth this many pixels over the background; that band goes back to the plane behind."
        }
        ("propagate", "grow") => "Grow planes from their extent over connected pixels that lie on them.",
        ("propagate", "grow_m") => "How far (metres, in the plane) growth may leave the extent's bounding box.",
        ("propagate", "refine") => "Refine plane parameters over every target frame that sees them.",
        ("propagate", "refine_stride") => "Pixel stride of the refinement pass.",
        ("propagate", "merge_max_deg") => {
            "Planes of different key frames merge when normals differ by at most this (degrees)."
        }
        ("propagate", "merge_min_overlap") => "Smallest extent overlap (fraction of the smaller) for that merge.",
        ("propagate", "class_prior_max_deg") => {
            "A key-frame fit this far (degrees) from its class (facades vertical, sidewalks parallel to the road) is not used; 0 = off."
        }
        ("propagate", "near_m") => "Near clipping distance for projecting extents, metres.",
        ("propagate", "review_residual_m") => {
            "Review a frame when its mean plane-vs-map depth residual exceeds this (m) ..."
        }
        ("propagate", "review_rel") => "... plus this fraction of the mean depth of its planar pixels.",
        ("propagate", "review_min_coverage") => {
            "Review a frame when a plane covers less than this of its predicted area."
        }
        ("propagate", "close_radius") => "Classic: radius (pixels) of the closing of each plane's mask.",
        ("propagate", "photometric_rel") => {
            "Classic: drop pixels whose geometric and photometric depths differ by more than this fraction."
        }
        _ => return None,
    })
}

/// 1-based line and column of a byte offset.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text.as_bytes()[..offset];
    let line = before.iter().filter(|&&c| c == b'\n').count() + 1;
    let col = offset - before.iter().rposition(|&c| c == b'\n').map(|i| i + 1).unwrap_or(0) + 1;
    (line, col)
}

/// Line of `key = ...` inside `[table]`, for errors found after parsing.
fn line_of_key(text: &str, table: &str, key: &str) -> Option<usize> {
    let mut current = String::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.starts_with('[') {
            current = line.trim_start_matches('[').split(']').next().unwrap_or("").trim().to_string();
            continue;
        }
        if current == table {
            if let Some(rest) = line.strip_prefix(key) {
                if rest.trim_start().starts_with('=') {
                    return Some(i + 1);
                }
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    fn project() -> tempfile::TempDir {
        tempfile::tempdir().unwrap()
    }

    #[test]
    fn save_then_load_gives_the_same_settings() {
        let dir = project();
        let mut s = Settings::for_project(dir.path());
        s.workspace.path = PathBuf::from("../ws \"quoted\"");
        s.workspace.model = Some("1".into());
        s.workspace.depth = "photometric".into();
        s.workspace.timestamps = Some(PathBuf::from("times.txt"));
        s.scale.camera_height = Some(2.15);
        s.fit.max_depth_m = 35.5;
        s.save().unwrap();
        let text = std::fs::read_to_string(dir.path().join(CONFIG_FILE)).unwrap();
        let back = Settings::load(dir.path()).unwrap();
        assert_eq!(back.workspace, s.workspace);
        assert_eq!(back.scale, s.scale);
        assert_eq!(back.fit.max_depth_m, 35.5);
        assert_eq!(back.project_dir, dir.path());
        // Every key line is preceded by a comment line.
        let lines: Vec<&str> = text.lines().collect();
        for (i, l) in lines.iter().enumerate() {
            if !l.starts_with('#') && !l.starts_with('[') && !l.is_empty() {
                assert!(lines[i - 1].starts_with('#'), "key without comment: {l}\n{text}");
            }
        }
        assert!(text.contains("# factor = 1.0"), "{text}");
        assert!(text.contains("camera_height = 2.15"), "{text}");
    }

    #[test]
    fn defaults_round_trip_and_paths_resolve_against_the_project() {
        let dir = project();
        let s = Settings::for_project(dir.path());
        s.save().unwrap();
        let back = Settings::load(dir.path()).unwrap();
        assert_eq!(back.workspace, WorkspaceSettings::default());
        assert_eq!(back.scale, ScaleSettings::default());
        assert_eq!(back.workspace_path(), dir.path().join("colmap"));
        assert_eq!(back.depth_kind().unwrap(), MapKind::Geometric);
    }

    #[test]
    fn syntax_errors_name_file_and_line() {
        let dir = project();
        std::fs::write(dir.path().join(CONFIG_FILE), "[workspace]\npath = \"x\"\ndepth = geometric\n").unwrap();
        let e = Settings::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains(CONFIG_FILE) && e.contains("line 3"), "{e}");
        std::fs::write(dir.path().join(CONFIG_FILE), "[workspace]\npaht = \"x\"\n").unwrap();
        let e = Settings::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("paht"), "{e}");
    }

    #[test]
    fn only_one_scale_source_and_valid_values() {
        let dir = project();
        std::fs::write(dir.path().join(CONFIG_FILE), "[scale]\nfactor = 2.0\n\ncamera_height = 1.5\n").unwrap();
        let e = Settings::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("line 4") && e.contains("at most one"), "{e}");
        std::fs::write(dir.path().join(CONFIG_FILE), "[scale]\nfactor = -2.0\n").unwrap();
        let e = Settings::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("positive"), "{e}");
        std::fs::write(dir.path().join(CONFIG_FILE), "[workspace]\ndepth = \"lidar\"\n").unwrap();
        let e = Settings::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("geometric"), "{e}");
        let mut s = Settings::for_project(dir.path());
        s.scale.factor = Some(1.0);
        s.scale.poses = Some("p".into());
        assert!(s.save().is_err());
    }

    #[test]
    fn every_serialised_key_has_a_doc() {
        // Every optional key set, so that it is serialised too.
        let mut s = Settings::for_project(Path::new("/p"));
        s.workspace.model = Some("0".into());
        s.workspace.timestamps = Some("t.json".into());
        s.scale = ScaleSettings { factor: Some(1.0), camera_height: Some(1.6), poses: Some("gt".into()) };
        let table = toml::Table::try_from(&s).unwrap();
        let mut keys = 0;
        for (section, value) in &table {
            let t = value.as_table().unwrap_or_else(|| panic!("[{section}] is not a table"));
            for key in t.keys() {
                let doc = key_doc(section, key).unwrap_or_else(|| panic!("{section}.{key} has no documentation"));
                assert!(doc.len() > 10, "{section}.{key}: {doc:?}");
                keys += 1;
            }
        }
        assert!(keys > 40, "{keys} keys");
        // And the written file carries a comment above each key of [fit] and [propagate].
        let dir = project();
        Settings::for_project(dir.path()).save().unwrap();
        let text = std::fs::read_to_string(dir.path().join(CONFIG_FILE)).unwrap();
        for key in toml::Table::try_from(crate::fit::FitSettings::default()).unwrap().keys() {
            let doc = key_doc("fit", key).unwrap();
            assert!(text.contains(doc), "fit.{key}: {doc:?} missing from\n{text}");
        }
    }

    /// Each bad value is refused, naming the table, the key and its line.
    #[test]
    fn invalid_values_name_table_key_and_line() {
        let dir = project();
        let cases: &[(&str, &str, &str)] = &[
            ("fit", "max_depth_m", "nan"),
            ("fit", "max_depth_m", "-5"),
            ("fit", "max_depth_m", "inf"),
            ("fit", "ransac_iterations", "0"),
            ("fit", "normal_cos_min", "2"),
            ("fit", "min_kept_fraction", "1.5"),
            ("fit", "threshold_rel", "-0.01"),
            ("fit", "pixel_offset", "nan"),
            ("fit", "min_points", "1"),
            ("propagate", "depth_rel", "nan"),
            ("propagate", "depth_abs_m", "-1"),
            ("propagate", "normal_max_deg", "0"),
            ("propagate", "normal_sigma_deg", "400"),
            ("propagate", "near_m", "0"),
            ("propagate", "min_support", "2"),
            ("propagate", "review_min_coverage", "-0.5"),
            ("propagate", "refine_stride", "0"),
            ("propagate", "grow_m", "nan"),
            ("propagate", "fatten_px", "1000"),
            ("scale", "factor", "1e-300"),
            ("scale", "factor", "nan"),
            ("scale", "factor", "-2"),
            ("scale", "camera_height", "-1.6"),
            ("scale", "camera_height", "1e9"),
        ];
        for (table, key, value) in cases {
            let text = format!("# a comment\n\n[{table}]\n# another\n{key} = {value}\n");
            std::fs::write(dir.path().join(CONFIG_FILE), &text).unwrap();
            let e = Settings::load(dir.path()).map(|_| ()).unwrap_err().to_string();
            assert!(
                e.contains(CONFIG_FILE) && e.contains("line 5") && e.contains(&format!("[{table}] {key}")),
                "{table}.{key} = {value}: {e}"
            );
            // The same value given as an override is named as the override.
            std::fs::write(dir.path().join(CONFIG_FILE), "").unwrap();
            let (k, v) = crate::project::parse_assignment(&format!("{table}.{key}={value}")).unwrap();
            let e = Settings::load_with(dir.path(), &[(k, v)]).map(|_| ()).unwrap_err().to_string();
            assert!(e.contains(&format!("override {table}.{key}")), "--set {table}.{key}={value}: {e}");
        }
    }

    #[test]
    fn unknown_keys_are_refused_in_every_section() {
        let dir = project();
        for table in ["workspace", "scale", "fit", "propagate"] {
            std::fs::write(dir.path().join(CONFIG_FILE), format!("[{table}]\n\nmax_dpeth_m = 40\n")).unwrap();
            let e = Settings::load(dir.path()).map(|_| ()).unwrap_err().to_string();
            assert!(e.contains("line 3") && e.contains("max_dpeth_m"), "[{table}]: {e}");
        }
        std::fs::write(dir.path().join(CONFIG_FILE), "").unwrap();
        let (k, v) = crate::project::parse_assignment("fit.max_dpeth_m=40").unwrap();
        let e = Settings::load_with(dir.path(), &[(k, v)]).map(|_| ()).unwrap_err().to_string();
        assert!(e.contains("override fit.max_dpeth_m") && e.contains("max_dpeth_m"), "{e}");
    }

    #[test]
    fn relative_paths() {
        assert_eq!(relative_to(Path::new("/a/b/ws"), Path::new("/a/c/proj")), Some(PathBuf::from("../../b/ws")));
        assert_eq!(relative_to(Path::new("/a/p/ws"), Path::new("/a/p")), Some(PathBuf::from("ws")));
        assert_eq!(relative_to(Path::new("/a/p"), Path::new("/a/p")), Some(PathBuf::from(".")));
        assert_eq!(relative_to(Path::new("/x/ws"), Path::new("/y/p")), None);
    }
}
