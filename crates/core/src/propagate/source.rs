//! Where propagation gets its frames: poses and per-frame maps, already metric. Maps are loaded
//! one frame at a time so memory stays bounded by the number of frames in flight.
use crate::error::Result;
use crate::scale::Metric;
use crate::scene::Scene;
use image::RgbImage;
use nalgebra::Vector3;
use planeforge_colmap::{Camera, DepthMap, MapKind, NormalMap, Pose};

/// What propagation knows about a frame without loading its maps.
#[derive(Clone, Debug)]
pub struct FrameInfo {
    /// Name as in the model, e.g. `000012.png`.
    pub name: String,
    /// Output stem, e.g. `000012`.
    pub stem: String,
    /// Size of the image the labels are drawn on.
    pub image_width: u32,
    pub image_height: u32,
    /// Metric `cam_from_world`.
    pub cam_from_world: Pose,
}

/// One frame's maps, in metres. Pixel (c, r) of a map is the ray through the centre
/// (c + 0.5, r + 0.5) of `camera` (the image camera scaled to the map size).
#[derive(Clone, Debug)]
pub struct FrameMaps {
    pub camera: Camera,
    /// z-depth in metres; ≤ 0 (or not finite) = no depth.
    pub depth: DepthMap,
    /// Unit camera-frame normals facing the camera, when the workspace has them.
    pub normals: Option<NormalMap>,
    /// The other depth kind (photometric when `depth` is geometric), metres, when asked for and present.
    pub second_depth: Option<DepthMap>,
}

impl FrameMaps {
    pub fn width(&self) -> usize {
        self.depth.width()
    }
    pub fn height(&self) -> usize {
        self.depth.height()
    }
}

/// A point of the sparse model observed in a frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SparseObservation {
    /// Where the frame observes it: image pixel coordinates (continuous, pixel (c, r) covers
    /// [c, c+1) × [r, r+1)) of the frame's image, not of its maps.
    pub pixel: [f64; 2],
    /// The point in the frame's camera, metres.
    pub point_cam: Vector3<f64>,
    /// How many images observe it.
    pub track: usize,
}

pub trait FrameSource: Sync {
    /// Every frame of the sequence, in order.
    fn frames(&self) -> &[FrameInfo];
    /// Loads one frame's maps; `Ok(None)` when the frame has no depth map. `second_depth` asks for
    /// the other depth kind as well (the classic method compares them).
    fn load(&self, index: usize, second_depth: bool) -> Result<Option<FrameMaps>>;
    /// The sparse model's points observed in a frame (none when the source has no sparse model).
    fn sparse(&self, _index: usize) -> Vec<SparseObservation> {
        Vec::new()
    }
    /// The frame's image, `Ok(None)` when the source has none.
    fn image(&self, _index: usize) -> Result<Option<RgbImage>> {
        Ok(None)
    }
}

/// Frames of a [`Scene`], made metric by a [`Metric`].
pub struct SceneSource<'a> {
    scene: &'a Scene,
    metric: Metric,
    frames: Vec<FrameInfo>,
}

impl<'a> SceneSource<'a> {
    pub fn new(scene: &'a Scene, metric: Metric) -> SceneSource<'a> {
        let frames = scene
            .frames
            .iter()
            .map(|f| FrameInfo {
                name: f.name.clone(),
                stem: f.stem.clone(),
                image_width: f.camera.width as u32,
                image_height: f.camera.height as u32,
                cam_from_world: metric.pose(&f.cam_from_world),
            })
            .collect();
        SceneSource { scene, metric, frames }
    }

    pub fn metric(&self) -> &Metric {
        &self.metric
    }
}

impl FrameSource for SceneSource<'_> {
    fn frames(&self) -> &[FrameInfo] {
        &self.frames
    }

    fn load(&self, index: usize, second_depth: bool) -> Result<Option<FrameMaps>> {
        let Some(mut depth) = self.scene.depth(index)? else {
            return Ok(None);
        };
        let (w, h) = (depth.width(), depth.height());
        scale_depth(&mut depth, self.metric.metres_per_unit);
        let normals = self.scene.normals(index)?.filter(|n| n.width() == w && n.height() == h);
        let second = if second_depth {
            let other = match self.scene.depth_kind {
                MapKind::Geometric => MapKind::Photometric,
                MapKind::Photometric => MapKind::Geometric,
            };
            self.scene.depth_of_kind(index, other)?.filter(|d| d.width() == w && d.height() == h).map(|mut d| {
                scale_depth(&mut d, self.metric.metres_per_unit);
                d
            })
        } else {
            None
        };
        let camera = self.scene.camera_for_map(index, w, h);
        Ok(Some(FrameMaps { camera, depth, normals, second_depth: second }))
    }

    fn sparse(&self, index: usize) -> Vec<SparseObservation> {
        let Some(frame) = self.scene.frames.get(index) else { return Vec::new() };
        let Some(image) = self.scene.model.images.get(&frame.image_id) else { return Vec::new() };
        // Metric camera coordinates are the model's camera coordinates times the scale, whatever
        // the alignment of the world frame.
        let s = self.metric.metres_per_unit;
        image
            .points2d
            .iter()
            .filter_map(|p| {
                let point = self.scene.model.points3d.get(&p.point3d_id?)?;
                let x = (frame.cam_from_world.rotation * point.xyz + frame.cam_from_world.translation) * s;
                (x.iter().all(|v| v.is_finite()) && p.xy.iter().all(|v| v.is_finite())).then(|| SparseObservation {
                    pixel: [p.xy.x, p.xy.y],
                    point_cam: x,
                    track: point.track.len(),
                })
            })
            .collect()
    }

    fn image(&self, index: usize) -> Result<Option<RgbImage>> {
        let path = self.scene.image_path(index)?;
        if !path.is_file() {
            return Ok(None);
        }
        let img = image::open(&path).map_err(|e| crate::error::Error::format(&path, e.to_string()))?;
        Ok(Some(img.to_rgb8()))
    }
}

/// Loads a frame's maps through `source`, estimating normals from the depth when the workspace has
/// none and `estimate_normals` is set.
pub fn load_frame(
    source: &dyn FrameSource,
    index: usize,
    second_depth: bool,
    estimate_normals: bool,
) -> Result<Option<FrameMaps>> {
    let Some(mut maps) = source.load(index, second_depth)? else { return Ok(None) };
    if maps.normals.is_none() && estimate_normals {
        maps.normals = Some(crate::fit::normals_from_depth(&maps.depth, &maps.camera));
    }
    Ok(Some(maps))
}

/// Model units → metres, in place; invalid values become 0.
pub fn scale_depth(depth: &mut DepthMap, metres_per_unit: f64) {
    let s = metres_per_unit as f32;
    for z in depth.0.data.iter_mut() {
        *z = if z.is_finite() && *z > 0.0 { *z * s } else { 0.0 };
    }
}
