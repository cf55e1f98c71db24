//! LabelMe JSON with planeforge's extra keys (spec/labelme.md §1.1). Unknown keys are kept and
//! written back so a file survives an edit in LabelMe.
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Shape {
    /// Semantic class (road, facade, …).
    pub label: String,
    pub points: Vec<[f64; 2]>,
    /// = plane_id.
    #[serde(default)]
    pub group_id: Option<i64>,
    #[serde(default)]
    pub description: Option<String>,
    #[serde(default = "polygon")]
    pub shape_type: String,
    #[serde(default)]
    pub flags: Map<String, Value>,
    #[serde(default)]
    pub mask: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plane_id: Option<u32>,
    /// [nx, ny, nz, d], n·X + d = 0, metres.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plane: Option<[f64; 4]>,
    /// "world" | "camera".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plane_frame: Option<String>,
    /// "region" (default) | "hole".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub role: Option<String>,
    /// "key" | "propagated" | "corrected".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

fn polygon() -> String {
    "polygon".to_string()
}

impl Shape {
    pub fn is_hole(&self) -> bool {
        self.role.as_deref() == Some("hole")
    }
    /// plane_id, falling back to group_id.
    pub fn plane(&self) -> Option<u32> {
        self.plane_id.or_else(|| self.group_id.and_then(|g| u32::try_from(g).ok()))
    }

    /// A polygon of plane `plane_id` with class `label` (group_id = plane_id, so LabelMe keeps the
    /// plane's polygons one instance), e.g. from `detect::mask_to_polygons`.
    pub fn region(label: &str, plane_id: u32, points: Vec<[f64; 2]>) -> Shape {
        Shape {
            label: label.to_string(),
            points,
            group_id: Some(plane_id as i64),
            description: Some(String::new()),
            shape_type: polygon(),
            flags: Map::new(),
            mask: None,
            plane_id: Some(plane_id),
            plane: None,
            plane_frame: None,
            role: Some("region".to_string()),
            source: None,
            extra: Map::new(),
        }
    }

    /// A hole cut from plane `plane_id`'s regions.
    pub fn hole(label: &str, plane_id: u32, points: Vec<[f64; 2]>) -> Shape {
        Shape { role: Some("hole".to_string()), ..Shape::region(label, plane_id, points) }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LabelFile {
    pub version: String,
    #[serde(default)]
    pub flags: Map<String, Value>,
    pub shapes: Vec<Shape>,
    #[serde(rename = "imagePath")]
    pub image_path: String,
    #[serde(rename = "imageData", default)]
    pub image_data: Option<String>,
    #[serde(rename = "imageHeight")]
    pub image_height: u32,
    #[serde(rename = "imageWidth")]
    pub image_width: u32,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

impl LabelFile {
    pub fn new(image_path: &str, width: u32, height: u32) -> LabelFile {
        LabelFile {
            version: "5.5.0".to_string(),
            flags: Map::new(),
            shapes: Vec::new(),
            image_path: image_path.to_string(),
            image_data: None,
            image_height: height,
            image_width: width,
            extra: Map::new(),
        }
    }

    pub fn read(path: &std::path::Path) -> crate::Result<LabelFile> {
        crate::atomic::read_json(path)
    }

    pub fn write(&self, path: &std::path::Path) -> crate::Result<()> {
        crate::atomic::write_json(path, self)
    }
}
