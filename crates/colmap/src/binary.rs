//! COLMAP's binary model files: cameras.bin, images.bin, points3D.bin (little-endian, packed).
//!
//! Layouts (unchanged since COLMAP 3.8):
//! - cameras.bin: `u64 n`, then per camera `u32 id, i32 model_id, u64 width, u64 height,
//!   f64 params[P(model)]`. P is not stored, so an unknown model id stops the parse.
//! - images.bin: `u64 n`, then per image `u32 id, f64 qw qx qy qz, f64 tx ty tz, u32 camera_id,
//!   name bytes + NUL, u64 n2d, n2d × (f64 x, f64 y, u64 point3D_id)`; u64::MAX = no 3-D point.
//! - points3D.bin: `u64 n`, then per point `u64 id, f64 x y z, u8 r g b, f64 error, u64 track_len,
//!   track_len × (u32 image_id, u32 point2D_idx)`.
//!
//! Parsing is strict: a file must end exactly after its last record, so a wrong count is caught.
//! Every error names the file and the byte offset where the fault is.
use crate::camera::{Camera, CameraModel};
use crate::error::{Error, Result};
use crate::model::{Image, Point2D, Point3D, TrackElement};
use crate::text::{check_image, check_params, check_point, checked_pose};
use nalgebra::{Vector2, Vector3};
use std::collections::BTreeMap;
use std::path::Path;

struct Reader<'a> {
    b: &'a [u8],
    pos: usize,
    path: &'a Path,
    /// The record being read (kind and id), named in errors; formatting it only on error keeps
    /// the per-field cost to a bounds check.
    record: Option<(&'static str, u64)>,
}

impl<'a> Reader<'a> {
    fn new(b: &'a [u8], path: &'a Path) -> Self {
        Reader { b, pos: 0, path, record: None }
    }

    fn err_at(&self, offset: usize, msg: String) -> Error {
        let msg = match self.record {
            Some((kind, id)) => format!("{kind} {id}: {msg}"),
            None => msg,
        };
        Error::Binary { path: self.path.to_path_buf(), offset: offset as u64, msg }
    }

    fn take<const N: usize>(&mut self, what: &str) -> Result<[u8; N]> {
        let end = self.pos.checked_add(N).filter(|&e| e <= self.b.len());
        match end.and_then(|e| self.b.get(self.pos..e)) {
            Some(s) => {
                let mut a = [0u8; N];
                a.copy_from_slice(s);
                self.pos += N;
                Ok(a)
            }
            None => Err(self.err_at(
                self.pos,
                format!("truncated: expected {N} bytes for {what}, file ends at byte {}", self.b.len()),
            )),
        }
    }

    fn u8(&mut self, what: &str) -> Result<u8> {
        Ok(self.take::<1>(what)?[0])
    }
    fn u32(&mut self, what: &str) -> Result<u32> {
        Ok(u32::from_le_bytes(self.take(what)?))
    }
    fn i32(&mut self, what: &str) -> Result<i32> {
        Ok(i32::from_le_bytes(self.take(what)?))
    }
    fn u64(&mut self, what: &str) -> Result<u64> {
        Ok(u64::from_le_bytes(self.take(what)?))
    }
    fn f64(&mut self, what: &str) -> Result<f64> {
        let at = self.pos;
        let x = f64::from_le_bytes(self.take(what)?);
        if x.is_finite() {
            Ok(x)
        } else {
            Err(self.err_at(at, format!("{what} must be finite, found {x}")))
        }
    }

    /// A record count; `min_record` bytes per record bound what the rest of the file can hold, so
    /// a corrupt count fails here instead of allocating.
    fn count(&mut self, what: &str, min_record: usize) -> Result<usize> {
        let at = self.pos;
        let n = self.u64(what)?;
        let left = (self.b.len() - self.pos) as u64;
        if n.checked_mul(min_record as u64).is_none_or(|need| need > left) {
            return Err(self.err_at(
                at,
                format!("{what} is {n}, but only {left} bytes follow (at least {min_record} per record)"),
            ));
        }
        Ok(n as usize)
    }

