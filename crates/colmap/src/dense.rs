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
use std::io::Read;
use std::path::Path;

/// Longest accepted header number; more digits cannot describe a map that fits in memory.
const MAX_DIGITS: usize = 12;
/// Longest possible header: three numbers and their `&`.
const HEADER_MAX: usize = 3 * (MAX_DIGITS + 1);
/// Read buffer for streaming a map body (a multiple of 4, below malloc's mmap threshold).
const CHUNK: usize = 64 * 1024;

fn le_f32(c: &[u8]) -> f32 {
    f32::from_le_bytes([c[0], c[1], c[2], c[3]])
}

/// The `W&H&C&` header: dimensions, its length in bytes, and the number of values that follow.
struct Header {
    width: usize,
    height: usize,
    channels: usize,
    len: usize,
    count: usize,
}

impl Header {
    fn parse(bytes: &[u8], path: &Path) -> Result<Header> {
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
        let count = width
            .checked_mul(height)
            .and_then(|n| n.checked_mul(channels))
            .filter(|n| n.checked_mul(4).is_some())
            .ok_or_else(|| err(0, format!("header: {width}×{height}×{channels} is too large")))?;
        Ok(Header { width, height, channels, len: pos, count })
    }

    fn check_body(&self, body_len: usize, path: &Path) -> Result<()> {
        let expected = 4 * self.count;
        if body_len == expected {
            return Ok(());
        }
        Err(Error::Binary {
            path: path.to_path_buf(),
            offset: self.len as u64,
            msg: format!(
                "{}×{}×{} map needs {expected} bytes of f32 data after the {}-byte header, found {body_len}{}",
                self.width,
                self.height,
                self.channels,
                self.len,
                if body_len < expected { " (truncated)" } else { " (trailing data)" }
            ),
        })
    }
}

/// Largest map read at all: 2^28 values (1 GiB of f32), beyond any camera planeforge handles.
pub const MAX_MAP_VALUES: usize = 1 << 28;

/// Dimensions a map file may have, checked against its header before the body is read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MapLimits {
    pub max_width: usize,
    pub max_height: usize,
    /// Required channel count (None = any).
    pub channels: Option<usize>,
}

impl MapLimits {
    /// Only the global maximum.
    pub const ANY: MapLimits = MapLimits { max_width: usize::MAX, max_height: usize::MAX, channels: None };

    /// A map of a `width`×`height` image with `channels` channels (maps may be smaller).
    pub fn for_image(width: u64, height: u64, channels: usize) -> MapLimits {
        MapLimits {
            max_width: usize::try_from(width).unwrap_or(usize::MAX),
            max_height: usize::try_from(height).unwrap_or(usize::MAX),
            channels: Some(channels),
        }
    }

    fn check(&self, h: &Header, path: &Path) -> Result<()> {
        let err = |msg: String| Err(Error::Binary { path: path.to_path_buf(), offset: 0, msg });
        if let Some(c) = self.channels {
            if h.channels != c {
                return err(format!("expected a map with {c} channel(s), the header says {}", h.channels));
            }
        }
        if h.width > self.max_width || h.height > self.max_height {
            return err(format!(
                "header says {}×{}, larger than its {}×{} image",
                h.width, h.height, self.max_width, self.max_height
            ));
        }
        if h.count > MAX_MAP_VALUES {
            return err(format!(
                "header says {}×{}×{} values, more than the {MAX_MAP_VALUES} read at most",
                h.width, h.height, h.channels
            ));
        }
        Ok(())
    }
}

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
    /// Reads a map file. The body is streamed through a small buffer straight into the output, so
    /// the only large allocation is the map itself (a whole-file buffer beside it doubles the page
    /// faults, which costs more than the conversion).
    pub fn read(path: &Path) -> Result<DenseMap> {
        DenseMap::read_within(path, MapLimits::ANY)
    }
    /// [`DenseMap::read`] refusing, before anything is allocated, a header whose dimensions exceed
    /// `limits` (the frame's camera: a map is never larger than its image) or the channel count.
    pub fn read_within(path: &Path, limits: MapLimits) -> Result<DenseMap> {
        let io = |e| fsio::io_err(path, e);
        let mut file = std::fs::File::open(path).map_err(io)?;
        let file_len = file.metadata().map_err(io)?.len();
        // The header is at most three numbers of MAX_DIGITS digits and their `&`.
        let mut prefix = Vec::with_capacity(HEADER_MAX);
        (&mut file).take(HEADER_MAX as u64).read_to_end(&mut prefix).map_err(io)?;
        let h = Header::parse(&prefix, path)?;
        limits.check(&h, path)?;
        h.check_body(usize::try_from(file_len).unwrap_or(usize::MAX).saturating_sub(h.len), path)?;
        let mut data = Vec::with_capacity(h.count);
        let mut pending = prefix.split_off(h.len);
        let mut buf = vec![0u8; CHUNK];
        loop {
            let want = (4 * h.count).saturating_sub(4 * data.len() + pending.len());
            if want == 0 {
                break;
            }
            let n = file.read(&mut buf[..want.min(CHUNK)]).map_err(io)?;
            if n == 0 {
                let at = h.len + 4 * data.len() + pending.len();
                return Err(Error::Binary {
                    path: path.to_path_buf(),
                    offset: at as u64,
                    msg: "truncated while reading (the file shrank)".into(),
                });
            }
            let mut chunk = &buf[..n];
            if !pending.is_empty() {
                let take = (4 - pending.len() % 4) % 4;
                let take = take.min(chunk.len());
                pending.extend_from_slice(&chunk[..take]);
                chunk = &chunk[take..];
                if pending.len() % 4 == 0 {
                    data.extend(pending.chunks_exact(4).map(le_f32));
                    pending.clear();
                }
            }
            let whole = chunk.len() / 4 * 4;
            data.extend(chunk[..whole].chunks_exact(4).map(le_f32));
            pending.extend_from_slice(&chunk[whole..]);
        }
        if !pending.is_empty() {
            data.extend(pending.chunks_exact(4).map(le_f32));
        }
        // The size was checked up front; a file that grew meanwhile still must not pass.
        let mut extra = [0u8; 1];
        if file.read(&mut extra).map_err(io)? != 0 {
            return Err(Error::Binary {
                path: path.to_path_buf(),
                offset: (h.len + 4 * h.count) as u64,
                msg: "trailing data after the map (the file grew while reading)".into(),
            });
        }
        Ok(DenseMap { width: h.width, height: h.height, channels: h.channels, data })
    }
    /// Parses the bytes of a `.bin` map; `path` only names the source in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<DenseMap> {
        let h = Header::parse(bytes, path)?;
        let body = &bytes[h.len..];
        h.check_body(body.len(), path)?;
        // One pass over the bytes, no per-value parsing: the compiler turns this into a copy.
        let data = body.chunks_exact(4).map(le_f32).collect();
        Ok(DenseMap { width: h.width, height: h.height, channels: h.channels, data })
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
    /// A depth map of a `width`×`height` image (see [`DenseMap::read_within`]).
    pub fn read_for_image(path: &Path, width: u64, height: u64) -> Result<DepthMap> {
        DenseMap::read_within(path, MapLimits::for_image(width, height, 1)).map(DepthMap)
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
    /// A normal map of a `width`×`height` image (see [`DenseMap::read_within`]).
    pub fn read_for_image(path: &Path, width: u64, height: u64) -> Result<NormalMap> {
        DenseMap::read_within(path, MapLimits::for_image(width, height, 3)).map(NormalMap)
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
