//! COLMAP's text model files: cameras.txt, images.txt, points3D.txt.
//!
//! Lines starting with `#` are comments; fields are separated by whitespace. images.txt has two
//! lines per image and the second (the keypoints) may be empty, so blank lines are skipped only
//! while looking for an image's first line. A missing 3-D point is `-1` (u64::MAX is accepted too).
//! Doubles are written in Rust's shortest form that reads back to the same bits (COLMAP writes 17
//! significant digits, which round-trips as well); both are read by COLMAP and by this module.
//! Every error names the file and the 1-based line.
use crate::camera::{Camera, CameraModel};
use crate::error::{Error, Result};
use crate::model::{Image, Point2D, Point3D, TrackElement};
use crate::pose::Pose;
use nalgebra::{Vector2, Vector3};
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;
use std::str::FromStr;

/// The whitespace-separated fields of one line, with position for error messages.
struct Fields<'a> {
    it: std::str::SplitAsciiWhitespace<'a>,
    path: &'a Path,
    line: usize,
    field: usize,
}

impl<'a> Fields<'a> {
    fn new(text: &'a str, path: &'a Path, line: usize) -> Self {
        Fields { it: text.split_ascii_whitespace(), path, line, field: 0 }
    }

    fn err(&self, msg: String) -> Error {
        Error::Text { path: self.path.to_path_buf(), line: self.line, msg }
    }

    fn next_token(&mut self, what: &str) -> Result<&'a str> {
        self.field += 1;
        let field = self.field;
        self.it.next().ok_or_else(|| self.err(format!("field {field}: expected {what}, found end of line")))
    }

    fn parse<T: FromStr>(&mut self, what: &str, kind: &str) -> Result<T> {
        let tok = self.next_token(what)?;
        tok.parse::<T>().map_err(|_| self.err(format!("field {}: expected {what} ({kind}), found `{tok}`", self.field)))
    }

    fn u8(&mut self, what: &str) -> Result<u8> {
        self.parse(what, "integer 0-255")
    }
    fn u32(&mut self, what: &str) -> Result<u32> {
        self.parse(what, "unsigned 32-bit integer")
    }
    fn u64(&mut self, what: &str) -> Result<u64> {
        self.parse(what, "unsigned 64-bit integer")
    }
    fn f64(&mut self, what: &str) -> Result<f64> {
        let x: f64 = self.parse(what, "finite number")?;
        if x.is_finite() {
            Ok(x)
        } else {
            Err(self.err(format!("field {}: {what} must be finite, found {x}", self.field)))
        }
    }
    /// A 3-D point id: `-1` (or u64::MAX) for none.
    fn point3d_id(&mut self) -> Result<Option<u64>> {
        let tok = self.next_token("POINT3D_ID")?;
        if tok == "-1" {
            return Ok(None);
        }
        match tok.parse::<u64>() {
            Ok(u64::MAX) => Ok(None),
            Ok(id) => Ok(Some(id)),
            Err(_) => Err(self.err(format!(
                "field {}: expected POINT3D_ID (unsigned 64-bit integer or -1), found `{tok}`",
                self.field
            ))),
        }
    }
    fn rest(&mut self) -> Vec<&'a str> {
        self.it.by_ref().collect()
    }
    fn end(&mut self, what: &str) -> Result<()> {
        match self.it.next() {
            None => Ok(()),
            Some(tok) => Err(self.err(format!("field {}: unexpected `{tok}` after {what}", self.field + 1))),
        }
    }
}

fn is_skippable(line: &str) -> bool {
    let t = line.trim();
    t.is_empty() || t.starts_with('#')
}

/// Lines with 1-based numbers; a trailing `\r` is dropped.
fn numbered_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines().enumerate().map(|(i, l)| (i + 1, l))
}

fn duplicate(path: &Path, line: usize, what: &str, id: impl std::fmt::Display) -> Error {
    Error::Text { path: path.to_path_buf(), line, msg: format!("duplicate {what} {id}") }
}

/// Parses cameras.txt; `path` only names the source in errors.
pub fn parse_cameras_text(text: &str, path: &Path) -> Result<BTreeMap<u32, Camera>> {
    let mut out = BTreeMap::new();
    for (line, s) in numbered_lines(text) {
        if is_skippable(s) {
            continue;
        }
        let mut f = Fields::new(s, path, line);
        let id = f.u32("CAMERA_ID")?;
        let name = f.next_token("MODEL")?;
        let model =
            CameraModel::from_name(name).ok_or_else(|| f.err(format!("field 2: unknown camera model `{name}`")))?;
        let width = f.u64("WIDTH")?;
        let height = f.u64("HEIGHT")?;
        let n = model.num_params();
        let mut params = Vec::with_capacity(n);
        for i in 0..n {
            let x = f.f64(&format!("parameter {} of {} ({n} parameters)", i + 1, model.name()))?;
            params.push(x);
        }
        f.end(&format!("the {n} parameters of {}", model.name()))?;
        if out.insert(id, Camera { id, model, width, height, params }).is_some() {
            return Err(duplicate(path, line, "camera id", id));
        }
    }
    Ok(out)
}

