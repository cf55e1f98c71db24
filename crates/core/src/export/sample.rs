//! One frame brought to an export size: image, metric depth, labels and planes, with the pinhole
//! intrinsics of the result. Every training format is written from this.
use super::project::{Propagated, PropagatedFrame};
use super::resize::{Fit, Intrinsics, Resample, Size};
use crate::error::Result;
use crate::records::{FramePlanes, LabelRecord};
use image::{GrayImage, RgbImage};
use nalgebra::Vector3;
use planeforge_colmap::Pose;

/// Where exported depth comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthSource {
    /// The COLMAP depth map (metric), holes stay 0.
    #[default]
    Map,
    /// The depth induced by the pixel's plane on planar pixels, the map elsewhere (PlaneAE's GT rule;
    /// fills holes inside planes).
    Planes,
}

impl std::str::FromStr for DepthSource {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "map" => Ok(DepthSource::Map),
            "planes" => Ok(DepthSource::Planes),
            _ => Err(format!("unknown depth source {s:?}: expected map or planes")),
        }
    }
}

/// What to resample.
#[derive(Clone, Copy, Debug)]
pub struct Want {
    pub image: bool,
    pub depth: Option<DepthSource>,
}

pub struct Sample {
    pub size: Size,
    pub k: Intrinsics,
    /// Metric `cam_from_world`.
    pub cam_from_world: Pose,
    pub image: Option<RgbImage>,
    /// Metres, row-major, 0 = no depth.
    pub depth: Option<Vec<f32>>,
    /// The propagated label values at the export size (0 = non-planar).
    pub labels: GrayImage,
    /// The frame's planes with pixel counts at the export size; labels that vanished are dropped.
    pub planes: FramePlanes,
    /// True when the frame had no depth map at all.
    pub no_depth_map: bool,
}

impl Sample {
    /// The label record of a label value.
    pub fn record(&self, label: u8) -> Option<&LabelRecord> {
        self.planes.labels.iter().find(|l| l.label == label as u32)
    }
}

pub fn sample_frame(p: &Propagated, f: &PropagatedFrame, size: Size, fit: Fit, want: Want) -> Result<Sample> {
    let cam = p.camera(f);
    let rs = Resample::new(cam, size, fit)?;
    let labels_full = p.labels(f)?;
    let labels = rs.nearest(labels_full.as_raw(), labels_full.width(), labels_full.height(), 0u8);
    let labels = GrayImage::from_raw(size.width, size.height, labels).expect("buffer sized to the export");
    let mut counts = [0u64; 256];
    for &v in labels.as_raw() {
        counts[v as usize] += 1;
    }
    let mut planes = f.planes.clone();
    planes.width = size.width;
    planes.height = size.height;
    planes.labels.retain(|l| counts[l.label as usize] > 0);
    for l in &mut planes.labels {
        l.pixels = counts[l.label as usize];
    }
    let image = if want.image { Some(rs.image(&p.image(f)?)) } else { None };
    let mut no_depth_map = false;
    let depth = match want.depth {
        None => None,
        Some(source) => {
            let mut d = match p.depth_metres(f)? {
                Some(map) => rs.nearest(&map.0.data, map.width() as u32, map.height() as u32, 0.0f32),
                None => {
                    no_depth_map = true;
                    vec![0.0; size.pixels()]
                }
            };
            if source == DepthSource::Planes {
                fill_plane_depth(&mut d, &labels, &planes, &rs.k, size);
            }
            Some(d)
        }
    };
    Ok(Sample { size, k: rs.k, cam_from_world: p.pose_metres(f), image, depth, labels, planes, no_depth_map })
}

/// Plane-induced z-depth on planar pixels (ray through the export pixel centre).
fn fill_plane_depth(d: &mut [f32], labels: &GrayImage, planes: &FramePlanes, k: &Intrinsics, size: Size) {
    let mut by_label: [Option<(Vector3<f64>, f64)>; 256] = [None; 256];
    for l in &planes.labels {
        by_label[l.label as usize] = Some((Vector3::from(l.n_cam), l.d_cam));
    }
    for r in 0..size.height as usize {
        for c in 0..size.width as usize {
            let v = labels.as_raw()[r * size.width as usize + c];
            if let Some((n, dc)) = by_label[v as usize] {
                let den = n.dot(&k.pixel_ray(c, r));
                let z = -dc / den;
                if den.abs() > 1e-12 && z.is_finite() && z > 0.0 {
                    d[r * size.width as usize + c] = z as f32;
                }
            }
        }
    }
}

/// Labels renumbered 1..=M in the order of their current values, with the records to match.
pub fn relabel_contiguous(labels: &GrayImage, planes: &FramePlanes) -> (GrayImage, FramePlanes) {
    let mut map = [0u8; 256];
    let mut out = planes.clone();
    out.labels.sort_by_key(|l| l.label);
    for (i, l) in out.labels.iter_mut().enumerate() {
        map[l.label as usize] = (i + 1) as u8;
        l.label = (i + 1) as u32;
    }
    let img = GrayImage::from_raw(
        labels.width(),
        labels.height(),
        labels.as_raw().iter().map(|&v| map[v as usize]).collect(),
    )
    .expect("same size");
    (img, out)
}
