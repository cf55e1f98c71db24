//! Inference: label map, plane parameters and plane-induced depth for one image
//! (spec planerecover.md §5), and their conversion to planeforge's records.
use crate::error::{Error, Result};
use crate::model::{PlaneNet, NUM_PLANES};
use burn::tensor::activation::softmax;
use burn::tensor::Tensor;
use image::{GrayImage, ImageBuffer, Luma};
use planeforge_core::atomic::write_atomic;
use planeforge_core::out::OutWriter;
use planeforge_core::project::OutDir;
use planeforge_core::records::{FramePlanes, LabelRecord};
use planeforge_core::sink::{FrameResult, Sink};
use planeforge_core::Plane;
use std::path::PathBuf;

/// One image's prediction at the network's input size.
#[derive(Clone, Debug)]
pub struct Prediction {
    pub width: usize,
    pub height: usize,
    /// Row-major, 0 = non-planar, k = plane k−1 of `planes` (1..=m).
    pub labels: Vec<u8>,
    /// p = n/d per plane (pᵀQ = 1 for points Q of the plane, camera frame).
    pub planes: [[f32; 3]; NUM_PLANES],
    /// Planar probability per pixel (Σ of the plane channels), row-major.
    pub planar_prob: Vec<f32>,
}

/// Runs the network on a [1, 3, H, W] input.
pub fn predict(model: &PlaneNet, input: Tensor<4>) -> Prediction {
    let [_, _, h, w] = input.dims();
    let out = model.forward(input);
    let [logits, ..] = out.logits;
    let k = crate::model::SEG_CHANNELS;
    let prob = softmax(logits, 1);
    let probs = prob.into_data();
    let probs: Vec<f32> = probs.as_slice::<f32>().map(|s| s.to_vec()).unwrap_or_default();
    let pl = out.planes.into_data();
    let pl: Vec<f32> = pl.as_slice::<f32>().map(|s| s.to_vec()).unwrap_or_default();
    let n = h * w;
    let mut labels = vec![0u8; n];
    let mut planar_prob = vec![0f32; n];
    for q in 0..n {
        // Argmax over the m + 1 channels; the first maximum wins a tie.
        let mut best = 0;
        let mut bv = f32::NEG_INFINITY;
        let mut planar = 0.0;
        for c in 0..k {
            let v = probs.get(c * n + q).copied().unwrap_or(0.0);
            if v > bv {
                bv = v;
                best = c;
            }
            if c < NUM_PLANES {
                planar += v;
            }
        }
        labels[q] = if best == NUM_PLANES { 0 } else { best as u8 + 1 };
        planar_prob[q] = planar;
    }
    let mut planes = [[0f32; 3]; NUM_PLANES];
    for (i, p) in planes.iter_mut().enumerate() {
        for j in 0..3 {
            p[j] = pl.get(i * 3 + j).copied().unwrap_or(0.0);
        }
    }
    Prediction { width: w, height: h, labels, planes, planar_prob }
}

/// p = n/d (pᵀX = 1) → planeforge's n·X + d = 0 with unit n: n = p/|p|, d = −1/|p|.
/// None for p = 0 (a plane at infinity).
pub fn plane_from_p(p: [f32; 3]) -> Option<Plane> {
    let v = nalgebra::Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64);
    let norm = v.norm();
    if !(norm > 1e-12) || !norm.is_finite() {
        return None;
    }
    Plane::new(v / norm, -1.0 / norm)
}

/// Depth z = 1/(pᵀK⁻¹q̃) of plane `p` at pixel (x, y) of the integer grid (PlaneRecover's),
/// None where the ray does not meet the plane in front of the camera.
pub fn plane_depth(p: [f32; 3], k: [f32; 4], x: usize, y: usize) -> Option<f32> {
    let rx = (x as f32 - k[2]) / k[0];
    let ry = (y as f32 - k[3]) / k[1];
    let inv = p[0] * rx + p[1] * ry + p[2];
    (inv > 1e-10).then(|| 1.0 / inv)
}

