//! The scene view of a COLMAP workspace: cameras, registered images in sequence order, poses,
//! lazy depth/normal maps. Coordinates are model units here; `scale` turns them into metres.
use crate::error::{Error, Result};
use nalgebra::Point3;
use planeforge_colmap::{Camera, DenseMap, DepthMap, MapKind, MapLimits, NormalMap, Pose, Reconstruction, Workspace};
use std::cmp::Ordering;
use std::collections::{BTreeMap, HashMap};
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

impl Frame {
    /// Camera centre in the world frame (model units).
    pub fn centre(&self) -> Point3<f64> {
        self.cam_from_world.center()
    }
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
    /// The sparse model the frames come from (cameras, images with keypoints, points).
    pub model: Reconstruction,
    /// `workspace.images_dir` with every link resolved, when it exists: images must lie inside.
    images_root: Option<PathBuf>,
}

impl Scene {
    pub fn open(path: &Path, options: &SceneOptions) -> Result<Scene> {
        let workspace = Workspace::discover(path, options.model.as_deref())?;
        let model = Reconstruction::read(&workspace.sparse_dir)?;
        let scale = options.scale.unwrap_or(1.0);
        if !(scale.is_finite() && scale > 0.0) {
            return Err(Error::Invalid(format!(
                "scale must be a positive number of metres per model unit, got {scale}"
            )));
        }
        let order = match &options.timestamps {
            None => natural_order(&model),
            Some(file) => timestamp_order(&model, file)?,
        };
        let mut frames = Vec::with_capacity(order.len());
        let mut stems: HashMap<String, String> = HashMap::new();
        for (index, image_id) in order.into_iter().enumerate() {
            let image = &model.images[&image_id];
            let camera = model.cameras.get(&image.camera_id).cloned().ok_or_else(|| {
                Error::format(
                    &workspace.sparse_dir,
                    format!(
                        "image {} ({}) refers to camera {}, which the model lacks",
                        image.id, image.name, image.camera_id
                    ),
                )
            })?;
            if let Err(why) = confined_name(&image.name) {
                return Err(Error::format(
                    &workspace.sparse_dir,
                    format!("image {} is named {:?}, which {why}; refusing the model", image.id, image.name),
                ));
            }
            let stem = stem_of(&image.name);
            if let Some(other) = stems.insert(stem.clone(), image.name.clone()) {
                return Err(Error::format(
                    &workspace.sparse_dir,
                    format!("images {other} and {} share the output stem {stem:?}; rename one", image.name),
                ));
            }
            frames.push(Frame {
                index,
                image_id,
                name: image.name.clone(),
                stem,
                camera,
                cam_from_world: image.cam_from_world,
            });
        }
        let images_root = std::fs::canonicalize(&workspace.images_dir).ok();
        Ok(Scene {
            workspace,
            frames,
            scale,
            depth_kind: options.depth_kind.unwrap_or(MapKind::Geometric),
            model,
            images_root,
        })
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
    /// The frame's image file: inside the workspace's image folder, links resolved (names that
    /// leave it are refused when the scene is opened; a link inside it that points elsewhere is
    /// refused here). A file that does not exist is returned as named.
    pub fn image_path(&self, index: usize) -> Result<PathBuf> {
        let name = &self.frames[index].name;
        let path = self.workspace.images_dir.join(name);
        let Ok(real) = std::fs::canonicalize(&path) else { return Ok(path) };
        match &self.images_root {
            Some(root) if real.starts_with(root) => Ok(path),
            _ => Err(Error::format(
                &path,
                format!(
                    "image {name:?} resolves to {}, outside the workspace's image folder {}; refused",
                    real.display(),
                    self.workspace.images_dir.display()
                ),
            )),
        }
    }
    /// Camera centre of a frame in the world frame (model units).
    pub fn centre(&self, index: usize) -> Point3<f64> {
        self.frames[index].centre()
    }
    /// The preferred depth map (falling back to the other kind), None when the frame has none.
    pub fn depth(&self, index: usize) -> Result<Option<DepthMap>> {
        match self.depth_of_kind(index, self.depth_kind)? {
            Some(map) => Ok(Some(map)),
            None => self.depth_of_kind(index, other_kind(self.depth_kind)),
        }
    }
    pub fn depth_of_kind(&self, index: usize, kind: MapKind) -> Result<Option<DepthMap>> {
        let f = &self.frames[index];
        match self.existing_map(self.workspace.depth_map_path(&f.name, kind)) {
            Some(path) => Ok(Some(DepthMap::read_for_image(&path, f.camera.width, f.camera.height)?)),
            None => Ok(None),
        }
    }
    /// Normal map of the preferred kind (falling back to the other), None when absent.
    pub fn normals(&self, index: usize) -> Result<Option<NormalMap>> {
        match self.normals_of_kind(index, self.depth_kind)? {
            Some(map) => Ok(Some(map)),
            None => self.normals_of_kind(index, other_kind(self.depth_kind)),
        }
    }
    pub fn normals_of_kind(&self, index: usize, kind: MapKind) -> Result<Option<NormalMap>> {
        let f = &self.frames[index];
        match self.existing_map(self.workspace.normal_map_path(&f.name, kind)) {
            Some(path) => Ok(Some(NormalMap::read_for_image(&path, f.camera.width, f.camera.height)?)),
            None => Ok(None),
        }
    }
    /// Path of a frame's map file when it exists.
    pub fn map_path(&self, index: usize, map: MapType, kind: MapKind) -> Option<PathBuf> {
        let name = &self.frames[index].name;
        self.existing_map(match map {
            MapType::Depth => self.workspace.depth_map_path(name, kind),
            MapType::Normal => self.workspace.normal_map_path(name, kind),
        })
    }
    fn existing_map(&self, path: Option<PathBuf>) -> Option<PathBuf> {
        path.filter(|p| p.is_file())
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
    /// How many frames have each kind of dense map, and the mean share of valid pixels over up to
    /// `max_sampled` frames spread evenly along the sequence (reading every map of a long sequence
    /// only to print a percentage is not worth the time).
    pub fn dense_summary(&self, max_sampled: usize) -> Result<Vec<MapSummary>> {
        let mut out = Vec::new();
        for map in [MapType::Depth, MapType::Normal] {
            for kind in [MapKind::Geometric, MapKind::Photometric] {
                let present: Vec<usize> = (0..self.len()).filter(|&i| self.map_path(i, map, kind).is_some()).collect();
                let sampled = spread(&present, max_sampled);
                let mut sum = 0.0;
                for &i in &sampled {
                    if let Some(path) = self.map_path(i, map, kind) {
                        let cam = &self.frames[i].camera;
                        let channels = if map == MapType::Depth { 1 } else { 3 };
                        let dense =
                            DenseMap::read_within(&path, MapLimits::for_image(cam.width, cam.height, channels))?;
                        sum += match map {
                            MapType::Depth => depth_coverage(&DepthMap(dense)),
                            MapType::Normal => normal_coverage(&NormalMap(dense)),
                        };
                    }
                }
                let coverage = if sampled.is_empty() { None } else { Some(sum / sampled.len() as f64) };
                out.push(MapSummary { map, kind, count: present.len(), sampled: sampled.len(), coverage });
            }
        }
        Ok(out)
    }
}

/// Depth or normal map.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MapType {
    Depth,
    Normal,
}

impl MapType {
    pub fn as_str(self) -> &'static str {
        match self {
            MapType::Depth => "depth",
            MapType::Normal => "normal",
        }
    }
}

