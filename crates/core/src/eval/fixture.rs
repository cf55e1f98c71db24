//! A synthetic street seen by a camera driving down it: exact ground truth and a prediction with
//! boundary and parameter errors that grow with the distance from the key frame. It feeds the
//! evaluation benchmark and the loader tests, in memory or written as an `out/` folder plus a
//! synthetic `gt/` folder.
use super::input::{FrameInput, LabelMap, Rays};
use crate::atomic::{write_atomic, write_json};
use crate::error::{Error, Result};
use crate::plane::Plane;
use crate::records::{FramePlanes, GtPlane, GtPlanes, LabelRecord, Quality};
use crate::sink::{FrameResult, Sink};
use image::ImageEncoder;
use nalgebra::Vector3;
use planeforge_colmap::{Camera, CameraModel, DepthMap, Image, Pose, Reconstruction};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

/// Metres the camera advances per frame.
const STEP_M: f64 = 0.8;
/// Frames between key frames.
const KEY_EVERY: usize = 10;
/// Beyond this a hit counts as non-planar (sky, far end).
const FAR_M: f64 = 80.0;

/// The street: a road, two facades and recessed windows every 8 m, world frame (y down).
pub struct Street {
    pub width: usize,
    pub height: usize,
    pub frames: usize,
    pub seed: u64,
    pub camera: Camera,
    /// Global plane id → world plane.
    pub planes: BTreeMap<u32, Plane>,
}

/// One generated frame.
pub struct StreetFrame {
    pub stem: String,
    pub pose: Pose,
    /// Ground truth: global plane id + 1.
    pub gt: LabelMap,
    pub depth: Vec<f32>,
    /// Prediction: this frame's labels 1..N.
    pub pred: LabelMap,
    pub pred_planes: BTreeMap<u16, Plane>,
    /// Global id of each predicted label.
    pub pred_ids: BTreeMap<u16, u32>,
    pub key_distance: i64,
}

fn plane(n: [f64; 3], d: f64) -> Plane {
    Plane { n: nalgebra::Unit::new_normalize(Vector3::new(n[0], n[1], n[2])), d }
}

impl Street {
    pub fn new(frames: usize, width: usize, height: usize, seed: u64) -> Street {
        let f = 0.8 * width as f64;
        let camera = Camera {
            id: 1,
            model: CameraModel::Pinhole,
            width: width as u64,
            height: height as u64,
            params: vec![f, f, width as f64 / 2.0, height as f64 / 2.0],
        };
        let mut planes = BTreeMap::from([
            (0, plane([0.0, 1.0, 0.0], -1.5)),
            (1, plane([1.0, 0.0, 0.0], 4.0)),
            (2, plane([1.0, 0.0, 0.0], -5.0)),
        ]);
        let blocks = ((frames as f64 * STEP_M + FAR_M) / 8.0).ceil() as u32 + 1;
        for b in 0..blocks {
            planes.insert(10 + 2 * b, plane([1.0, 0.0, 0.0], 4.2));
            planes.insert(11 + 2 * b, plane([1.0, 0.0, 0.0], -5.2));
        }
        Street { width, height, frames, seed, camera, planes }
    }

    /// The camera of frame `k`: looking down +z, advanced `STEP_M` per frame.
    pub fn pose(k: usize) -> Pose {
        Pose { rotation: nalgebra::UnitQuaternion::identity(), translation: -Vector3::new(0.0, 0.0, STEP_M * k as f64) }
    }

    pub fn stem(k: usize) -> String {
        format!("{k:06}")
    }

    /// Rays of the street's camera.
    pub fn rays(&self) -> Arc<Rays> {
        let [fx, fy, cx, cy] =
            [self.camera.params[0], self.camera.params[1], self.camera.params[2], self.camera.params[3]];
        Arc::new(Rays::pinhole(self.width, self.height, fx, fy, cx, cy))
    }

