//! Export of a propagated project into the formats other code reads: PlaneRecover's training
//! layout, PlaneRCNN's ScanNet layout, PlaneAE's `.npz` files, LabelMe JSON and COCO RLE; plus the
//! views (per-frame previews with an HTML report, a PLY mesh of the planes).
//!
//! Flow: [`project::Propagated`] (checked up front: scale, every frame's out/ files) →
//! [`sample::sample_frame`] (resize rules in [`resize`]) → a format writer → [`outdir::OutDir`]
//! (atomic files + manifest). Frames are processed in parallel; the output does not depend on
//! the thread count.
pub mod coco;
pub mod colour;
pub mod contour;
pub mod labelme;
pub mod mesh;
pub mod npy;
pub mod outdir;
pub mod planeae;
pub mod planercnn;
pub mod planerecover;
pub mod ply;
pub mod preview;
pub mod project;
pub mod render;
pub mod resize;
pub mod sample;
pub mod split;

use crate::error::{Error, Result};
use outdir::OutDir;
use planerecover::DepthStats;
use project::{Propagated, PropagatedFrame};
use rayon::prelude::*;
use resize::{Fit, Intrinsics, Size};
use sample::{DepthSource, Want};
use split::SplitRule;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Export formats.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    PlaneRecover,
    PlaneRcnn,
    PlaneAe,
    LabelMe,
    Coco,
}

impl Format {
    pub fn name(self) -> &'static str {
        match self {
            Format::PlaneRecover => "planerecover",
            Format::PlaneRcnn => "planercnn",
            Format::PlaneAe => "planeae",
            Format::LabelMe => "labelme",
            Format::Coco => "coco",
        }
    }
    /// The size each consumer's loader expects (None: the images' own size).
    pub fn default_size(self) -> Option<Size> {
        match self {
            Format::PlaneRecover => Some(Size::new(192, 320)),
            Format::PlaneRcnn => Some(Size::new(480, 640)),
            Format::PlaneAe => Some(Size::new(192, 256)),
            Format::LabelMe | Format::Coco => None,
        }
    }
}

impl std::str::FromStr for Format {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Format, String> {
        Ok(match s {
            "planerecover" => Format::PlaneRecover,
            "planercnn" => Format::PlaneRcnn,
            "planeae" => Format::PlaneAe,
            "labelme" => Format::LabelMe,
            "coco" => Format::Coco,
            _ => {
                return Err(format!("unknown format {s:?}: expected planerecover, planercnn, planeae, labelme or coco"))
            }
        })
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct ExportOptions {
    pub format: Format,
    /// Export size; None = the format's default.
    pub size: Option<Size>,
    pub fit: Fit,
    pub depth: DepthSource,
    pub split: SplitRule,
    /// Split single frames instead of whole key-frame windows.
    pub split_per_frame: bool,
    /// Size of the evaluation label maps (PlaneRecover); None = the export size.
    pub eval_size: Option<Size>,
    pub jpeg_quality: u8,
    /// Not part of the manifest: a re-run with it writes the same bytes.
    #[serde(skip)]
    pub overwrite: bool,
    /// Export only the propagated frames instead of failing on missing ones.
    pub skip_missing: bool,
    /// Leave out frames whose quality record asks for review.
    pub skip_review: bool,
    /// Base names of the list files; None = `train_<n>` / `tst_<n>`.
    pub train_list: Option<String>,
    pub test_list: Option<String>,
    /// COCO: polygons for planes without holes (RLE otherwise) instead of RLE for all.
    pub coco_polygons: bool,
    /// Changes to each project's settings (`--set`), applied when it is opened.
    #[serde(skip)]
    pub overrides: crate::project::Overrides,
}

impl Default for ExportOptions {
    fn default() -> Self {
        ExportOptions {
            format: Format::PlaneRecover,
            size: None,
            fit: Fit::Crop,
            depth: DepthSource::Map,
            split: SplitRule::default(),
            split_per_frame: false,
            eval_size: None,
            jpeg_quality: 95,
            overwrite: false,
            skip_missing: false,
            skip_review: false,
            train_list: None,
            test_list: None,
            coco_polygons: false,
            overrides: crate::project::Overrides::none(),
        }
    }
}

/// Progress of a long run (the CLI draws a bar).
pub trait Progress: Sync {
    fn start(&self, _total: u64, _what: &str) {}
    fn advance(&self, _n: u64) {}
    fn finish(&self) {}
}

pub struct NoProgress;
impl Progress for NoProgress {}

#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ExportReport {
    pub format: String,
    pub out: PathBuf,
    pub size: Option<Size>,
    pub sequences: usize,
    pub frames: usize,
    pub train: usize,
    pub test: usize,
    /// Frames without output that should have it, left out with `skip_missing`.
    pub skipped_missing: usize,
    /// Frames no key frame reaches (the run record says so): left out by design.
    pub skipped_out_of_reach: usize,
    /// Frames propagation skipped for want of usable input (no depth map, a bad map).
    pub skipped_by_propagation: usize,
    pub skipped_review: usize,
    pub depth: DepthStats,
    pub frames_without_depth: usize,
    /// Planes (per-frame instances) written.
    pub plane_instances: u64,
    /// Planes dropped by a format's cap (PlaneAE: 20 per frame).
    pub planes_over_cap: u64,
    pub files: usize,
}

/// One frame to export.
pub(crate) struct Job<'a> {
    pub seq: usize,
    pub project: &'a Propagated,
    pub frame: &'a PropagatedFrame,
    pub test: bool,
    /// Position among the exported frames of its sequence.
    pub ordinal: usize,
}