fn parse_image_header(f: &mut Fields<'_>) -> Result<(u32, Pose, u32, String)> {
    let id = f.u32("IMAGE_ID")?;
    let mut q = [0.0; 4];
    for (i, name) in ["QW", "QX", "QY", "QZ"].iter().enumerate() {
        q[i] = f.f64(name)?;
    }
    let mut t = [0.0; 3];
    for (i, name) in ["TX", "TY", "TZ"].iter().enumerate() {
        t[i] = f.f64(name)?;
    }
    let camera_id = f.u32("CAMERA_ID")?;
    let name = f.next_token("NAME")?.to_string();
    let extra = f.rest();
    if !extra.is_empty() {
        return Err(f.err(format!(
            "expected 10 fields, found {} (image names with spaces are not supported in text models)",
            10 + extra.len()
        )));
    }
    let pose = checked_pose(q, t).map_err(|m| f.err(m))?;
    Ok((id, pose, camera_id, name))
}

/// A pose from file values; the quaternion must not be (near) zero.
pub(crate) fn checked_pose(q: [f64; 4], t: [f64; 3]) -> std::result::Result<Pose, String> {
    let n2: f64 = q.iter().map(|x| x * x).sum();
    if !n2.is_finite() || n2 <= 1e-24 {
        return Err(format!("quaternion ({}, {}, {}, {}) is not a rotation", q[0], q[1], q[2], q[3]));
    }
    Ok(Pose::from_qt(q, t))
}

fn parse_points2d(s: &str, path: &Path, line: usize) -> Result<Vec<Point2D>> {
    let mut f = Fields::new(s, path, line);
    let n = s.split_ascii_whitespace().count();
    if n % 3 != 0 {
        return Err(f.err(format!("expected X Y POINT3D_ID triplets, found {n} fields (not a multiple of 3)")));
    }
    let mut pts = Vec::with_capacity(n / 3);
    for _ in 0..n / 3 {
        let x = f.f64("X")?;
        let y = f.f64("Y")?;
        let point3d_id = f.point3d_id()?;
        pts.push(Point2D { xy: Vector2::new(x, y), point3d_id });
    }
    Ok(pts)
}

/// Parses images.txt; `path` only names the source in errors.
pub fn parse_images_text(text: &str, path: &Path) -> Result<BTreeMap<u32, Image>> {
    let mut out = BTreeMap::new();
    let mut lines = numbered_lines(text);
    while let Some((line, s)) = lines.next() {
        if is_skippable(s) {
            continue;
        }
        let mut f = Fields::new(s, path, line);
        let (id, cam_from_world, camera_id, name) = parse_image_header(&mut f)?;
        // The keypoint line is always written, possibly empty; a file ending right after the
        // first line is read as an image without keypoints, as COLMAP does.
        let points2d = match lines.next() {
            Some((l2, s2)) => parse_points2d(s2, path, l2)?,
            None => Vec::new(),
        };
        if out.insert(id, Image { id, cam_from_world, camera_id, name, points2d }).is_some() {
            return Err(duplicate(path, line, "image id", id));
        }
    }
    Ok(out)
}

/// Number of images in images.txt without parsing the numbers (for choosing between models).
pub fn count_images_text(text: &str) -> usize {
    let mut n = 0;
    let mut lines = text.lines();
    while let Some(s) = lines.next() {
        if is_skippable(s) {
            continue;
        }
        n += 1;
        lines.next();
    }
    n
}

/// Parses points3D.txt; `path` only names the source in errors.
pub fn parse_points3d_text(text: &str, path: &Path) -> Result<BTreeMap<u64, Point3D>> {
    let mut out = BTreeMap::new();
    for (line, s) in numbered_lines(text) {
        if is_skippable(s) {
            continue;
        }
        let mut f = Fields::new(s, path, line);
        let id = f.u64("POINT3D_ID")?;
        let xyz = Vector3::new(f.f64("X")?, f.f64("Y")?, f.f64("Z")?);
        let rgb = [f.u8("R")?, f.u8("G")?, f.u8("B")?];
        let error = f.f64("ERROR")?;
        let rest = f.rest();
        if rest.len() % 2 != 0 {
            return Err(
                f.err(format!("track must be IMAGE_ID POINT2D_IDX pairs, found {} fields after ERROR", rest.len()))
            );
        }
        let mut track = Vec::with_capacity(rest.len() / 2);
        for (k, pair) in rest.chunks_exact(2).enumerate() {
            let field = 9 + 2 * k;
            let parse = |tok: &str, what: &str, fld: usize| {
                tok.parse::<u32>().map_err(|_| Error::Text {
                    path: path.to_path_buf(),
                    line,
                    msg: format!("field {fld}: expected {what} (unsigned 32-bit integer), found `{tok}`"),
                })
            };
            track.push(TrackElement {
                image_id: parse(pair[0], "IMAGE_ID", field)?,
                point2d_idx: parse(pair[1], "POINT2D_IDX", field + 1)?,
            });
        }
        if out.insert(id, Point3D { id, xyz, rgb, error, track }).is_some() {
            return Err(duplicate(path, line, "point id", id));
        }
    }
    Ok(out)
}

