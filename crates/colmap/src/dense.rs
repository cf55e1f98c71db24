//! COLMAP dense maps (`stereo/depth_maps/*.bin`, `stereo/normal_maps/*.bin`): ASCII header
//! `W&H&C&` then W·H·C little-endian f32, channel-planar (index c·W·H + row·W + col).
use crate::error::Result;
use std::path::Path;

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
        todo!("{}", path.display())
    }
    /// Parses the bytes of a `.bin` map; `path` only names the source in errors.
    pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<DenseMap> {
        todo!("{}{}", bytes.len(), path.display())
    }
    pub fn to_bytes(&self) -> Vec<u8> {
        todo!()
    }
    /// Atomic write (temp file + fsync + rename).
    pub fn write(&self, path: &Path) -> Result<()> {
        todo!("{}", path.display())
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
        todo!("{}", path.display())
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
        todo!("{}", path.display())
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