impl Job<'_> {
    pub fn folder(&self) -> String {
        format!("{:02}", self.seq)
    }
    pub fn frame_id(&self) -> String {
        format!("{:06}", self.frame.index)
    }
}

/// What one frame's writer returns.
#[derive(Default)]
pub(crate) struct FrameOut {
    pub depth: DepthStats,
    pub no_depth: bool,
    pub planes: u64,
    pub over_cap: u64,
    pub camera: Option<(String, Size, Intrinsics)>,
}

/// Exports the projects (one sequence each, folders 00, 01, …) into `out`.
pub fn export(projects: &[PathBuf], out: &Path, opts: &ExportOptions, progress: &dyn Progress) -> Result<ExportReport> {
    if projects.is_empty() {
        return Err(Error::Invalid("no project given".into()));
    }
    if !(1..=100).contains(&opts.jpeg_quality) {
        return Err(Error::Invalid(format!("JPEG quality {} is not within 1..=100", opts.jpeg_quality)));
    }
    let opened: Vec<Propagated> =
        projects.iter().map(|p| Propagated::open(p, &opts.overrides, opts.skip_missing)).collect::<Result<_>>()?;
    let dir = OutDir::prepare(out, opts.overwrite)?;
    let size = opts.size.or(opts.format.default_size());

    let mut report = ExportReport {
        format: opts.format.name().into(),
        out: out.to_path_buf(),
        size,
        sequences: opened.len(),
        ..Default::default()
    };
    let mut jobs = Vec::new();
    for (seq, p) in opened.iter().enumerate() {
        report.skipped_missing += p.missing.len();
        report.skipped_out_of_reach += p.out_of_reach.len();
        report.skipped_by_propagation += p.skipped.len();
        let mut ordinal = 0;
        for f in &p.frames {
            if opts.skip_review && f.planes.quality.review {
                report.skipped_review += 1;
                continue;
            }
            jobs.push(Job { seq, project: p, frame: f, test: false, ordinal });
            ordinal += 1;
        }
    }
    if jobs.is_empty() {
        return Err(Error::Invalid("no frame left to export".into()));
    }
    if matches!(opts.format, Format::PlaneRecover | Format::PlaneRcnn | Format::PlaneAe) {
        let frames: Vec<split::SplitFrame> = jobs
            .iter()
            .map(|j| split::SplitFrame {
                sequence: j.seq,
                index: j.frame.index,
                key_frames: j
                    .frame
                    .planes
                    .quality
                    .source_key_frames
                    .iter()
                    .filter_map(|s| j.project.scene.find(s))
                    .collect(),
            })
            .collect();
        let units = split::units(&frames, opts.split_per_frame);
        for (j, t) in jobs.iter_mut().zip(split::assign(&units, opts.split)?) {
            j.test = t;
        }
    }
    report.frames = jobs.len();
    report.test = jobs.iter().filter(|j| j.test).count();
    report.train = report.frames - report.test;

    progress.start(jobs.len() as u64, opts.format.name());
    let per_frame: Vec<FrameOut> = match opts.format {
        Format::PlaneRecover => {
            run(&jobs, progress, |j| planerecover_frame(&dir, j, opts, size.unwrap_or(Size::new(192, 320))))?
        }
        Format::PlaneRcnn => planercnn::export(&dir, &jobs, opts, size.unwrap_or(Size::new(480, 640)), progress)?,
        Format::PlaneAe => {
            run(&jobs, progress, |j| planeae::write_frame(&dir, j, opts, size.unwrap_or(Size::new(192, 256))))?
        }
        Format::LabelMe => run(&jobs, progress, |j| labelme::write_frame(&dir, j, size, opts))?,
        Format::Coco => coco::export(&dir, &jobs, size, opts, progress)?,
    };
    progress.finish();
    for f in &per_frame {
        report.depth += f.depth;
        report.frames_without_depth += f.no_depth as usize;
        report.plane_instances += f.planes;
        report.planes_over_cap += f.over_cap;
    }
    match opts.format {
        Format::PlaneRecover => planerecover_lists(&dir, &jobs, &per_frame, opts)?,
        Format::PlaneAe => planeae::write_lists(&dir, &jobs)?,
        _ => {}
    }
    write_sources(&dir, &jobs)?;
    let summary = serde_json::json!({
        "options": opts,
        "projects": projects.iter().map(|p| p.display().to_string()).collect::<Vec<_>>(),
        "scale": opened.iter().map(|p| serde_json::json!({"metres_per_unit": p.scale, "from": p.scale_source})).collect::<Vec<_>>(),
        "frames": report.frames, "train": report.train, "test": report.test,
        "depth": report.depth,
    });
    report.files = dir.finish(opts.format.name(), summary)? + 1;
    Ok(report)
}