/// Presence and coverage of one kind of dense map over a scene.
#[derive(Clone, Debug, PartialEq)]
pub struct MapSummary {
    pub map: MapType,
    pub kind: MapKind,
    /// Frames with a map of this kind.
    pub count: usize,
    /// Frames whose maps were read for `coverage`.
    pub sampled: usize,
    /// Mean fraction (0-1) of valid pixels over the sampled maps; None when there are none.
    pub coverage: Option<f64>,
}

/// Fraction of pixels with a usable depth (finite and > 0).
pub fn depth_coverage(map: &DepthMap) -> f64 {
    let data = &map.0.data[..(map.width() * map.height()).min(map.0.data.len())];
    if data.is_empty() {
        return 0.0;
    }
    data.iter().filter(|d| d.is_finite() && **d > 0.0).count() as f64 / data.len() as f64
}

/// Fraction of pixels with a usable normal (finite, non-zero).
pub fn normal_coverage(map: &NormalMap) -> f64 {
    let plane = map.width() * map.height();
    if plane == 0 || map.0.data.len() < 3 * plane {
        return 0.0;
    }
    let d = &map.0.data;
    let valid = (0..plane)
        .filter(|&i| {
            let (x, y, z) = (d[i], d[plane + i], d[2 * plane + i]);
            let n2 = x * x + y * y + z * z;
            n2.is_finite() && n2 > 0.25
        })
        .count();
    valid as f64 / plane as f64
}

