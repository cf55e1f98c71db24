//! On-disk records shared by several stages. Writers and readers of these files use these types
//! only, so the formats have one definition.
//!
//! - `PROJECT/out/planes/<stem>.json`  → [`FramePlanes`]  (with `out/segmentation/<stem>.png`, u8,
//!   0 = non-planar, value k = `labels[k-1]`… identified by `FramePlanes::labels[i].label`)
//! - `S/gt/planes.json`                 → [`GtPlanes`]     (with `gt/segmentation/<stem>.png`, u16,
//!   value = global plane id + 1, 0 = non-planar)
//! - `S/gt/scale.json`                  → [`ScaleRecord`]
//!
//! All plane parameters are `[nx, ny, nz]` unit normal and offset `d` with n·X + d = 0, metres.
use serde::{Deserialize, Serialize};

/// One label value of a frame's segmentation PNG.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LabelRecord {
    /// Pixel value in `segmentation/<stem>.png` (1..=255).
    pub label: u32,
    /// Global plane id, stable across the sequence.
    pub plane_id: u32,
    #[serde(default)]
    pub class: Option<String>,
    /// World-frame plane, metres.
    pub n_world: [f64; 3],
    pub d_world: f64,
    /// The same plane in this frame's camera (x right, y down, z forward), metres.
    pub n_cam: [f64; 3],
    pub d_cam: f64,
    pub pixels: u64,
    /// Fraction of the label's pixels with valid depth within the inlier threshold.
    #[serde(default)]
    pub inlier_ratio: f64,
    /// RMS point-to-plane distance of those pixels, metres.
    #[serde(default)]
    pub rms_m: f64,
}

/// What a key frame's answer changed in its own labels, in pixels, by reason.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct KeyChanges {
    /// Removed: farther than the depth limit.
    pub beyond_depth_limit: u64,
    /// Removed: the depth map sees something in front of the plane there (not cut out).
    pub in_front_of_plane: u64,
    /// Covered by two planes' polygons; given to the one whose depth it matches better.
    pub overlap: u64,
}

/// Per-frame quality record written by propagation.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Quality {
    /// Index of the key frame this frame's labels came from (itself for a key frame).
    #[serde(default)]
    pub source_key_frames: Vec<String>,
    /// Signed frame distance to the nearest key frame used.
    #[serde(default)]
    pub key_distance: i64,
    /// Fraction of the image covered by planes.
    #[serde(default)]
    pub planar_fraction: f64,
    /// Mean |plane depth − map depth| over labelled pixels with depth, metres.
    #[serde(default)]
    pub mean_abs_residual_m: f64,
    /// Fraction of labelled pixels whose map depth agrees with the plane within tolerance.
    #[serde(default)]
    pub depth_consistent_fraction: f64,
    /// Per plane id: its pixels in this frame / its predicted visible area (1.0 = fully covered).
    #[serde(default)]
    pub coverage: std::collections::BTreeMap<u32, f64>,
    /// True when the frame should be looked at by a person.
    #[serde(default)]
    pub review: bool,
    #[serde(default)]
    pub review_reasons: Vec<String>,
    /// Fraction of the image claimed without depth of its own (holes in the depth map filled).
    #[serde(default)]
    pub filled_fraction: f64,
    /// Per plane id: its pixels claimed without depth of their own.
    #[serde(default)]
    pub filled: std::collections::BTreeMap<u32, u64>,
    /// Per plane id: of `filled`, the pixels without depth that the image decided (reached from the
    /// plane's own pixels across small colour steps).
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub filled_by_image: std::collections::BTreeMap<u32, u64>,
    /// Per plane id: pixels with depth behind the plane, inside its labelled extent and enclosed by
    /// its own pixels (glass, or an opening the labels did not cut), given to the plane.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub seen_through: std::collections::BTreeMap<u32, u64>,
    /// Per plane id: where its parameters came from — "depth", "sparse points", or a class prior
    /// ("class prior: vertical", "class prior: parallel to the road") — and from which key frames.
    #[serde(default)]
    pub fit_source: std::collections::BTreeMap<u32, String>,
    /// A key frame: what its answer changed in its own labels.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub key_changes: Option<KeyChanges>,
}

/// `out/planes/<stem>.json`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FramePlanes {
    /// Image name as in the COLMAP model, e.g. `000012.png`.
    pub image: String,
    pub width: u32,
    pub height: u32,
    /// `cam_from_world` in metres: [qw, qx, qy, qz, tx, ty, tz].
    #[serde(default)]
    pub cam_from_world: Option<[f64; 7]>,
    pub labels: Vec<LabelRecord>,
    #[serde(default)]
    pub quality: Quality,
}

/// One ground-truth plane of a synthetic street.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GtPlane {
    pub id: u32,
    /// road, sidewalk, kerb, facade, window, door, ramp, roof, …
    pub class: String,
    pub n: [f64; 3],
    pub d: f64,
}

/// `gt/planes.json`: world frame, metres.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GtPlanes {
    pub planes: Vec<GtPlane>,
}

/// `gt/scale.json`: metres per model unit of the COLMAP workspace.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScaleRecord {
    pub metres_per_unit: f64,
}
