//! `batch.toml`: the sequences of a batch, where each one starts (images, a COLMAP workspace or a
//! project), the stages to run and the settings that differ per sequence. Everything that can be
//! checked without running a stage is checked here, and every problem is reported with its line
//! before anything starts.
//!
//! ```toml
//! stages = ["sfm", "mvs", "init", "propagate", "preview", "export"]
//! [settings]                      # over every project's planeforge.toml
//! fit.max_depth_m = 40
//! [export]                        # the merged export of all sequences
//! format = "planerecover"
//! out = "export"                  # relative to the manifest's folder
//! [[sequence]]
//! name = "street-a"
//! project = "a"                   # an existing project
//! [[sequence]]
//! name = "street-b"
//! images = "imgs/b"               # sfm → mvs → init make batch/tasks/street-b/{colmap,project}
//! camera_params = "1970,1970,970,483"
//! camera_height = 2.15
//! [sequence.settings]
//! propagate.method = "classic"
//! ```
use crate::error::{Error, Problem, Result};
use crate::layout::Layout;
use planeforge_core::export::{resize::Fit, resize::Size, sample::DepthSource, Format};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use toml::Spanned;

/// The stages of a sequence, in the order they run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    Sfm,
    Mvs,
    Init,
    Propagate,
    Preview,
    /// The sequence's part in the merged export (which runs once all tasks are done).
    Export,
}

impl Stage {
    pub const ALL: [Stage; 6] = [Stage::Sfm, Stage::Mvs, Stage::Init, Stage::Propagate, Stage::Preview, Stage::Export];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Sfm => "sfm",
            Stage::Mvs => "mvs",
            Stage::Init => "init",
            Stage::Propagate => "propagate",
            Stage::Preview => "preview",
            Stage::Export => "export",
        }
    }

    fn parse(s: &str) -> Option<Stage> {
        Stage::ALL.into_iter().find(|st| st.name() == s)
    }

    /// Stages that have nothing to work on without key-frame labels.
    pub fn needs_labels(self) -> bool {
        matches!(self, Stage::Propagate | Stage::Preview | Stage::Export)
    }
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Where a sequence starts.
#[derive(Clone, Debug, PartialEq)]
pub enum Source {
    /// A folder of images with known intrinsics: `sfm` makes the workspace.
    Images { dir: PathBuf, camera_model: String, camera_params: Option<Vec<f64>> },
    /// A COLMAP workspace (undistorted: images/, sparse/, optionally stereo/).
    Workspace(PathBuf),
    /// An existing planeforge project.
    Project,
}

/// `planeforge sfm` options.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct SfmOptions {
    pub colmap: Option<String>,
    pub overlap: Option<u32>,
    pub max_image_size: Option<u32>,
    pub max_features: Option<u32>,
}

/// `planeforge mvs` options.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct MvsOptions {
    pub max_image_size: Option<u32>,
    pub sources: Option<u32>,
}

/// `planeforge init` options (at most one scale source).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct InitOptions {
    pub scale: Option<f64>,
    pub camera_height: Option<f64>,
    pub poses: Option<PathBuf>,
    pub model: Option<String>,
    pub depth: Option<String>,
    pub timestamps: Option<PathBuf>,
}

/// `planeforge preview` options, shared by all sequences.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct PreviewOptions {
    pub panel_width: Option<u32>,
    pub depth_range: Option<String>,
    pub sheet_frames: Option<usize>,
    pub sheet_columns: Option<u32>,
}

/// One sequence, resolved: absolute paths, its stages in running order, its settings overrides.
#[derive(Clone, Debug)]
pub struct Sequence {
    /// Position in the manifest (the Slurm array index).
    pub index: usize,
    pub name: String,
    /// Line of the entry's `name`.
    pub line: usize,
    pub source: Source,
    /// The project the later stages run on: given, or `batch/tasks/<name>/project`.
    pub project: PathBuf,
    /// Whether `project` was named in the manifest (a project batch did not make).
    pub project_given: bool,
    /// The workspace `sfm` writes (`batch/tasks/<name>/colmap`), for an images entry.
    pub sfm_workspace: Option<PathBuf>,
    /// The undistorted workspace `mvs` and `init` read.
    pub workspace: Option<PathBuf>,
    pub stages: Vec<Stage>,
    /// `table.key = value` over planeforge.toml: the manifest's `[settings]`, then the entry's.
    pub settings: Vec<(String, toml::Value)>,
    pub sfm: SfmOptions,
    pub mvs: MvsOptions,
    pub init: InitOptions,
}

impl Sequence {
    pub fn has(&self, stage: Stage) -> bool {
        self.stages.contains(&stage)
    }

    /// The `--set TABLE.KEY=VALUE` arguments of the settings overrides.
    pub fn set_args(&self) -> Vec<String> {
        set_args(&self.settings)
    }
}

/// `--set` arguments, values in TOML syntax.
pub fn set_args(settings: &[(String, toml::Value)]) -> Vec<String> {
    settings.iter().flat_map(|(k, v)| ["--set".to_string(), format!("{k}={v}")]).collect()
}