/// Up to `max` items of `items`, spread evenly from first to last.
fn spread(items: &[usize], max: usize) -> Vec<usize> {
    if items.len() <= max {
        return items.to_vec();
    }
    if max == 0 {
        return Vec::new();
    }
    if max == 1 {
        return vec![items[0]];
    }
    (0..max).map(|k| items[k * (items.len() - 1) / (max - 1)]).collect()
}

fn other_kind(kind: MapKind) -> MapKind {
    match kind {
        MapKind::Geometric => MapKind::Photometric,
        MapKind::Photometric => MapKind::Geometric,
    }
}

/// Whether an image name from the model stays inside the image folder: a relative path of plain
/// components (no `..`, no root, no drive), as COLMAP writes them.
fn confined_name(name: &str) -> std::result::Result<(), &'static str> {
    use std::path::Component;
    if name.is_empty() {
        return Err("is empty");
    }
    if name.contains('\0') {
        return Err("holds a NUL byte");
    }
    for c in Path::new(name).components() {
        match c {
            Component::Normal(_) | Component::CurDir => {}
            Component::ParentDir => return Err("climbs out of the image folder with `..`"),
            Component::RootDir | Component::Prefix(_) => return Err("is an absolute path"),
        }
    }
    // `\` separates folders on Windows, where COLMAP's names may come from.
    if name.split(['/', '\\']).any(|part| part == "..") {
        return Err("climbs out of the image folder with `..`");
    }
    Ok(())
}

/// Output stem of an image name: extension of the last component dropped, `/` (and `\`) → `_`.
pub fn stem_of(name: &str) -> String {
    let (dir, file) = match name.rfind(['/', '\\']) {
        Some(i) => (&name[..=i], &name[i + 1..]),
        None => ("", name),
    };
    let base = match file.rfind('.') {
        Some(i) if i > 0 => &file[..i],
        _ => file,
    };
    format!("{dir}{base}").replace(['/', '\\'], "_")
}

/// Natural order of names: runs of digits compare by value, so `2.jpg` < `10.jpg`; other text
/// compares by character. Equal-valued digit runs with different zero padding fall back to the
/// plain string order so the order stays total.
pub fn natural_cmp(a: &str, b: &str) -> Ordering {
    let (ab, bb) = (a.as_bytes(), b.as_bytes());
    let (mut i, mut j) = (0, 0);
    while i < ab.len() && j < bb.len() {
        if ab[i].is_ascii_digit() && bb[j].is_ascii_digit() {
            let (si, sj) = (i, j);
            while i < ab.len() && ab[i].is_ascii_digit() {
                i += 1;
            }
            while j < bb.len() && bb[j].is_ascii_digit() {
                j += 1;
            }
            let da = strip_zeros(&ab[si..i]);
            let db = strip_zeros(&bb[sj..j]);
            let ord = da.len().cmp(&db.len()).then_with(|| da.cmp(db));
            if ord != Ordering::Equal {
                return ord;
            }
        } else {
            let ord = ab[i].cmp(&bb[j]);
            if ord != Ordering::Equal {
                return ord;
            }
            i += 1;
            j += 1;
        }
    }
    (ab.len() - i).cmp(&(bb.len() - j)).then_with(|| a.cmp(b))
}

fn strip_zeros(digits: &[u8]) -> &[u8] {
    let k = digits.iter().take_while(|&&c| c == b'0').count();
    &digits[k..]
}

fn natural_order(model: &Reconstruction) -> Vec<u32> {
    let mut ids: Vec<u32> = model.images.keys().copied().collect();
    ids.sort_by(|a, b| natural_cmp(&model.images[a].name, &model.images[b].name));
    ids
}

/// Orders images by a timestamps file; ties keep the natural order. Accepted forms:
/// - JSON list of numbers: indexed by the image's numeric stem (`50.jpg` → entry 50) when every
///   registered image has one within the list, else aligned with the naturally sorted names
///   (then the list must have one entry per registered image);
/// - JSON object `{ "name or stem": number }`;
/// - text, one `name timestamp` per line (`#` comments and blank lines ignored).
fn timestamp_order(model: &Reconstruction, file: &Path) -> Result<Vec<u32>> {
    let text = std::fs::read_to_string(file).map_err(|e| Error::io(file, e))?;
    let natural = natural_order(model);
    let trimmed = text.trim_start();
    let times: BTreeMap<u32, f64> = if trimmed.starts_with('[') || trimmed.starts_with('{') {
        let value: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| Error::format(file, format!("line {} column {}: {e}", e.line(), e.column())))?;
        json_times(model, &natural, &value, file)?
    } else {
        text_times(model, &text, file)?
    };
    for (id, t) in &times {
        if !t.is_finite() {
            return Err(Error::format(file, format!("timestamp of {} is not a finite number", model.images[id].name)));
        }
    }
    let mut order = natural;
    // Stable sort: equal timestamps keep the natural order.
    order.sort_by(|a, b| times[a].total_cmp(&times[b]));
    Ok(order)
}

