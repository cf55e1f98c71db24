//! One frame's evaluation input, in memory: a ground-truth and a predicted label map of one size,
//! the camera-frame plane of every label, and optionally exact depth and per-pixel rays.
use crate::plane::Plane;
use nalgebra::Vector3;
use planeforge_colmap::Camera;
use std::collections::BTreeMap;
use std::sync::Arc;

/// A label map, row-major. 0 = non-planar; other values name planes (prediction: 1..N of the
/// frame; synthetic ground truth: global plane id + 1).
#[derive(Clone, Debug, PartialEq)]
pub struct LabelMap {
    pub width: usize,
    pub height: usize,
    pub data: Vec<u16>,
}

impl LabelMap {
    pub fn new(width: usize, height: usize, data: Vec<u16>) -> LabelMap {
        LabelMap { width, height, data }
    }

    /// Nearest-neighbour resample to `width`×`height` with the pixel-centre convention: target
    /// pixel (c, r) takes the source pixel containing ((c + 0.5)·W/w, (r + 0.5)·H/h).
    pub fn resized_nearest(&self, width: usize, height: usize) -> LabelMap {
        if width == self.width && height == self.height {
            return self.clone();
        }
        let cols: Vec<usize> = (0..width)
            .map(|c| (((c as f64 + 0.5) * self.width as f64 / width as f64) as usize).min(self.width - 1))
            .collect();
        let mut data = Vec::with_capacity(width * height);
        for r in 0..height {
            let sr = (((r as f64 + 0.5) * self.height as f64 / height as f64) as usize).min(self.height - 1);
            let row = &self.data[sr * self.width..(sr + 1) * self.width];
            data.extend(cols.iter().map(|&sc| row[sc]));
        }
        LabelMap { width, height, data }
    }
}

/// Camera-frame viewing rays with z = 1, one per pixel centre, row-major: the point at z-depth
/// `z` seen by pixel p is `z·ray[p]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Rays {
    pub width: usize,
    pub height: usize,
    pub data: Vec<Vector3<f64>>,
}

impl Rays {
    /// Pinhole rays K⁻¹[c + 0.5, r + 0.5, 1].
    pub fn pinhole(width: usize, height: usize, fx: f64, fy: f64, cx: f64, cy: f64) -> Rays {
        let mut data = Vec::with_capacity(width * height);
        for r in 0..height {
            let y = (r as f64 + 0.5 - cy) / fy;
            for c in 0..width {
                data.push(Vector3::new((c as f64 + 0.5 - cx) / fx, y, 1.0));
            }
        }
        Rays { width, height, data }
    }

    /// Rays of a COLMAP camera (its own model and distortion) at its stored size.
    pub fn from_camera(camera: &Camera) -> crate::Result<Rays> {
        let (width, height) = (camera.width as usize, camera.height as usize);
        let mut data = Vec::with_capacity(width * height);
        for r in 0..height {
            for c in 0..width {
                let px = nalgebra::Vector2::new(c as f64 + 0.5, r as f64 + 0.5);
                data.push(camera.unproject(&px)?);
            }
        }
        Ok(Rays { width, height, data })
    }
}

/// Where a frame's ground-truth depth comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DepthSource {
    /// An exact depth map (synthetic `gt/depth/`).
    Map,
    /// Induced by the ground-truth plane on ground-truth planar pixels, none elsewhere (the
    /// ScanNet benchmark's convention).
    GtPlanes,
    /// No depth: no intrinsics were available.
    None,
}

/// Everything the metrics of one frame need.
#[derive(Clone, Debug)]
pub struct FrameInput {
    pub stem: String,
    pub gt: LabelMap,
    pub pred: LabelMap,
    /// Camera-frame plane of each ground-truth label (n·X + d = 0, metres).
    pub gt_planes: BTreeMap<u16, Plane>,
    /// Camera-frame plane of each predicted label.
    pub pred_planes: BTreeMap<u16, Plane>,
    /// Exact ground-truth z-depth in metres, row-major at the label maps' size; ≤ 0 = none.
    pub gt_depth: Option<Vec<f32>>,
    /// Rays at the label maps' size; without them no depth metric is computed.
    pub rays: Option<Arc<Rays>>,
    /// Signed frame distance to the key frame the prediction came from (propagation output).
    pub key_distance: Option<i64>,
}