    /// Global id and world point of the first surface a world ray from `o` along `r` meets.
    fn cast(&self, o: &Vector3<f64>, r: &Vector3<f64>) -> Option<(u32, f64)> {
        let mut best: Option<(u32, f64)> = None;
        for id in 0..3u32 {
            let p = &self.planes[&id];
            let t = -(p.n.dot(o) + p.d) / p.n.dot(r);
            if t > 0.0 && t < FAR_M && best.is_none_or(|(_, bt)| t < bt) {
                best = Some((id, t));
            }
        }
        let (id, t) = best?;
        if id == 0 {
            return Some((0, t));
        }
        // A facade hit inside a window's rectangle sees the recessed window plane instead.
        let x = o + r * t;
        let block = (x.z / 8.0).floor();
        let in_window = x.y > -3.0 && x.y < -1.0 && x.z - 8.0 * block > 2.0 && x.z - 8.0 * block < 5.0 && block >= 0.0;
        if in_window {
            let wid = 10 + 2 * block as u32 + (id - 1);
            let p = &self.planes[&wid];
            let tw = -(p.n.dot(o) + p.d) / p.n.dot(r);
            return Some((wid, tw));
        }
        Some((id, t))
    }

    pub fn frame(&self, k: usize) -> StreetFrame {
        let (w, h) = (self.width, self.height);
        let centre = Vector3::new(0.0, 0.0, STEP_M * k as f64);
        let pose = Street::pose(k);
        let rays = self.rays();
        let mut gt = vec![0u16; w * h];
        let mut depth = vec![0f32; w * h];
        for p in 0..w * h {
            if let Some((id, t)) = self.cast(&centre, &rays.data[p]) {
                gt[p] = (id + 1) as u16;
                depth[p] = t as f32;
            }
        }
        let phase = k % KEY_EVERY;
        let key_distance = if phase <= KEY_EVERY / 2 { phase as i64 } else { phase as i64 - KEY_EVERY as i64 };
        // Boundary error: the prediction is the ground truth shifted by |key distance| / 2 pixels.
        let shift = (key_distance.unsigned_abs() / 2) as usize;
        let mut pred_ids = BTreeMap::new();
        let mut local = BTreeMap::new();
        for &v in &gt {
            if v > 0 && !local.contains_key(&v) {
                local.insert(v, 0u16);
            }
        }
        for (i, (v, l)) in local.iter_mut().enumerate() {
            *l = (i + 1).min(255) as u16;
            pred_ids.insert(*l, (*v - 1) as u32);
        }
        let mut pred = vec![0u16; w * h];
        for r in 0..h {
            for c in 0..w {
                let v = gt[r * w + c.saturating_sub(shift)];
                pred[r * w + c] = if v == 0 { 0 } else { local[&v] };
            }
        }
        let mut rng = Pcg64::seed_from_u64(self.seed ^ (k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let noise = 1.0 + key_distance.unsigned_abs() as f64;
        let pred_planes = pred_ids
            .iter()
            .map(|(&l, id)| {
                let cam = self.planes[id].to_cam(&pose);
                let dn =
                    Vector3::new(rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0));
                let n = cam.n.into_inner() + dn * 0.004 * noise;
                let d = cam.d + rng.random_range(-1.0..1.0) * 0.02 * noise;
                (l, Plane::new(n, d).unwrap_or(cam))
            })
            .collect();
        StreetFrame {
            stem: Street::stem(k),
            pose,
            gt: LabelMap::new(w, h, gt),
            depth,
            pred: LabelMap::new(w, h, pred),
            pred_planes,
            pred_ids,
            key_distance,
        }
    }

    /// Frame `k` as an evaluation input (rays shared between frames).
    pub fn input(&self, k: usize, rays: &Arc<Rays>) -> FrameInput {
        let f = self.frame(k);
        FrameInput {
            stem: f.stem,
            gt_planes: self.planes.iter().map(|(&id, p)| ((id + 1) as u16, p.to_cam(&f.pose))).collect(),
            gt: f.gt,
            pred: f.pred,
            pred_planes: f.pred_planes,
            gt_depth: Some(f.depth),
            rays: Some(rays.clone()),
            key_distance: Some(f.key_distance),
        }
    }

    /// Writes frames `0..frames` as an `out/`-style prediction folder and a synthetic `gt/` folder.
    pub fn write(&self, pred_dir: &Path, gt_dir: &Path) -> Result<()> {
        use rayon::prelude::*;
        let out = crate::out::OutWriter::new(pred_dir)?;
        for sub in ["segmentation", "depth"] {
            let p = gt_dir.join(sub);
            std::fs::create_dir_all(&p).map_err(|e| Error::io(&p, e))?;
        }
        let gt_planes = GtPlanes {
            planes: self
                .planes
                .iter()
                .map(|(&id, p)| GtPlane {
                    id,
                    class: if id == 0 { "road".into() } else { "facade".into() },
                    n: p.n.into_inner().into(),
                    d: p.d,
                })
                .collect(),
        };
        write_json(&gt_dir.join("planes.json"), &gt_planes)?;
        let mut model = Reconstruction::default();
        model.cameras.insert(1, self.camera.clone());
        for k in 0..self.frames {
            model.images.insert(
                k as u32 + 1,
                Image {
                    id: k as u32 + 1,
                    cam_from_world: Street::pose(k),
                    camera_id: 1,
                    name: format!("{}.png", Street::stem(k)),
                    points2d: Vec::new(),
                },
            );
        }
        model.write_binary(&gt_dir.join("sparse/0"))?;
        (0..self.frames).into_par_iter().try_for_each(|k| -> Result<()> {
            let f = self.frame(k);
            let labels: Vec<LabelRecord> = f
                .pred_planes
                .iter()
                .map(|(&l, p)| {
                    let world = p.to_world(&f.pose);
                    LabelRecord {
                        label: l as u32,
                        plane_id: f.pred_ids[&l],
                        class: None,
                        n_world: world.n.into_inner().into(),
                        d_world: world.d,
                        n_cam: p.n.into_inner().into(),
                        d_cam: p.d,
                        pixels: f.pred.data.iter().filter(|&&v| v == l).count() as u64,
                        inlier_ratio: 1.0,
                        rms_m: 0.0,
                    }
                })
                .collect();
            let q = f.pose.qvec();
            let t = f.pose.translation;
            let planes = FramePlanes {
                image: format!("{}.png", f.stem),
                width: self.width as u32,
                height: self.height as u32,
                cam_from_world: Some([q[0], q[1], q[2], q[3], t.x, t.y, t.z]),
                labels,
                quality: Quality {
                    source_key_frames: vec![Street::stem((k as i64 - f.key_distance) as usize)],
                    key_distance: f.key_distance,
                    ..Default::default()
                },
            };
            let gray = image::GrayImage::from_raw(
                self.width as u32,
                self.height as u32,
                f.pred.data.iter().map(|&v| v as u8).collect(),
            )
            .ok_or_else(|| Error::Invalid("label map size".into()))?;
            out.accept(&FrameResult { frame_index: k, stem: f.stem.clone(), labels: gray, planes })?;
            let png = gt_dir.join("segmentation").join(format!("{}.png", f.stem));
            let mut bytes = Vec::new();
            let raw: Vec<u8> = f.gt.data.iter().flat_map(|v| v.to_ne_bytes()).collect();
            image::codecs::png::PngEncoder::new(&mut bytes)
                .write_image(&raw, self.width as u32, self.height as u32, image::ExtendedColorType::L16)
                .map_err(|e| Error::Image { path: png.clone(), source: e })?;
            write_atomic(&png, &bytes)?;
            DepthMap::new(self.width, self.height, f.depth)
                .0
                .write(&gt_dir.join("depth").join(format!("{}.png.bin", f.stem)))?;
            Ok(())
        })
    }
}