fn json_times(
    model: &Reconstruction,
    natural: &[u32],
    value: &serde_json::Value,
    file: &Path,
) -> Result<BTreeMap<u32, f64>> {
    let number = |v: &serde_json::Value, what: &str| {
        v.as_f64().ok_or_else(|| Error::format(file, format!("{what}: expected a number, found {v}")))
    };
    let mut times = BTreeMap::new();
    match value {
        serde_json::Value::Array(list) => {
            let by_stem: Option<Vec<(u32, usize)>> = natural
                .iter()
                .map(|id| {
                    let stem = stem_of(&model.images[id].name);
                    let k: usize = stem.parse().ok()?;
                    (k < list.len()).then_some((*id, k))
                })
                .collect();
            match by_stem {
                Some(pairs) => {
                    for (id, k) in pairs {
                        times.insert(id, number(&list[k], &format!("entry {k}"))?);
                    }
                }
                None if list.len() == natural.len() => {
                    for (k, id) in natural.iter().enumerate() {
                        times.insert(*id, number(&list[k], &format!("entry {k}"))?);
                    }
                }
                None => {
                    return Err(Error::format(
                        file,
                        format!(
                            "a list of {} timestamps fits neither the {} registered images in name order nor their \
                             numeric names as indices",
                            list.len(),
                            natural.len()
                        ),
                    ))
                }
            }
        }
        serde_json::Value::Object(map) => {
            for id in natural {
                let name = &model.images[id].name;
                let v = map.get(name).or_else(|| map.get(&stem_of(name))).ok_or_else(|| {
                    Error::format(file, format!("no timestamp for image {name} (keys are image names or stems)"))
                })?;
                times.insert(*id, number(v, name)?);
            }
        }
        _ => return Err(Error::format(file, "expected a JSON list of numbers or an object of name → number")),
    }
    Ok(times)
}

fn text_times(model: &Reconstruction, text: &str, file: &Path) -> Result<BTreeMap<u32, f64>> {
    let mut by_name: HashMap<&str, (f64, usize)> = HashMap::new();
    for (k, line) in text.lines().enumerate() {
        let line_no = k + 1;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let mut parts = line.split_whitespace();
        let (Some(name), Some(t), None) = (parts.next(), parts.next(), parts.next()) else {
            return Err(Error::format(file, format!("line {line_no}: expected `name timestamp`, found {line:?}")));
        };
        let t: f64 =
            t.parse().map_err(|_| Error::format(file, format!("line {line_no}: timestamp {t:?} is not a number")))?;
        if let Some((_, first)) = by_name.insert(name, (t, line_no)) {
            return Err(Error::format(file, format!("line {line_no}: {name} already has a timestamp on line {first}")));
        }
    }
    let mut times = BTreeMap::new();
    for (id, image) in &model.images {
        let (t, _) = by_name
            .get(image.name.as_str())
            .or_else(|| by_name.get(stem_of(&image.name).as_str()))
            .ok_or_else(|| Error::format(file, format!("no timestamp for image {}", image.name)))?;
        times.insert(*id, *t);
    }
    Ok(times)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn natural_sort_puts_numbers_in_value_order() {
        let mut names = vec!["10.jpg", "2.jpg", "1.jpg", "a/11.png", "a/9.png", "b.jpg", "02.jpg"];
        names.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(names, ["1.jpg", "02.jpg", "2.jpg", "10.jpg", "a/9.png", "a/11.png", "b.jpg"]);
        assert_eq!(natural_cmp("frame000123.png", "frame99.png"), Ordering::Greater);
        assert_eq!(natural_cmp("x", "x"), Ordering::Equal);
    }

    #[test]
    fn stems_drop_extension_and_flatten_dirs() {
        assert_eq!(stem_of("000012.png"), "000012");
        assert_eq!(stem_of("left/000012.png"), "left_000012");
        assert_eq!(stem_of("a.b/c.tar.gz"), "a.b_c.tar");
        assert_eq!(stem_of("noext"), "noext");
        assert_eq!(stem_of(".hidden"), ".hidden");
    }

    #[test]
    fn spread_keeps_ends() {
        let items: Vec<usize> = (0..100).collect();
        assert_eq!(spread(&items, 3), vec![0, 49, 99]);
        assert_eq!(spread(&items[..2], 5), vec![0, 1]);
    }
}
