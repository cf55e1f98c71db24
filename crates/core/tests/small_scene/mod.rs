//! What the small exact scenes of the propagation tests share: a pinhole camera, still frames at
//! the origin painted pixel by pixel, pixel rectangles, and a sink that keeps the answers.
#![allow(dead_code)]
use image::{Rgb, RgbImage};
use planeforge_core::colmap::{Camera, CameraModel, DepthMap, Pose};
use planeforge_core::propagate::{FrameInfo, FrameMaps, FrameSource};
use planeforge_core::sink::{FrameResult, Sink};
use std::sync::Mutex;

/// A `w`×`h` pinhole camera of focal length `f` pixels, principal point at the centre.
pub fn pinhole(w: usize, h: usize, f: f64) -> Camera {
    Camera {
        id: 1,
        model: CameraModel::Pinhole,
        width: w as u64,
        height: h as u64,
        params: vec![f, f, w as f64 / 2.0, h as f64 / 2.0],
    }
}

/// `n` frames `000000.png`, `000001.png`, … all at the origin looking down +z.
pub fn still_frames(n: usize, w: usize, h: usize) -> Vec<FrameInfo> {
    (0..n)
        .map(|i| FrameInfo {
            name: format!("{i:06}.png"),
            stem: format!("{i:06}"),
            image_width: w as u32,
            image_height: h as u32,
            cam_from_world: Pose::identity(),
        })
        .collect()
}

/// Pixel rectangles [c0, c1) × [r0, r1).
pub struct Rect(pub [usize; 4]);

impl Rect {
    pub fn holds(&self, c: usize, r: usize) -> bool {
        let [c0, c1, r0, r1] = self.0;
        (c0..c1).contains(&c) && (r0..r1).contains(&r)
    }
}

/// A sink that keeps every frame's answer.
#[derive(Default)]
pub struct Collect(pub Mutex<Vec<FrameResult>>);

impl Sink for Collect {
    fn accept(&self, r: &FrameResult) -> planeforge_core::Result<()> {
        self.0.lock().unwrap().push(r.clone());
        Ok(())
    }
}

/// Still `w`×`h` pinhole frames (focal length `f`) whose depth is painted per pixel:
/// `depth(frame, column, row)`, 0 = none; with `image`, the frames have an image painted the same way.
pub struct Painted {
    pub frames: Vec<FrameInfo>,
    pub size: (usize, usize, f64),
    pub depth: fn(usize, usize, usize) -> f32,
    pub image: Option<fn(usize, usize, usize) -> Rgb<u8>>,
}

impl Painted {
    /// `n` still frames.
    pub fn new(n: usize, size: (usize, usize, f64), depth: fn(usize, usize, usize) -> f32) -> Painted {
        Painted { frames: still_frames(n, size.0, size.1), size, depth, image: None }
    }
}

impl FrameSource for Painted {
    fn frames(&self) -> &[FrameInfo] {
        &self.frames
    }
    fn load(&self, index: usize, _second: bool) -> planeforge_core::Result<Option<FrameMaps>> {
        let (w, h, f) = self.size;
        let depth = (0..w * h).map(|i| (self.depth)(index, i % w, i / w)).collect();
        let camera = pinhole(w, h, f);
        Ok(Some(FrameMaps { camera, depth: DepthMap::new(w, h, depth), normals: None, second_depth: None }))
    }
    fn image(&self, index: usize) -> planeforge_core::Result<Option<RgbImage>> {
        let (w, h, _) = self.size;
        Ok(self.image.map(|paint| RgbImage::from_fn(w as u32, h as u32, |c, r| paint(index, c as usize, r as usize))))
    }
}
