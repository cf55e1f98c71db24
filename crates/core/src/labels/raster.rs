//! Polygon rasterisation with the pixel-centre rule: pixel (c, r) is inside when its centre
//! (c + 0.5, r + 0.5) is inside the polygon (even-odd), so shared edges never double-count.
use super::labelme::LabelFile;

/// A binary mask at some map resolution, row-major.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mask {
    pub width: usize,
    pub height: usize,
    pub data: Vec<bool>,
}

impl Mask {
    pub fn new(width: usize, height: usize) -> Mask {
        Mask { width, height, data: vec![false; width * height] }
    }
    #[inline]
    pub fn get(&self, row: usize, col: usize) -> bool {
        self.data[row * self.width + col]
    }
    #[inline]
    pub fn set(&mut self, row: usize, col: usize, v: bool) {
        self.data[row * self.width + col] = v;
    }
    pub fn count(&self) -> usize {
        self.data.iter().filter(|&&b| b).count()
    }
}

/// One labelled plane of a key frame: its polygons (union) minus its holes.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelledPlane {
    pub plane_id: u32,
    pub class: String,
    /// Polygons in image pixel coordinates (image of the label file's size).
    pub regions: Vec<Vec<[f64; 2]>>,
    pub holes: Vec<Vec<[f64; 2]>>,
}

/// Groups a label file's polygon shapes by plane id (shapes without an id get fresh ids
/// above the largest one used).
pub fn labelled_planes(file: &LabelFile) -> Vec<LabelledPlane> {
    todo!("{}", file.shapes.len())
}

/// Rasterises a plane's regions minus holes into a `width`×`height` mask. Polygon coordinates are
/// in the label file's image size (`image_width`×`image_height`) and are scaled to the mask.
pub fn rasterise(plane: &LabelledPlane, image_width: u32, image_height: u32, width: usize, height: usize) -> Mask {
    todo!("{}{image_width}{image_height}{width}{height}", plane.plane_id)
}