/// The merged export: a format, a folder and the export's own options as flags.
#[derive(Clone, Debug, PartialEq)]
pub struct ExportSpec {
    pub format: Format,
    pub out: PathBuf,
    /// Flags for `planeforge export` beyond format and folder, in a fixed order.
    pub flags: Vec<String>,
}

#[derive(Clone, Debug)]
pub struct Manifest {
    /// The manifest file, absolute.
    pub path: PathBuf,
    /// Its folder: relative paths start here.
    pub dir: PathBuf,
    pub layout: Layout,
    pub sequences: Vec<Sequence>,
    pub export: Option<ExportSpec>,
    /// The manifest's own `[settings]` (also included in each sequence's).
    pub settings: Vec<(String, toml::Value)>,
    pub preview: PreviewOptions,
}

/// Which entries' folders are checked on disk.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Check {
    /// Every entry (before a batch starts).
    All,
    /// Only this entry (a task on a cluster node: another entry's folder is not its business).
    Entry(usize),
    /// The file alone, nothing on disk.
    FileOnly,
}

impl Manifest {
    /// Reads and checks a manifest; every problem found is reported at once.
    pub fn load(path: &Path, check: Check) -> Result<Manifest> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        let path = std::fs::canonicalize(path).map_err(|e| Error::io(path, e))?;
        Manifest::parse(&path, &text, check)
    }

    /// Parses `text` as the manifest at `path` (absolute).
    pub fn parse(path: &Path, text: &str, check: Check) -> Result<Manifest> {
        let dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let fail = |problems: Vec<Problem>| Error::Manifest { path: path.to_path_buf(), problems };
        let raw: RawManifest = toml::from_str(text).map_err(|e| fail(vec![locate(text, &e)]))?;
        let mut p = Problems { text, list: Vec::new() };
        let layout = Layout::new(dir.join(crate::layout::BATCH_DIR));

        let global_stages = match &raw.stages {
            Some(s) => parse_stages(&mut p, s),
            None => {
                p.at(
                    0,
                    "`stages` is missing: list the stages to run, e.g. stages = [\"propagate\", \"export\"]".into(),
                );
                Vec::new()
            }
        };
        let settings = match &raw.settings {
            Some(t) => flatten_settings(&mut p, t, "settings"),
            None => Vec::new(),
        };
        let sfm_defaults = raw.sfm.clone().unwrap_or_default();
        let mvs_defaults = raw.mvs.clone().unwrap_or_default();
        let export = raw.export.as_ref().and_then(|e| parse_export(&mut p, &dir, e));
        let preview = raw.preview.as_ref().map(|r| parse_preview(&mut p, r)).unwrap_or_default();

        if raw.sequence.is_empty() {
            p.at(0, "no [[sequence]] entries: add one per sequence (name plus project, images or workspace)".into());
        }
        let mut seen: BTreeMap<String, usize> = BTreeMap::new();
        let mut sequences = Vec::new();
        for (index, entry) in raw.sequence.iter().enumerate() {
            let name_line = p.line(entry.get_ref().name.span().start);
            let name = entry.get_ref().name.get_ref().trim().to_string();
            let what = format!("sequence {} ({name:?})", index + 1);
            check_name(&mut p, name_line, &what, &name);
            if let Some(first) = seen.get(&name) {
                p.at(
                    name_line,
                    format!("{what}: the name is already used by the sequence at line {first}; names must be unique"),
                );
            } else {
                seen.insert(name.clone(), name_line);
            }
            let checked = match check {
                Check::All => true,
                Check::Entry(i) => i == index,
                Check::FileOnly => false,
            };
            if let Some(seq) = parse_sequence(
                &mut p,
                SequenceInput {
                    index,
                    what: &what,
                    name: &name,
                    line: name_line,
                    raw: entry.get_ref(),
                    dir: &dir,
                    layout: &layout,
                    global_stages: &global_stages,
                    global_settings: &settings,
                    sfm_defaults: &sfm_defaults,
                    mvs_defaults: &mvs_defaults,
                    check_disk: checked,
                },
            ) {
                if seq.has(Stage::Export) && export.is_none() && raw.export.is_none() {
                    p.at(name_line, format!("{what}: the export stage needs an [export] table (format and out)"));
                }
                sequences.push(seq);
            }
        }
        if let Check::Entry(i) = check {
            if i >= raw.sequence.len() {
                p.at(
                    0,
                    format!(
                        "no sequence at index {i}: the manifest has {} (0 to {})",
                        raw.sequence.len(),
                        raw.sequence.len().saturating_sub(1)
                    ),
                );
            }
        }
        if !p.list.is_empty() {
            return Err(fail(p.list));
        }
        Ok(Manifest { path: path.to_path_buf(), dir, layout, sequences, export, settings, preview })
    }

    /// Whether any sequence takes part in the merged export.
    pub fn merges(&self) -> bool {
        self.export.is_some() && self.sequences.iter().any(|s| s.has(Stage::Export))
    }
}