    fn cstring(&mut self, what: &str) -> Result<String> {
        let at = self.pos;
        let rest = self.b.get(self.pos..).unwrap_or(&[]);
        let len = rest
            .iter()
            .position(|&c| c == 0)
            .ok_or_else(|| self.err_at(at, format!("truncated: {what} has no terminating NUL byte")))?;
        let s = std::str::from_utf8(&rest[..len])
            .map_err(|e| self.err_at(at + e.valid_up_to(), format!("{what} is not valid UTF-8")))?;
        if s.is_empty() {
            return Err(self.err_at(at, format!("{what} is empty")));
        }
        self.pos += len + 1;
        Ok(s.to_string())
    }

    fn finish(&mut self, what: &str) -> Result<()> {
        self.record = None;
        if self.pos == self.b.len() {
            Ok(())
        } else {
            Err(self.err_at(
                self.pos,
                format!("{} unexpected bytes after the last {what} (wrong count?)", self.b.len() - self.pos),
            ))
        }
    }
}

fn dup(r: &Reader<'_>, at: usize, what: &str, id: impl std::fmt::Display) -> Error {
    r.err_at(at, format!("duplicate {what} {id}"))
}

/// Parses cameras.bin; `path` only names the source in errors.
pub fn parse_cameras_binary(bytes: &[u8], path: &Path) -> Result<BTreeMap<u32, Camera>> {
    let mut r = Reader::new(bytes, path);
    let n = r.count("number of cameras", 24)?;
    let mut out = BTreeMap::new();
    for _ in 0..n {
        r.record = None;
        let start = r.pos;
        let id = r.u32("camera_id")?;
        r.record = Some(("camera", u64::from(id)));
        let model_at = r.pos;
        let model_id = r.i32("model_id")?;
        let model = CameraModel::from_id(model_id)
            .ok_or_else(|| r.err_at(model_at, format!("unknown camera model id {model_id} (known: 0-17)")))?;
        let width = r.u64("width")?;
        let height = r.u64("height")?;
        let mut params = Vec::with_capacity(model.num_params());
        for _ in 0..model.num_params() {
            params.push(r.f64("camera parameter")?);
        }
        if out.insert(id, Camera { id, model, width, height, params }).is_some() {
            return Err(dup(&r, start, "camera id", id));
        }
    }
    r.finish("camera")?;
    Ok(out)
}

/// Parses images.bin; `path` only names the source in errors.
pub fn parse_images_binary(bytes: &[u8], path: &Path) -> Result<BTreeMap<u32, Image>> {
    let mut r = Reader::new(bytes, path);
    let n = r.count("number of images", 4 + 56 + 4 + 2 + 8)?;
    let mut out = BTreeMap::new();
    for _ in 0..n {
        r.record = None;
        let start = r.pos;
        let id = r.u32("image_id")?;
        r.record = Some(("image", u64::from(id)));
        let q_at = r.pos;
        let mut q = [0.0; 4];
        for (i, name) in ["qw", "qx", "qy", "qz"].iter().enumerate() {
            q[i] = r.f64(name)?;
        }
        let mut t = [0.0; 3];
        for (i, name) in ["tx", "ty", "tz"].iter().enumerate() {
            t[i] = r.f64(name)?;
        }
        let cam_from_world = checked_pose(q, t).map_err(|m| r.err_at(q_at, m))?;
        let camera_id = r.u32("camera_id")?;
        let name = r.cstring("name")?;
        let n2d = r.count("number of keypoints", 24)?;
        let mut points2d = Vec::with_capacity(n2d);
        for _ in 0..n2d {
            let x = r.f64("keypoint x")?;
            let y = r.f64("keypoint y")?;
            let p = r.u64("point3D_id")?;
            points2d.push(Point2D { xy: Vector2::new(x, y), point3d_id: (p != u64::MAX).then_some(p) });
        }
        if out.insert(id, Image { id, cam_from_world, camera_id, name, points2d }).is_some() {
            return Err(dup(&r, start, "image id", id));
        }
    }
    r.finish("image")?;
    Ok(out)
}