impl Prediction {
    pub fn label_image(&self) -> GrayImage {
        ImageBuffer::from_fn(self.width as u32, self.height as u32, |x, y| {
            Luma([self.labels[y as usize * self.width + x as usize]])
        })
    }

    /// Depth of each pixel's own plane (metres, 0 on non-planar pixels and where the plane is
    /// behind the camera), as PlaneRecover's test script computes it.
    pub fn depth(&self, k: [f32; 4]) -> Vec<f32> {
        let mut d = vec![0f32; self.width * self.height];
        for y in 0..self.height {
            for x in 0..self.width {
                let l = self.labels[y * self.width + x];
                if l > 0 {
                    d[y * self.width + x] = plane_depth(self.planes[l as usize - 1], k, x, y).unwrap_or(0.0);
                }
            }
        }
        d
    }

    /// The depth as PlaneRecover writes it: uint16 centimetres, clipped to [0.1, 100] m on
    /// planar pixels, 0 elsewhere.
    pub fn depth_png(&self, k: [f32; 4]) -> ImageBuffer<Luma<u16>, Vec<u16>> {
        let d = self.depth(k);
        ImageBuffer::from_fn(self.width as u32, self.height as u32, |x, y| {
            let v = d[y as usize * self.width + x as usize];
            Luma([if v > 0.0 { (v.clamp(0.1, 100.0) * 100.0).round() as u16 } else { 0 }])
        })
    }

    /// The frame's record in planeforge's `out/planes/<stem>.json` form. Planes are in the camera
    /// frame; with no pose known the world fields repeat them. Labels without pixels are left out.
    pub fn frame_planes(&self, image: &str) -> FramePlanes {
        let mut counts = [0u64; NUM_PLANES + 1];
        for &l in &self.labels {
            counts[l as usize] += 1;
        }
        let mut labels = Vec::new();
        for i in 0..NUM_PLANES {
            let pixels = counts[i + 1];
            if pixels == 0 {
                continue;
            }
            let (n, d) = match plane_from_p(self.planes[i]) {
                Some(pl) => ([pl.n.x, pl.n.y, pl.n.z], pl.d),
                None => ([0.0, 0.0, 1.0], f64::MAX),
            };
            labels.push(LabelRecord {
                label: i as u32 + 1,
                plane_id: i as u32,
                class: None,
                n_world: n,
                d_world: d,
                n_cam: n,
                d_cam: d,
                pixels,
                inlier_ratio: 0.0,
                rms_m: 0.0,
            });
        }
        FramePlanes {
            image: image.to_string(),
            width: self.width as u32,
            height: self.height as u32,
            cam_from_world: None,
            labels,
            quality: Default::default(),
        }
    }
}

/// Writes predictions as an `out/`-style folder that `planeforge eval --pred` reads:
/// `segmentation/<stem>.png` and `planes/<stem>.json` through the folder's [`OutDir`] writer,
/// and `depth/<stem>.png` (uint16 cm) beside them when the intrinsics are known.
pub struct PredictionWriter {
    frames: OutWriter,
    depth: PathBuf,
}

impl PredictionWriter {
    pub fn new(out: &OutDir) -> Result<PredictionWriter> {
        Ok(PredictionWriter { frames: OutWriter::new(out.path())?, depth: out.path().join("depth") })
    }

    /// Writes frame `index` (named `stem`; `image` is recorded as its source).
    pub fn write(&self, index: usize, stem: &str, image: &str, pred: &Prediction, k: Option<[f32; 4]>) -> Result<()> {
        if let Some(k) = k {
            let path = self.depth.join(format!("{stem}.png"));
            let mut bytes = std::io::Cursor::new(Vec::new());
            image::DynamicImage::ImageLuma16(pred.depth_png(k))
                .write_to(&mut bytes, image::ImageFormat::Png)
                .map_err(|e| Error::image(&path, e))?;
            let bytes = bytes.into_inner();
            write_atomic(&path, &bytes)?;
        }
        let result = FrameResult {
            frame_index: index,
            stem: stem.to_string(),
            labels: pred.label_image(),
            planes: pred.frame_planes(image),
        };
        Ok(self.frames.accept(&result)?)
    }
}