/// Runs `f` over the jobs in parallel, in job order for the results.
pub(crate) fn run<F>(jobs: &[Job<'_>], progress: &dyn Progress, f: F) -> Result<Vec<FrameOut>>
where
    F: Fn(&Job<'_>) -> Result<FrameOut> + Sync,
{
    jobs.par_iter()
        .map(|j| {
            let r = f(j);
            progress.advance(1);
            r
        })
        .collect()
}

/// The file that maps every exported sample back to its project and image.
pub const SOURCES_FILE: &str = "sources.csv";
const SOURCES_HEADER: &str = "folder,frame,split,project,image";

/// One line of `sources.csv`: where an exported sample came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SourceRow {
    pub folder: String,
    pub frame: String,
    /// `train` or `test`.
    pub split: String,
    /// The project folder, as given to the export.
    pub project: String,
    /// The frame's image name in the project's workspace.
    pub image: String,
}

impl SourceRow {
    /// `<folder>_<frame>`, the stem PlaneRecover names predictions by.
    pub fn stem(&self) -> String {
        format!("{}_{}", self.folder, self.frame)
    }
}

fn write_sources(dir: &OutDir, jobs: &[Job<'_>]) -> Result<()> {
    let mut s = format!("{SOURCES_HEADER}\n");
    for j in jobs {
        s.push_str(&format!(
            "{},{},{},{},{}\n",
            j.folder(),
            j.frame_id(),
            if j.test { "test" } else { "train" },
            csv_field(&j.project.dir.display().to_string()),
            csv_field(&j.project.scene.frames[j.frame.index].name)
        ));
    }
    dir.write(SOURCES_FILE, s.as_bytes())
}

/// Reads an export's `sources.csv` (as [`export`] writes it: a header, then one row per sample,
/// fields with commas or quotes in double quotes).
pub fn read_sources(export_dir: &Path) -> Result<Vec<SourceRow>> {
    let path = export_dir.join(SOURCES_FILE);
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    parse_sources(&path, &text)
}

/// Parses the text of a `sources.csv`; errors name the file and line.
pub fn parse_sources(path: &Path, text: &str) -> Result<Vec<SourceRow>> {
    let mut lines = text.lines();
    if lines.next() != Some(SOURCES_HEADER) {
        return Err(Error::format(path, format!("line 1: expected the header `{SOURCES_HEADER}`")));
    }
    let mut rows = Vec::new();
    for (i, line) in lines.enumerate() {
        let at = |msg: &str| Error::format(path, format!("line {}: {msg}", i + 2));
        let fields = csv_split(line).ok_or_else(|| at("unterminated quoted field"))?;
        let Ok([folder, frame, split, project, image]) = <[String; 5]>::try_from(fields) else {
            return Err(at("expected 5 fields: folder,frame,split,project,image"));
        };
        if split != "train" && split != "test" {
            return Err(at(&format!("split is {split:?}, expected train or test")));
        }
        rows.push(SourceRow { folder, frame, split, project, image });
    }
    Ok(rows)
}

/// Splits one CSV line; None for an unterminated quote.
fn csv_split(line: &str) -> Option<Vec<String>> {
    let mut fields = Vec::new();
    let mut cur = String::new();
    let mut chars = line.chars().peekable();
    let mut quoted = false;
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (false, ',') => fields.push(std::mem::take(&mut cur)),
            (false, '"') if cur.is_empty() => quoted = true,
            (true, '"') if chars.peek() == Some(&'"') => {
                chars.next();
                cur.push('"');
            }
            (true, '"') => quoted = false,
            (_, c) => cur.push(c),
        }
    }
    if quoted {
        return None;
    }
    fields.push(cur);
    Some(fields)
}

fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn planerecover_frame(dir: &OutDir, j: &Job<'_>, opts: &ExportOptions, size: Size) -> Result<FrameOut> {
    let want = Want { image: true, depth: Some(opts.depth) };
    let s = sample::sample_frame(j.project, j.frame, size, opts.fit, want)?;
    let base = format!("{}/{}", j.folder(), j.frame_id());
    let image = s.image.as_ref().ok_or_else(|| Error::Invalid("image not resampled".into()))?;
    dir.write(&format!("{base}.jpg"), &planerecover::jpeg(image, opts.jpeg_quality)?)?;
    let (cm, stats) = planerecover::depth_to_cm(s.depth.as_deref().unwrap_or(&[]));
    dir.write(&format!("{base}_depth.png"), &planerecover::depth_png(&cm, size.width, size.height)?)?;
    dir.write(&format!("{base}_label.png"), &planerecover::gray_png(&planerecover::planar_mask(&s.labels))?)?;
    dir.write(&format!("{base}_cam.txt"), planerecover::cam_txt(&s.k).as_bytes())?;
    let mut out =
        FrameOut { depth: stats, no_depth: s.no_depth_map, planes: s.planes.labels.len() as u64, ..Default::default() };
    if j.test {
        let eval_size = opts.eval_size.unwrap_or(size);
        let e = if eval_size == size {
            s
        } else {
            sample::sample_frame(j.project, j.frame, eval_size, opts.fit, Want { image: false, depth: None })?
        };
        let stem = format!("{}_{}", j.folder(), j.frame_id());
        let (labels, mut planes) = sample::relabel_contiguous(&e.labels, &e.planes);
        planes.image = format!("{base}.jpg");
        dir.write(&format!("eval/segmentation/{stem}.png"), &planerecover::gray_png(&labels)?)?;
        dir.write_json(&format!("eval/planes/{stem}.json"), &planes)?;
        out.camera = Some((stem, eval_size, e.k));
    }
    Ok(out)
}

fn planerecover_lists(dir: &OutDir, jobs: &[Job<'_>], frames: &[FrameOut], opts: &ExportOptions) -> Result<()> {
    let entries = |test: bool| -> Vec<(String, String)> {
        jobs.iter().filter(|j| j.test == test).map(|j| (j.folder(), j.frame_id())).collect()
    };
    let (train, test) = (entries(false), entries(true));
    let train_name = opts.train_list.clone().unwrap_or_else(|| format!("train_{}", train.len()));
    let test_name = opts.test_list.clone().unwrap_or_else(|| format!("tst_{}", test.len()));
    for name in [&train_name, &test_name] {
        if name.is_empty() || name.contains(['/', '\\']) || name.starts_with('.') {
            return Err(Error::Invalid(format!("list name {name:?} must be a plain file name")));
        }
    }
    dir.write(&format!("{train_name}.txt"), planerecover::list_file(&train).as_bytes())?;
    dir.write(&format!("{test_name}.txt"), planerecover::list_file(&test).as_bytes())?;
    let cams: BTreeMap<String, serde_json::Value> = frames
        .iter()
        .filter_map(|f| f.camera.as_ref())
        .map(|(stem, size, k)| {
            (stem.clone(), serde_json::json!({"width": size.width, "height": size.height, "fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy}))
        })
        .collect();
    if !cams.is_empty() {
        dir.write_json("eval/cameras.json", &cams)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sources_read_back_what_the_writer_quotes() {
        let project = r#"/data/street, "B""#;
        let text = format!(
            "{SOURCES_HEADER}\n00,000003,train,{},0003.png\n01,000007,test,p,\"a,b.png\"\n",
            csv_field(project)
        );
        let rows = parse_sources(Path::new("sources.csv"), &text).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].project, project);
        assert_eq!((rows[0].stem().as_str(), rows[0].split.as_str()), ("00_000003", "train"));
        assert_eq!(rows[1].image, "a,b.png");

        let bad = format!("{SOURCES_HEADER}\n00,000003,train,p\n");
        let e = parse_sources(Path::new("x/sources.csv"), &bad).unwrap_err().to_string();
        assert!(e.contains("x/sources.csv") && e.contains("line 2"), "{e}");
        assert!(parse_sources(Path::new("s"), "folder,frame\n").is_err());
        assert!(parse_sources(Path::new("s"), &format!("{SOURCES_HEADER}\n0,1,other,p,i\n")).is_err());
        assert!(parse_sources(Path::new("s"), &format!("{SOURCES_HEADER}\n0,1,test,\"p,i\n")).is_err());
    }
}