// ---------------------------------------------------------------------------------------------
// The file as written.

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawManifest {
    stages: Option<Spanned<Vec<Spanned<String>>>>,
    settings: Option<Spanned<toml::Table>>,
    sfm: Option<RawSfm>,
    mvs: Option<RawMvs>,
    export: Option<Spanned<RawExport>>,
    preview: Option<RawPreview>,
    #[serde(default)]
    sequence: Vec<Spanned<RawSequence>>,
}

#[derive(Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSfm {
    colmap: Option<String>,
    camera_model: Option<Spanned<String>>,
    overlap: Option<Spanned<u32>>,
    max_image_size: Option<u32>,
    max_features: Option<u32>,
}

#[derive(Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawMvs {
    max_image_size: Option<u32>,
    sources: Option<Spanned<u32>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawExport {
    format: Option<Spanned<String>>,
    out: Option<Spanned<String>>,
    size: Option<Spanned<String>>,
    fit: Option<Spanned<String>>,
    depth: Option<Spanned<String>>,
    test_every: Option<Spanned<i64>>,
    test_fraction: Option<Spanned<f64>>,
    seed: Option<u64>,
    split_frames: Option<bool>,
    eval_size: Option<Spanned<String>>,
    jpeg_quality: Option<Spanned<i64>>,
    skip_missing: Option<bool>,
    skip_review: Option<bool>,
    train_list: Option<String>,
    test_list: Option<String>,
    coco_polygons: Option<bool>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPreview {
    panel_width: Option<Spanned<u32>>,
    depth_range: Option<String>,
    sheet_frames: Option<usize>,
    sheet_columns: Option<Spanned<u32>>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum RawParams {
    Text(String),
    List(Vec<f64>),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSequence {
    name: Spanned<String>,
    project: Option<Spanned<String>>,
    images: Option<Spanned<String>>,
    workspace: Option<Spanned<String>>,
    camera_model: Option<Spanned<String>>,
    camera_params: Option<Spanned<RawParams>>,
    stages: Option<Spanned<Vec<Spanned<String>>>>,
    settings: Option<Spanned<toml::Table>>,
    sfm: Option<RawSfm>,
    mvs: Option<RawMvs>,
    scale: Option<Spanned<f64>>,
    camera_height: Option<Spanned<f64>>,
    poses: Option<Spanned<String>>,
    model: Option<String>,
    depth: Option<Spanned<String>>,
    timestamps: Option<Spanned<String>>,
}

/// The same file read loosely, to tell which entry a parse error falls in.
#[derive(Deserialize)]
struct LooseManifest {
    #[serde(default)]
    sequence: Vec<Spanned<toml::Table>>,
}

// ---------------------------------------------------------------------------------------------
// Checks.

struct Problems<'a> {
    text: &'a str,
    list: Vec<Problem>,
}

impl Problems<'_> {
    fn line(&self, offset: usize) -> usize {
        line_of(self.text, offset)
    }
    fn at(&mut self, line: usize, msg: String) {
        self.list.push(Problem { line, msg });
    }
    fn at_span<T>(&mut self, s: &Spanned<T>, msg: String) {
        let line = self.line(s.span().start);
        self.at(line, msg);
    }
}

/// 1-based line of a byte offset.
pub fn line_of(text: &str, offset: usize) -> usize {
    let end = offset.min(text.len());
    text.as_bytes()[..end].iter().filter(|&&b| b == b'\n').count() + 1
}

/// A parse error with its line, and the sequence entry it falls in when it falls in one.
fn locate(text: &str, e: &toml::de::Error) -> Problem {
    let msg = e.message().trim_end().replace('\n', " ");
    let Some(span) = e.span() else {
        return Problem { line: 0, msg };
    };
    let line = line_of(text, span.start);
    let entry = toml::from_str::<LooseManifest>(text).ok().and_then(|loose| {
        let starts: Vec<usize> = loose.sequence.iter().map(|s| s.span().start).collect();
        let i = starts.iter().rposition(|&start| start <= span.start)?;
        // The entry reaches to the next table header that is not one of its own sub-tables.
        let rest = &text[starts[i]..];
        let body_end = rest
            .char_indices()
            .filter(|&(k, _)| k > 0 && rest.as_bytes()[k - 1] == b'\n')
            .map(|(k, _)| k)
            .find(|&k| {
                let l = rest[k..].trim_start();
                l.starts_with('[') && !l.starts_with("[sequence.") && !l.starts_with("[[sequence.")
            })
            .map_or(text.len(), |k| starts[i] + k);
        (span.start < body_end).then(|| {
            let name = loose.sequence[i].get_ref().get("name").and_then(|v| v.as_str()).map(|n| format!(" ({n:?})"));
            format!("sequence {}{}", i + 1, name.unwrap_or_default())
        })
    });
    match entry {
        Some(what) => Problem { line, msg: format!("{what}: {msg}") },
        None => Problem { line, msg },
    }
}

fn check_name(p: &mut Problems<'_>, line: usize, what: &str, name: &str) {
    if name.is_empty() {
        p.at(line, format!("{what}: the name is empty"));
    } else if name.starts_with('.')
        || !name.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
        || name.len() > 100
    {
        p.at(
            line,
            format!(
                "{what}: names become folder names under batch/tasks/: use letters, digits, '-', '_' and '.' (not first), at most 100"
            ),
        );
    }
}

fn parse_stages(p: &mut Problems<'_>, raw: &Spanned<Vec<Spanned<String>>>) -> Vec<Stage> {
    let mut out = Vec::new();
    for s in raw.get_ref() {
        match Stage::parse(s.get_ref().trim()) {
            Some(st) if out.contains(&st) => p.at_span(s, format!("stage {st} is listed twice")),
            Some(st) => out.push(st),
            None => p.at_span(
                s,
                format!(
                    "unknown stage {:?}: expected any of {}",
                    s.get_ref(),
                    Stage::ALL.iter().map(|s| s.name()).collect::<Vec<_>>().join(", ")
                ),
            ),
        }
    }
    if raw.get_ref().is_empty() {
        p.at_span(raw, "the stage list is empty".into());
    }
    out.sort();
    out
}

/// `[settings]` tables → `table.key` pairs.
fn flatten_settings(p: &mut Problems<'_>, raw: &Spanned<toml::Table>, what: &str) -> Vec<(String, toml::Value)> {
    let mut out = Vec::new();
    for (table, value) in raw.get_ref() {
        let Some(keys) = value.as_table() else {
            p.at_span(
                raw,
                format!(
                    "{what}.{table}: settings are TABLE.KEY = VALUE, as in planeforge.toml (e.g. fit.max_depth_m = 40)"
                ),
            );
            continue;
        };
        for (key, v) in keys {
            if v.is_table() {
                p.at_span(raw, format!("{what}.{table}.{key}: planeforge.toml has no tables this deep"));
                continue;
            }
            out.push((format!("{table}.{key}"), v.clone()));
        }
    }
    out
}

fn resolve(dir: &Path, raw: &str) -> PathBuf {
    let p = Path::new(raw);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        dir.join(p)
    }
}