fn check_finite(what: impl Fn() -> String, xs: &[f64]) -> Result<()> {
    if xs.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(Error::Invalid(format!("{}: values must be finite to be written", what())))
    }
}

pub(crate) fn check_name(name: &str, image_id: u32) -> Result<()> {
    if name.is_empty() || name.contains('\0') {
        return Err(Error::Invalid(format!("image {image_id}: name must be non-empty and free of NUL bytes")));
    }
    Ok(())
}

/// cameras.txt contents.
pub fn cameras_to_text(cameras: &BTreeMap<u32, Camera>) -> Result<String> {
    let mut s = String::new();
    s.push_str("# Camera list with one line of data per camera:\n");
    s.push_str("#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]\n");
    let _ = writeln!(s, "# Number of cameras: {}", cameras.len());
    for c in cameras.values() {
        check_params(c)?;
        let _ = write!(s, "{} {} {} {}", c.id, c.model.name(), c.width, c.height);
        for p in &c.params {
            let _ = write!(s, " {p}");
        }
        s.push('\n');
    }
    Ok(s)
}

pub(crate) fn check_params(c: &Camera) -> Result<()> {
    if c.params.len() != c.model.num_params() {
        return Err(Error::Invalid(format!(
            "camera {}: model {} needs {} parameters, has {}",
            c.id,
            c.model,
            c.model.num_params(),
            c.params.len()
        )));
    }
    check_finite(|| format!("camera {}", c.id), &c.params)
}

pub(crate) fn check_image(im: &Image) -> Result<()> {
    check_name(&im.name, im.id)?;
    let q = im.cam_from_world.qvec();
    let t = im.cam_from_world.translation;
    check_finite(|| format!("image {} pose", im.id), &[q[0], q[1], q[2], q[3], t.x, t.y, t.z])?;
    for p in &im.points2d {
        check_finite(|| format!("image {} keypoints", im.id), &[p.xy.x, p.xy.y])?;
    }
    Ok(())
}

pub(crate) fn check_point(p: &Point3D) -> Result<()> {
    check_finite(|| format!("point {}", p.id), &[p.xyz.x, p.xyz.y, p.xyz.z, p.error])
}

/// images.txt contents.
pub fn images_to_text(images: &BTreeMap<u32, Image>) -> Result<String> {
    let with_point: usize = images.values().map(|i| i.points2d.iter().filter(|p| p.point3d_id.is_some()).count()).sum();
    let mean = if images.is_empty() { 0.0 } else { with_point as f64 / images.len() as f64 };
    let mut s = String::new();
    s.push_str("# Image list with two lines of data per image:\n");
    s.push_str("#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME\n");
    s.push_str("#   POINTS2D[] as (X, Y, POINT3D_ID)\n");
    let _ = writeln!(s, "# Number of images: {}, mean observations per image: {mean}", images.len());
    for im in images.values() {
        check_image(im)?;
        if im.name.chars().any(char::is_whitespace) {
            return Err(Error::Invalid(format!(
                "image {}: name `{}` contains whitespace, which text models cannot hold",
                im.id, im.name
            )));
        }
        let [qw, qx, qy, qz] = im.cam_from_world.qvec();
        let t = im.cam_from_world.translation;
        let _ = writeln!(s, "{} {qw} {qx} {qy} {qz} {} {} {} {} {}", im.id, t.x, t.y, t.z, im.camera_id, im.name);
        let mut first = true;
        for p in &im.points2d {
            if !first {
                s.push(' ');
            }
            first = false;
            match p.point3d_id {
                Some(id) => write!(s, "{} {} {id}", p.xy.x, p.xy.y),
                None => write!(s, "{} {} -1", p.xy.x, p.xy.y),
            }
            .ok();
        }
        s.push('\n');
    }
    Ok(s)
}

/// points3D.txt contents.
pub fn points3d_to_text(points: &BTreeMap<u64, Point3D>) -> Result<String> {
    let obs: usize = points.values().map(|p| p.track.len()).sum();
    let mean = if points.is_empty() { 0.0 } else { obs as f64 / points.len() as f64 };
    let mut s = String::new();
    s.push_str("# 3D point list with one line of data per point:\n");
    s.push_str("#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)\n");
    let _ = writeln!(s, "# Number of points: {}, mean track length: {mean}", points.len());
    for p in points.values() {
        check_point(p)?;
        let _ = write!(
            s,
            "{} {} {} {} {} {} {} {}",
            p.id, p.xyz.x, p.xyz.y, p.xyz.z, p.rgb[0], p.rgb[1], p.rgb[2], p.error
        );
        for t in &p.track {
            let _ = write!(s, " {} {}", t.image_id, t.point2d_idx);
        }
        s.push('\n');
    }
    Ok(s)
}
