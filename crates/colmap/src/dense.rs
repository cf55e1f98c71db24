//! COLMAP dense maps (`stereo/depth_maps/*.bin`, `stereo/normal_maps/*.bin`): ASCII header
//! `W&H&C&` then W·H·C little-endian f32, channel-planar (index c·W·H + row·W + col).
//!
//! Pixel convention: element (row, col) is the pixel whose centre is (col + 0.5, row + 0.5) in the
//! sparse model's coordinates when the map has the image's size. COLMAP's own fusion back-projects
//! (col, row) without the half pixel; this crate stores maps as they are and leaves that choice to
//! the consumer. Maps smaller than the image (`max_image_size`) pair with `Camera::scaled_to`.
//! Values are kept as stored: depth ≤ 0 (or NaN) means no depth.
use crate::error::{Error, Result};
use crate::fsio;
use std::path::Path;

/// Longest accepted header number; more digits cannot describe a map that fits in memory.
const MAX_DIGITS: usize = 12;

fn with_channels(m: DenseMap, channels: usize, path: &Path) -> Result<DenseMap> {
    if m.channels == channels {
        Ok(m)
    } else {
        Err(Error::Binary {
            path: path.to_path_buf(),
            offset: 0,
            msg: format!("expected a map with {channels} channel(s), the header says {}", m.channels),
        })
    }
}

/// Which PatchMatch pass a map comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MapKind {
    Geometric,
    Photometric,
}

impl MapKind {
    /// "geometric" / "photometric", as in COLMAP's file names.
    pub fn as_str(self) -> &'static str {
        match self {
            MapKind::Geometric => "geometric",
            MapKind::Photometric => "photometric",
        }
    }
}

/// A raw dense map with any channel count, stored channel-planar as in the file.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseMap {
    pub width: usize,
    pub height: usize,
    pub channels: usize,
    pub data: Vec<f32>,
}

impl DenseMap {
    pub fn read(path: &Path) -> Result<DenseMap> {
        DenseMap::from_bytes(&fsio::read(path)?, path)
    }
    /// Parses the bytes of a `.bin` map; `path` only names the source in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<DenseMap> {
        let err = |offset: usize, msg: String| Error::Binary { path: path.to_path_buf(), offset: offset as u64, msg };
        let mut pos = 0;
        let mut dims = [0usize; 3];
        for (k, what) in ["width", "height", "channels"].iter().enumerate() {
            let start = pos;
            let digits = bytes[pos..].iter().take(MAX_DIGITS + 1).take_while(|b| b.is_ascii_digit()).count();
            if digits == 0 || digits > MAX_DIGITS {
                return Err(err(start, format!("header: expected {what} as decimal digits followed by `&`")));
            }
            pos += digits;
            if bytes.get(pos) != Some(&b'&') {
                return Err(err(pos, format!("header: expected `&` after {what}")));
            }
            // Only ASCII digits were taken, so this cannot fail; fall back to an error all the same.
            let value = std::str::from_utf8(&bytes[start..pos]).ok().and_then(|t| t.parse::<usize>().ok());
            dims[k] = match value {
                Some(v) if v > 0 => v,
                _ => return Err(err(start, format!("header: {what} must be a positive integer"))),
            };
            pos += 1;
        }
        let [width, height, channels] = dims;
        let count = width.checked_mul(height).and_then(|n| n.checked_mul(channels));
        let expected = count
            .and_then(|n| n.checked_mul(4))
            .ok_or_else(|| err(0, format!("header: {width}×{height}×{channels} is too large")))?;
        let body = &bytes[pos..];
        if body.len() != expected {
            return Err(err(
                pos,
                format!(
                    "{width}×{height}×{channels} map needs {expected} bytes of f32 data after the {pos}-byte header, found {}{}",
                    body.len(),
                    if body.len() < expected { " (truncated)" } else { " (trailing data)" }
                ),
            ));
        }
        // One pass over the bytes, no per-value parsing: the compiler turns this into a copy.
        let data = body.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
        Ok(DenseMap { width, height, channels, data })
    }
    pub fn to_bytes(&self) -> Vec<u8> {
        let header = format!("{}&{}&{}&", self.width, self.height, self.channels);
        let mut out = Vec::with_capacity(header.len() + 4 * self.data.len());
        out.extend_from_slice(header.as_bytes());
        for x in &self.data {
            out.extend_from_slice(&x.to_le_bytes());
        }
        out
    }
    /// Atomic write (temp file + fsync + rename).
    pub fn write(&self, path: &Path) -> Result<()> {
        let n = self.width.checked_mul(self.height).and_then(|n| n.checked_mul(self.channels));
        if self.width == 0 || self.height == 0 || self.channels == 0 || n != Some(self.data.len()) {
            return Err(Error::Invalid(format!(
                "{}: a {}×{}×{} map cannot hold {} values",
                path.display(),
                self.width,
                self.height,
                self.channels,
                self.data.len()
            )));
        }
        fsio::write_atomic(path, &self.to_bytes())
    }
    #[inline]
    pub fn get(&self, row: usize, col: usize, channel: usize) -> f32 {
        self.data[channel * self.width * self.height + row * self.width + col]
    }
}

/// z-depth in model units; ≤ 0 means no depth.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthMap(pub DenseMap);

/// Unit camera-frame normals, oriented towards the camera.
#[derive(Clone, Debug, PartialEq)]
pub struct NormalMap(pub DenseMap);

impl DepthMap {
    pub fn new(width: usize, height: usize, data: Vec<f32>) -> DepthMap {
        DepthMap(DenseMap { width, height, channels: 1, data })
    }
    pub fn read(path: &Path) -> Result<DepthMap> {
        DenseMap::read(path).and_then(|m| with_channels(m, 1, path)).map(DepthMap)
    }
    pub fn width(&self) -> usize {
        self.0.width
    }
    pub fn height(&self) -> usize {
        self.0.height
    }
    #[inline]
    pub fn depth(&self, row: usize, col: usize) -> f32 {
        self.0.data[row * self.0.width + col]
    }
}

impl NormalMap {
    pub fn read(path: &Path) -> Result<NormalMap> {
        DenseMap::read(path).and_then(|m| with_channels(m, 3, path)).map(NormalMap)
    }
    pub fn width(&self) -> usize {
        self.0.width
    }
    pub fn height(&self) -> usize {
        self.0.height
    }
    #[inline]
    pub fn normal(&self, row: usize, col: usize) -> [f32; 3] {
        let plane = self.0.width * self.0.height;
        let i = row * self.0.width + col;
        [self.0.data[i], self.0.data[plane + i], self.0.data[2 * plane + i]]
    }
}