fn parse_export(p: &mut Problems<'_>, dir: &Path, raw: &Spanned<RawExport>) -> Option<ExportSpec> {
    let e = raw.get_ref();
    let mut ok = true;
    let format = match &e.format {
        Some(f) => match f.get_ref().parse::<Format>() {
            Ok(f) => Some(f),
            Err(msg) => {
                p.at_span(f, format!("export.format: {msg}"));
                None
            }
        },
        None => {
            p.at_span(raw, "[export] needs `format` (planerecover, planercnn, planeae, labelme or coco)".into());
            None
        }
    };
    let out = match &e.out {
        Some(o) if !o.get_ref().trim().is_empty() => Some(resolve(dir, o.get_ref())),
        _ => {
            p.at_span(raw, "[export] needs `out`, the folder of the merged export (relative to the manifest)".into());
            None
        }
    };
    let mut flags = Vec::new();
    let mut text_flag = |p: &mut Problems<'_>,
                         v: &Option<Spanned<String>>,
                         flag: &str,
                         check: &dyn Fn(&str) -> std::result::Result<(), String>| {
        if let Some(v) = v {
            match check(v.get_ref()) {
                Ok(()) => flags.extend([flag.to_string(), v.get_ref().clone()]),
                Err(msg) => {
                    p.at_span(v, format!("export.{}: {msg}", &flag[2..].replace('-', "_")));
                    ok = false;
                }
            }
        }
    };
    text_flag(p, &e.size, "--size", &|s| s.parse::<Size>().map(|_| ()));
    text_flag(p, &e.fit, "--fit", &|s| s.parse::<Fit>().map(|_| ()));
    text_flag(p, &e.depth, "--depth", &|s| s.parse::<DepthSource>().map(|_| ()));
    text_flag(p, &e.eval_size, "--eval-size", &|s| s.parse::<Size>().map(|_| ()));
    match (&e.test_every, &e.test_fraction) {
        (Some(k), Some(_)) => {
            p.at_span(k, "export: test_every and test_fraction exclude each other".into());
            ok = false;
        }
        (Some(k), None) if *k.get_ref() < 1 => {
            p.at_span(k, format!("export.test_every must be at least 1, got {}", k.get_ref()));
            ok = false;
        }
        (Some(k), None) => flags.extend(["--test-every".into(), k.get_ref().to_string()]),
        (None, Some(f)) if !(0.0..1.0).contains(f.get_ref()) => {
            p.at_span(f, format!("export.test_fraction must be within [0, 1), got {}", f.get_ref()));
            ok = false;
        }
        (None, Some(f)) => flags.extend(["--test-fraction".into(), f.get_ref().to_string()]),
        (None, None) => {}
    }
    if let Some(s) = e.seed {
        flags.extend(["--seed".into(), s.to_string()]);
    }
    if let Some(q) = &e.jpeg_quality {
        if (1..=100).contains(q.get_ref()) {
            flags.extend(["--jpeg-quality".into(), q.get_ref().to_string()]);
        } else {
            p.at_span(q, format!("export.jpeg_quality must be within 1..=100, got {}", q.get_ref()));
            ok = false;
        }
    }
    for (on, flag) in [
        (e.split_frames, "--split-frames"),
        (e.skip_missing, "--skip-missing"),
        (e.skip_review, "--skip-review"),
        (e.coco_polygons, "--coco-polygons"),
    ] {
        if on == Some(true) {
            flags.push(flag.into());
        }
    }
    if e.coco_polygons == Some(true) && format.is_some_and(|f| f != Format::Coco) {
        p.at_span(raw, "export.coco_polygons only applies to format = \"coco\"".into());
        ok = false;
    }
    for (v, flag) in [(&e.train_list, "--train-list"), (&e.test_list, "--test-list")] {
        if let Some(v) = v {
            flags.extend([flag.to_string(), v.clone()]);
        }
    }
    match (format, out, ok) {
        (Some(format), Some(out), true) => Some(ExportSpec { format, out, flags }),
        _ => None,
    }
}