/// Parses points3D.bin; `path` only names the source in errors.
pub fn parse_points3d_binary(bytes: &[u8], path: &Path) -> Result<BTreeMap<u64, Point3D>> {
    let mut r = Reader::new(bytes, path);
    let n = r.count("number of points", 8 + 24 + 3 + 8 + 8)?;
    let mut out = BTreeMap::new();
    for _ in 0..n {
        r.record = None;
        let start = r.pos;
        let id = r.u64("point3D_id")?;
        r.record = Some(("point", id));
        let xyz = Vector3::new(r.f64("x")?, r.f64("y")?, r.f64("z")?);
        let rgb = [r.u8("r")?, r.u8("g")?, r.u8("b")?];
        let error = r.f64("error")?;
        let len = r.count("track length", 8)?;
        let mut track = Vec::with_capacity(len);
        for _ in 0..len {
            track.push(TrackElement { image_id: r.u32("track image_id")?, point2d_idx: r.u32("track point2D_idx")? });
        }
        if out.insert(id, Point3D { id, xyz, rgb, error, track }).is_some() {
            return Err(dup(&r, start, "point id", id));
        }
    }
    r.finish("point")?;
    Ok(out)
}

fn put_f64(out: &mut Vec<u8>, x: f64) {
    out.extend_from_slice(&x.to_le_bytes());
}

/// cameras.bin contents.
pub fn cameras_to_binary(cameras: &BTreeMap<u32, Camera>) -> Result<Vec<u8>> {
    let mut out = Vec::with_capacity(8 + cameras.len() * 64);
    out.extend_from_slice(&(cameras.len() as u64).to_le_bytes());
    for c in cameras.values() {
        check_params(c)?;
        out.extend_from_slice(&c.id.to_le_bytes());
        out.extend_from_slice(&c.model.id().to_le_bytes());
        out.extend_from_slice(&c.width.to_le_bytes());
        out.extend_from_slice(&c.height.to_le_bytes());
        for &p in &c.params {
            put_f64(&mut out, p);
        }
    }
    Ok(out)
}

/// images.bin contents.
pub fn images_to_binary(images: &BTreeMap<u32, Image>) -> Result<Vec<u8>> {
    let size: usize = images.values().map(|i| 73 + i.name.len() + 24 * i.points2d.len()).sum();
    let mut out = Vec::with_capacity(8 + size);
    out.extend_from_slice(&(images.len() as u64).to_le_bytes());
    for im in images.values() {
        check_image(im)?;
        out.extend_from_slice(&im.id.to_le_bytes());
        for q in im.cam_from_world.qvec() {
            put_f64(&mut out, q);
        }
        for t in im.cam_from_world.translation.iter() {
            put_f64(&mut out, *t);
        }
        out.extend_from_slice(&im.camera_id.to_le_bytes());
        out.extend_from_slice(im.name.as_bytes());
        out.push(0);
        out.extend_from_slice(&(im.points2d.len() as u64).to_le_bytes());
        for p in &im.points2d {
            put_f64(&mut out, p.xy.x);
            put_f64(&mut out, p.xy.y);
            out.extend_from_slice(&p.point3d_id.unwrap_or(u64::MAX).to_le_bytes());
        }
    }
    Ok(out)
}

/// points3D.bin contents.
pub fn points3d_to_binary(points: &BTreeMap<u64, Point3D>) -> Result<Vec<u8>> {
    let size: usize = points.values().map(|p| 51 + 8 * p.track.len()).sum();
    let mut out = Vec::with_capacity(8 + size);
    out.extend_from_slice(&(points.len() as u64).to_le_bytes());
    for p in points.values() {
        check_point(p)?;
        out.extend_from_slice(&p.id.to_le_bytes());
        for x in p.xyz.iter() {
            put_f64(&mut out, *x);
        }
        out.extend_from_slice(&p.rgb);
        put_f64(&mut out, p.error);
        out.extend_from_slice(&(p.track.len() as u64).to_le_bytes());
        for t in &p.track {
            out.extend_from_slice(&t.image_id.to_le_bytes());
            out.extend_from_slice(&t.point2d_idx.to_le_bytes());
        }
    }
    Ok(out)
}

/// The image count in the header of images.bin (for choosing between models without parsing).
pub fn count_images_binary(bytes: &[u8]) -> Option<u64> {
    bytes.get(..8).and_then(|b| b.try_into().ok()).map(u64::from_le_bytes)
}