fn parse_preview(p: &mut Problems<'_>, r: &RawPreview) -> PreviewOptions {
    for v in [&r.panel_width, &r.sheet_columns].into_iter().flatten() {
        if *v.get_ref() == 0 {
            p.at_span(v, "preview: widths and column counts must be at least 1".into());
        }
    }
    PreviewOptions {
        panel_width: r.panel_width.as_ref().map(|v| *v.get_ref()),
        depth_range: r.depth_range.clone(),
        sheet_frames: r.sheet_frames,
        sheet_columns: r.sheet_columns.as_ref().map(|v| *v.get_ref()),
    }
}

struct SequenceInput<'a> {
    index: usize,
    what: &'a str,
    name: &'a str,
    line: usize,
    raw: &'a RawSequence,
    dir: &'a Path,
    layout: &'a Layout,
    global_stages: &'a [Stage],
    global_settings: &'a [(String, toml::Value)],
    sfm_defaults: &'a RawSfm,
    mvs_defaults: &'a RawMvs,
    check_disk: bool,
}

const CAMERA_MODELS: [&str; 2] = ["PINHOLE", "SIMPLE_RADIAL"];

fn parse_sequence(p: &mut Problems<'_>, s: SequenceInput<'_>) -> Option<Sequence> {
    let r = s.raw;
    let what = s.what;
    let before = p.list.len();
    let stages = match &r.stages {
        Some(own) => parse_stages(p, own),
        None => s.global_stages.to_vec(),
    };
    let task = s.layout.task(s.name);

    // Where it starts.
    let source = match (&r.images, &r.workspace) {
        (Some(_), Some(w)) => {
            p.at_span(w, format!("{what}: give images or workspace, not both"));
            None
        }
        (Some(images), None) => {
            let dir = resolve(s.dir, images.get_ref());
            if s.check_disk && !dir.is_dir() {
                p.at_span(images, format!("{what}: images folder {} not found", dir.display()));
            }
            let camera_model = r
                .camera_model
                .as_ref()
                .or(s.sfm_defaults.camera_model.as_ref())
                .map(|m| (m.get_ref().to_ascii_uppercase(), Some(m)))
                .unwrap_or(("PINHOLE".into(), None));
            if !CAMERA_MODELS.contains(&camera_model.0.as_str()) {
                let msg = format!("{what}: camera_model {:?}: expected PINHOLE or SIMPLE_RADIAL", camera_model.0);
                match camera_model.1 {
                    Some(span) => p.at_span(span, msg),
                    None => p.at(s.line, msg),
                }
            }
            let camera_params = r.camera_params.as_ref().and_then(|cp| match parse_params(cp.get_ref()) {
                Ok(v) if v.len() == 4 && v.iter().all(|x| x.is_finite()) && v[0] > 0.0 => Some(v),
                Ok(_) => {
                    p.at_span(cp, format!("{what}: camera_params takes four finite numbers (PINHOLE fx,fy,cx,cy; SIMPLE_RADIAL f,cx,cy,k), focal lengths positive"));
                    None
                }
                Err(msg) => {
                    p.at_span(cp, format!("{what}: camera_params: {msg}"));
                    None
                }
            });
            Some(Source::Images { dir, camera_model: camera_model.0, camera_params })
        }
        (None, Some(ws)) => {
            let dir = resolve(s.dir, ws.get_ref());
            if s.check_disk && !dir.is_dir() {
                p.at_span(ws, format!("{what}: workspace folder {} not found", dir.display()));
            }
            Some(Source::Workspace(dir))
        }
        (None, None) if r.project.is_some() => Some(Source::Project),
        (None, None) => {
            p.at(s.line, format!("{what}: give project, images (with camera_params) or workspace"));
            None
        }
    };
    let source = source?;
    let images_only = ["camera_model", "camera_params"];
    if !matches!(source, Source::Images { .. }) {
        for (given, key) in [(r.camera_model.is_some(), images_only[0]), (r.camera_params.is_some(), images_only[1])] {
            if given {
                p.at(s.line, format!("{what}: {key} applies only to an images entry"));
            }
        }
    }
    if matches!(source, Source::Project) {
        for (given, key) in [
            (r.scale.is_some(), "scale"),
            (r.camera_height.is_some(), "camera_height"),
            (r.poses.is_some(), "poses"),
            (r.model.is_some(), "model"),
            (r.depth.is_some(), "depth"),
            (r.timestamps.is_some(), "timestamps"),
        ] {
            if given {
                p.at(
                    s.line,
                    format!("{what}: {key} is an init option; the project exists already (set it in its planeforge.toml or in [sequence.settings])"),
                );
            }
        }
    }

    let project_given = r.project.is_some();
    let project = match &r.project {
        Some(pr) => resolve(s.dir, pr.get_ref()),
        None => task.project(),
    };
    let sfm_workspace = matches!(source, Source::Images { .. }).then(|| task.colmap());
    let workspace = match &source {
        Source::Images { .. } => Some(task.colmap().join("dense")),
        Source::Workspace(w) => Some(w.clone()),
        Source::Project => None,
    };

    // What must already exist, given the stages that run.
    if s.check_disk {
        let has = |st: Stage| stages.contains(&st);
        let config = project.join(planeforge_core::settings::CONFIG_FILE);
        let project_span = r.project.as_ref().map(|x| p.line(x.span().start)).unwrap_or(s.line);
        match &source {
            Source::Project if !project.is_dir() => {
                p.at(project_span, format!("{what}: project folder {} not found", project.display()))
            }
            Source::Project if !config.is_file() => p.at(
                project_span,
                format!(
                    "{what}: {} has no planeforge.toml (make it with `planeforge init`, or give images/workspace and the init stage)",
                    project.display()
                ),
            ),
            Source::Images { .. } if !has(Stage::Sfm) && (has(Stage::Mvs) || has(Stage::Init)) => {
                let ws = workspace.clone().unwrap_or_default();
                if !ws.join("sparse").is_dir() {
                    p.at(
                        s.line,
                        format!("{what}: mvs/init need the workspace that sfm writes ({}), and sfm is not among the stages", ws.display()),
                    );
                }
            }
            _ => {}
        }
        let later = has(Stage::Propagate) || has(Stage::Preview) || has(Stage::Export);
        if !matches!(source, Source::Project) && later && !has(Stage::Init) && !config.is_file() {
            p.at(
                project_span,
                format!("{what}: {} has no planeforge.toml yet and init is not among the stages", project.display()),
            );
        }
    }

    // Init options.
    let scale_sources = [r.scale.is_some(), r.camera_height.is_some(), r.poses.is_some()];
    if scale_sources.iter().filter(|&&b| b).count() > 1 {
        p.at(s.line, format!("{what}: give at most one of scale, camera_height and poses"));
    }
    for v in [&r.scale, &r.camera_height].into_iter().flatten() {
        if !(v.get_ref().is_finite() && *v.get_ref() > 0.0) {
            p.at_span(v, format!("{what}: scale and camera_height must be positive numbers, got {}", v.get_ref()));
        }
    }
    if let Some(d) = &r.depth {
        if !matches!(d.get_ref().as_str(), "geometric" | "photometric") {
            p.at_span(d, format!("{what}: depth {:?}: expected geometric or photometric", d.get_ref()));
        }
    }
    let init = InitOptions {
        scale: r.scale.as_ref().map(|v| *v.get_ref()),
        camera_height: r.camera_height.as_ref().map(|v| *v.get_ref()),
        poses: r.poses.as_ref().map(|v| resolve(s.dir, v.get_ref())),
        model: r.model.clone(),
        depth: r.depth.as_ref().map(|v| v.get_ref().clone()),
        timestamps: r.timestamps.as_ref().map(|v| resolve(s.dir, v.get_ref())),
    };
    if s.check_disk {
        for (path, raw) in [(&init.poses, &r.poses), (&init.timestamps, &r.timestamps)] {
            if let (Some(path), Some(raw)) = (path, raw) {
                if !path.exists() {
                    p.at_span(raw, format!("{what}: {} not found", path.display()));
                }
            }
        }
    }

    let own_sfm = r.sfm.clone().unwrap_or_default();
    let sfm_raw = RawSfm {
        colmap: own_sfm.colmap.or(s.sfm_defaults.colmap.clone()),
        camera_model: None,
        overlap: own_sfm.overlap.or(s.sfm_defaults.overlap.clone()),
        max_image_size: own_sfm.max_image_size.or(s.sfm_defaults.max_image_size),
        max_features: own_sfm.max_features.or(s.sfm_defaults.max_features),
    };
    if own_sfm.camera_model.is_some() {
        p.at(s.line, format!("{what}: camera_model belongs on the entry itself, not in its [sfm] table"));
    }
    if let Some(o) = &sfm_raw.overlap {
        if *o.get_ref() == 0 {
            p.at_span(o, format!("{what}: sfm.overlap must be at least 1"));
        }
    }
    let sfm = SfmOptions {
        colmap: sfm_raw.colmap,
        overlap: sfm_raw.overlap.map(|o| *o.get_ref()),
        max_image_size: sfm_raw.max_image_size,
        max_features: sfm_raw.max_features,
    };
    let own_mvs = r.mvs.clone().unwrap_or_default();
    let sources = own_mvs.sources.or(s.mvs_defaults.sources.clone());
    if let Some(k) = &sources {
        if *k.get_ref() == 0 {
            p.at_span(k, format!("{what}: mvs.sources must be at least 1"));
        }
    }
    let mvs = MvsOptions {
        max_image_size: own_mvs.max_image_size.or(s.mvs_defaults.max_image_size),
        sources: sources.map(|k| *k.get_ref()),
    };

    let mut settings = s.global_settings.to_vec();
    if let Some(own) = &r.settings {
        let label = format!("{what}: settings");
        settings.extend(flatten_settings(p, own, &label));
    }
    if p.list.len() > before {
        return None;
    }
    Some(Sequence {
        index: s.index,
        name: s.name.to_string(),
        line: s.line,
        source,
        project,
        project_given,
        sfm_workspace,
        workspace,
        stages,
        settings,
        sfm,
        mvs,
        init,
    })
}

fn parse_params(raw: &RawParams) -> std::result::Result<Vec<f64>, String> {
    match raw {
        RawParams::List(v) => Ok(v.clone()),
        RawParams::Text(t) => t
            .split(',')
            .map(|x| {
                x.trim()
                    .parse::<f64>()
                    .map_err(|_| format!("{:?} is not a number (expected \"fx,fy,cx,cy\")", x.trim()))
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Manifest> {
        Manifest::parse(Path::new("/nowhere/batch.toml"), text, Check::FileOnly)
    }

    fn problems(text: &str) -> Vec<Problem> {
        match parse(text) {
            Err(Error::Manifest { problems, .. }) => problems,
            Err(e) => panic!("unexpected error {e}"),
            Ok(_) => panic!("accepted:\n{text}"),
        }
    }

    const GOOD: &str = r#"
stages = ["export", "propagate"]
[settings]
fit.max_depth_m = 40
[export]
format = "planerecover"
out = "export"
test_fraction = 0.2
[[sequence]]
name = "street-a"
project = "a"
[sequence.settings]
propagate.method = "classic"
[[sequence]]
name = "street-b"
images = "/data/b"
camera_params = "1970,1970,970,483"
camera_height = 2.15
stages = ["sfm", "init", "propagate"]
"#;

    #[test]
    fn a_manifest_resolves_paths_stages_and_settings() {
        let m = Manifest::parse(Path::new("/data/batch.toml"), GOOD, Check::Entry(0));
        // Entry 0 is checked on disk: its project /data/a does not exist.
        let Err(Error::Manifest { problems, .. }) = m else { panic!("missing project must be reported") };
        assert_eq!(problems.len(), 1, "{problems:?}");
        assert_eq!(problems[0].line, 11, "{problems:?}");
        assert!(
            problems[0].msg.contains("sequence 1 (\"street-a\")") && problems[0].msg.contains("not found"),
            "{problems:?}"
        );
        let m = Manifest::parse(Path::new("/data/batch.toml"), GOOD, Check::Entry(5));
        let Err(Error::Manifest { problems, .. }) = m else { panic!("index out of range must be reported") };
        assert!(problems[0].msg.contains("no sequence at index 5"), "{problems:?}");

        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("a")).unwrap();
        std::fs::write(dir.path().join("a/planeforge.toml"), "").unwrap();
        let text = GOOD.replace("/data/b", &dir.path().join("b").display().to_string());
        std::fs::create_dir_all(dir.path().join("b")).unwrap();
        let m = Manifest::parse(&dir.path().join("batch.toml"), &text, Check::All).unwrap();
        assert_eq!(m.sequences.len(), 2);
        let a = &m.sequences[0];
        assert_eq!(a.stages, vec![Stage::Propagate, Stage::Export], "pipeline order");
        assert_eq!(a.project, dir.path().join("a"));
        assert_eq!(a.source, Source::Project);
        assert_eq!(
            a.set_args(),
            vec!["--set", "fit.max_depth_m=40", "--set", "propagate.method=\"classic\""],
            "global settings first, then the entry's"
        );
        let b = &m.sequences[1];
        assert_eq!(b.stages, vec![Stage::Sfm, Stage::Init, Stage::Propagate]);
        assert_eq!(b.project, dir.path().join("batch/tasks/street-b/project"));
        assert_eq!(b.workspace.as_deref(), Some(dir.path().join("batch/tasks/street-b/colmap/dense").as_path()));
        assert_eq!(b.init.camera_height, Some(2.15));
        match &b.source {
            Source::Images { camera_params, camera_model, .. } => {
                assert_eq!(camera_params.as_deref(), Some(&[1970.0, 1970.0, 970.0, 483.0][..]));
                assert_eq!(camera_model, "PINHOLE");
            }
            other => panic!("{other:?}"),
        }
        let e = m.export.unwrap();
        assert_eq!(e.format, Format::PlaneRecover);
        assert_eq!(e.out, dir.path().join("export"));
        assert_eq!(e.flags, vec!["--test-fraction", "0.2"]);
    }

    #[test]
    fn an_unknown_key_names_its_entry_and_line() {
        let text = "stages = [\"propagate\"]\n[[sequence]]\nname = \"a\"\nproject = \"a\"\n[[sequence]]\nname = \"b\"\nprojct = \"b\"\n";
        let p = problems(text);
        assert_eq!(p.len(), 1);
        assert_eq!(p[0].line, 7, "{p:?}");
        assert!(p[0].msg.starts_with("sequence 2 (\"b\"): unknown field `projct`"), "{p:?}");
        let p = problems("stages = [\"propagate\"]\n[[sequence]]\nname = \"a\"\nproject = \"a\"\n[sequence.settings]\nfit.x = 1\n[export]\nformat = \"coco\"\nout = \"o\"\nbogus = 1\n");
        assert_eq!(p[0].line, 10, "{p:?}");
        assert!(p[0].msg.starts_with("unknown field `bogus`"), "a table after the entries is not theirs: {p:?}");
        let p = problems(
            "stages = [\"propagate\"]\n[[sequence]]\nname = \"a\"\nproject = \"a\"\n[sequence.sfm]\noverlp = 3\n",
        );
        assert!(
            p[0].msg.starts_with("sequence 1 (\"a\"): unknown field `overlp`"),
            "a sub-table is the entry's: {p:?}"
        );
        let p = problems("stages = [\"propagate\"]\nstagse = 1\n");
        assert_eq!(p[0].line, 2, "{p:?}");
        assert!(p[0].msg.contains("unknown field `stagse`"), "{p:?}");
    }

    #[test]
    fn duplicate_names_unknown_stages_and_missing_sources_are_all_reported() {
        let text = r#"stages = ["propagate", "train"]
[[sequence]]
name = "a"
project = "x"
[[sequence]]
name = "a"
project = "y"
[[sequence]]
name = "c/d"
[[sequence]]
name = "e"
images = "i"
workspace = "w"
"#;
        let p = problems(text);
        let lines: Vec<usize> = p.iter().map(|x| x.line).collect();
        assert!(p[0].msg.contains("unknown stage \"train\""), "{p:?}");
        assert_eq!(lines, vec![1, 6, 9, 9, 13], "{p:?}");
        assert!(p[1].msg.contains("sequence 2 (\"a\")") && p[1].msg.contains("line 3"), "{p:?}");
        assert!(p[2].msg.contains("folder names"), "{p:?}");
        assert!(p[3].msg.contains("give project, images"), "{p:?}");
        assert!(p[4].msg.contains("not both"), "{p:?}");
    }

    #[test]
    fn export_values_are_checked_before_anything_runs() {
        let text = r#"stages = ["propagate", "export"]
[export]
format = "planerecovr"
out = "e"
size = "192by320"
jpeg_quality = 0
[[sequence]]
name = "a"
project = "a"
"#;
        let p = problems(text);
        let lines: Vec<usize> = p.iter().map(|x| x.line).collect();
        assert_eq!(lines, vec![3, 5, 6], "{p:?}");
        assert!(p[0].msg.contains("unknown format"), "{p:?}");
        let p = problems("stages = [\"export\"]\n[[sequence]]\nname = \"a\"\nproject = \"a\"\n");
        assert!(p[0].msg.contains("needs an [export] table"), "{p:?}");
    }

    #[test]
    fn settings_must_be_table_dot_key() {
        let p = problems(
            "stages = [\"propagate\"]\n[settings]\nmax_depth_m = 4\n[[sequence]]\nname = \"a\"\nproject = \"a\"\n",
        );
        assert_eq!(p[0].line, 2, "{p:?}");
        assert!(p[0].msg.contains("TABLE.KEY"), "{p:?}");
    }

    #[test]
    fn camera_params_are_four_numbers() {
        let p =
            problems("stages = [\"sfm\"]\n[[sequence]]\nname = \"a\"\nimages = \"i\"\ncamera_params = \"1,2,x,4\"\n");
        assert_eq!(p[0].line, 5, "{p:?}");
        assert!(p[0].msg.contains("\"x\" is not a number"), "{p:?}");
        let p = problems(
            "stages = [\"sfm\"]\n[[sequence]]\nname = \"a\"\nimages = \"i\"\ncamera_params = [1.0, 2.0, 3.0]\n",
        );
        assert!(p[0].msg.contains("four finite numbers"), "{p:?}");
    }
}
