//! Propagating key-frame planes to every frame of a sequence.
//!
//! The flow is: key-frame labels → [`plane_map::build`] (fit each labelled region, lift it onto its
//! world plane, merge planes seen in several key frames) → optional refinement of the plane
//! parameters over every frame that sees them → one pass over the target frames, each answered by
//! the chosen [`Method`] and handed to a [`Sink`](crate::sink::Sink).
//!
//! Two methods:
//! - [`Method::Claim`] (default): every target pixel is back-projected with the target's own depth
//!   and claimed by the world plane it lies on (depth-scaled residual along the ray + normal
//!   agreement) inside that plane's extent (the key-frame polygons lifted onto the plane and
//!   projected into the target); conflicts go to the smaller residual, depth holes inside an extent
//!   are filled by the nearest plane (judged by the image inside occluders, see `holes`), and
//!   regions grow from the extent over connected pixels that lie on the plane (what a key frame
//!   could not see, e.g. behind a tree or past the image border), and into holes of the depth
//!   across small colour steps;
//!   the band of background pixels to which MVS gave an occluder's depth goes back to the plane
//!   behind it. Holes of a key-frame polygon whose depth lies on or behind the plane (a window in
//!   a facade) are openings, cut out of the plane's whole extent.
//! - [`Method::Classic`]: the dissertation's steps (relative pose, move the region's points,
//!   RANSAC refit on the target, remove far pixels, remove geometric/photometric disagreement,
//!   morphological closing).
//!
//! Everything inside this module is metric: a [`source::FrameSource`] hands out poses and depth in
//! metres (see [`crate::scale`]).
use crate::settings::InvalidKey;
use serde::{Deserialize, Serialize};

/// Largest accepted `fatten_px`: a wider band is no longer a depth-map artefact.
pub const MAX_FATTEN_PX: usize = 64;

pub mod claim;
pub mod classic;
pub mod evidence;
pub mod extent;
mod holes;
pub mod key_answer;
pub mod keys;
mod lanes;
pub mod moments;
pub mod pieces;
pub mod plane_map;
pub mod quality;
pub mod rays;
pub mod refit;
pub mod run;
pub mod source;
mod through;

pub use keys::{load_key_labels, KeyFrameLabels};
pub use run::{propagate, FrameMessage, Report};
pub use source::{FrameInfo, FrameMaps, FrameSource, SceneSource};

/// How target frames are answered.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Pixels claimed by the world plane they lie on, inside the plane's extent (default).
    #[default]
    Claim,
    /// The dissertation's per-key-frame refit and clean-up.
    Classic,
}

impl Method {
    pub fn as_str(self) -> &'static str {
        match self {
            Method::Claim => "claim",
            Method::Classic => "classic",
        }
    }
}

impl std::str::FromStr for Method {
    type Err = String;
    fn from_str(s: &str) -> Result<Method, String> {
        match s {
            "claim" => Ok(Method::Claim),
            "classic" => Ok(Method::Classic),
            other => Err(format!("unknown propagation method {other:?} (expected claim or classic)")),
        }
    }
}

/// Propagation settings (`[propagate]` in planeforge.toml). Depth tolerances are
/// `rel · depth + abs`, so they grow with distance as depth noise does.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PropagateSettings {
    /// "claim" (default) or "classic".
    pub method: Method,
    /// Frames after each key frame that take its planes. Default 5.
    pub ahead: usize,
    /// Frames before each key frame that take its planes. Default 4.
    pub behind: usize,
    /// A pixel lies on a plane when |map depth − plane depth| ≤ depth_rel · depth + depth_abs_m.
    /// Default 0.03.
    pub depth_rel: f64,
    /// Absolute part of that tolerance, metres. Default 0.05.
    pub depth_abs_m: f64,
    /// Largest angle between a pixel's map normal and the plane normal, degrees. Default 30.
    pub normal_max_deg: f64,
    /// Noise of a map normal, degrees: how much the normals weigh against the depths when a plane
    /// is fitted to its inliers (depth noise is taken as a third of the depth tolerance). Default 10.
    pub normal_sigma_deg: f64,
    /// Estimate normals from depth when a workspace has no normal maps, and test them. Default
    /// false: normals estimated from sparse depth (LiDAR splats, MVS holes) are too noisy to judge
    /// single pixels by (on PandaSet they cost a quarter of the facade), so without normal maps
    /// pixels are judged by depth alone.
    pub normals_from_depth: bool,
    /// A key-frame region is taken as one plane only when at least this fraction of its pixels
    /// with depth lie on its plane (depth within the tolerance, normal within normal_max_deg).
    /// Default 0.5.
    pub min_inlier_ratio: f64,
    /// ... and when those pixels are at least this fraction of all its labelled pixels (a region
    /// seen almost without depth, e.g. far road at grazing angles, is not fitted). Default 0.08.
    pub min_support: f64,
    /// Key frames labelling the same plane id whose fits differ from the best-supported one by more
    /// than this (degrees, or by more than the depth tolerance in offset) do not set the plane's
    /// parameters. Default 5.
    pub consensus_max_deg: f64,
    /// Fill pixels without depth inside a plane's extent with the nearest plane. Default true.
    pub fill_holes: bool,
    /// Give a plane the pixels whose depth lies behind it inside its extent where its own pixels
    /// enclose them (glass, openings the labels did not cut; see `through`). Default true.
    pub see_through: bool,
    /// Pixels without depth are judged by the image: a filled hole inside an occluder keeps only
    /// what the plane reaches across colour steps up to this (largest 8-bit channel difference
    /// between neighbours), and planes grow into holes outside their extent across such steps.
    /// 0 = depth alone (no image). Default 12.
    pub fill_colour_max: f64,
    /// Growth into holes stops this many pixels from the nearest pixel with depth. Default 16.
    pub fill_run_px: usize,
    /// Grow planes from their extent over connected pixels that lie on them. Default true.
    pub grow: bool,
    /// How far (metres, in the plane) growth may leave the bounding box of the plane's extent.
    /// Default 10.
    pub grow_m: f64,
    /// Refine plane parameters over every target frame that sees them before the final pass.
    /// Default true.
    pub refine: bool,
    /// Pixel stride of the refinement pass (every n-th row and column). Default 4.
    pub refine_stride: usize,
    /// Two planes of different key frames are one plane when their normals differ by at most this
    /// (degrees), their offsets agree within the depth tolerance and their extents overlap.
    /// Default 3.
    pub merge_max_deg: f64,
    /// Smallest overlap (fraction of the smaller extent, in a key frame) for that merge. Default 0.1.
    pub merge_min_overlap: f64,
    /// Near clipping distance for projecting extents, metres. Default 0.1.
    pub near_m: f64,
    /// A key-frame fit further than this (degrees) from what its class implies — vertical for
    /// facades, walls, kerbs, doors and windows; parallel to the road for sidewalks and roads — does
    /// not set the plane's parameters (it fitted something else's depth); the plane then comes from
    /// other key frames, the sparse points or the class itself. 0 = off. Default 20.
    pub class_prior_max_deg: f64,
    /// Review a frame when its mean |plane depth − map depth| exceeds
    /// review_residual_m + review_rel · (mean depth of its planar pixels). Default 0.1 m.
    pub review_residual_m: f64,
    /// Depth-proportional part of the review threshold. Default 0.01.
    pub review_rel: f64,
    /// Review a frame when a plane of its key frames covers less than this of its predicted
    /// visible area (claim only). Default 0.8: on the synthetic streets it flags 86 % and 94 % of
    /// the frames with a plane below 0.9 DICE, at precision 0.83 and 0.88 (0.5 flagged 70 %).
    pub review_min_coverage: f64,
    /// How far (pixels of the map) the depth maps bleed a foreground depth over the background at
    /// a depth edge (PatchMatch windows straddling the edge take the nearer surface). Such a band
    /// in front of a claimed plane, next to solid ground of that plane, is given to the plane.
    /// 0 = off. Default 2.
    pub fatten_px: usize,
    /// Classic: radius (pixels) of the morphological closing of each plane's mask. Default 3.
    pub close_radius: u8,
    /// Classic: remove pixels whose geometric and photometric depths differ by more than this
    /// fraction of the depth. Default 0.05.
    pub photometric_rel: f64,
}

impl Default for PropagateSettings {
    fn default() -> Self {
        PropagateSettings {
            method: Method::Claim,
            ahead: 5,
            behind: 4,
            depth_rel: 0.03,
            depth_abs_m: 0.05,
            normal_max_deg: 30.0,
            normal_sigma_deg: 10.0,
            normals_from_depth: false,
            min_inlier_ratio: 0.5,
            min_support: 0.08,
            consensus_max_deg: 5.0,
            fill_holes: true,
            see_through: true,
            fill_colour_max: 12.0,
            fill_run_px: 16,
            grow: true,
            grow_m: 10.0,
            refine: true,
            refine_stride: 4,
            merge_max_deg: 3.0,
            merge_min_overlap: 0.1,
            near_m: 0.1,
            class_prior_max_deg: 20.0,
            review_residual_m: 0.1,
            review_rel: 0.01,
            review_min_coverage: 0.8,
            fatten_px: 2,
            close_radius: 3,
            photometric_rel: 0.05,
        }
    }
}

impl PropagateSettings {
    /// The depth tolerance at depth `z` (metres).
    #[inline]
    pub fn tolerance(&self, z: f64) -> f64 {
        self.depth_rel * z + self.depth_abs_m
    }

    /// Weight (1/variance) of a point at depth `z` in a plane fit: depth noise is taken as a third
    /// of the tolerance.
    #[inline]
    pub fn point_weight(&self, z: f64) -> f64 {
        let sigma = self.tolerance(z) / 3.0;
        1.0 / (sigma * sigma)
    }

    /// Weight (1/variance, rad⁻²) of a map normal in a plane fit.
    #[inline]
    pub fn normal_weight(&self) -> f64 {
        let s = self.normal_sigma_deg.to_radians();
        1.0 / (s * s)
    }

    /// Rejects values that would make propagation meaningless (NaN, negative, out of range),
    /// naming the key.
    pub fn validate(&self) -> Result<(), InvalidKey> {
        let bad = |key: &'static str, msg: String| Err(InvalidKey::new("propagate", key, msg));
        let finite_non_negative = [
            ("depth_rel", self.depth_rel),
            ("depth_abs_m", self.depth_abs_m),
            ("grow_m", self.grow_m),
            ("merge_max_deg", self.merge_max_deg),
            ("consensus_max_deg", self.consensus_max_deg),
            ("review_residual_m", self.review_residual_m),
            ("review_rel", self.review_rel),
            ("photometric_rel", self.photometric_rel),
        ];
        for (key, v) in finite_non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return bad(key, format!("must be a finite number >= 0, found {v}"));
            }
        }
        if self.depth_rel + self.depth_abs_m <= 0.0 {
            return bad("depth_abs_m", "depth_rel and depth_abs_m are both 0: no pixel lies on a plane".into());
        }
        for (key, v) in [("normal_max_deg", self.normal_max_deg), ("normal_sigma_deg", self.normal_sigma_deg)] {
            if !(v > 0.0 && v <= 180.0) {
                return bad(key, format!("must be an angle within (0, 180] degrees, found {v}"));
            }
        }
        if !(self.near_m.is_finite() && self.near_m > 0.0) {
            return bad("near_m", format!("must be a positive number of metres, found {}", self.near_m));
        }
        let fractions = [
            ("min_inlier_ratio", self.min_inlier_ratio),
            ("min_support", self.min_support),
            ("merge_min_overlap", self.merge_min_overlap),
            ("review_min_coverage", self.review_min_coverage),
        ];
        for (key, v) in fractions {
            if !(0.0..=1.0).contains(&v) {
                return bad(key, format!("must be a fraction within [0, 1], found {v}"));
            }
        }
        if !(self.fill_colour_max >= 0.0 && self.fill_colour_max <= 255.0) {
            return bad(
                "fill_colour_max",
                format!("must be an 8-bit colour step within [0, 255], found {}", self.fill_colour_max),
            );
        }
        if !(self.class_prior_max_deg >= 0.0 && self.class_prior_max_deg <= 90.0) {
            return bad(
                "class_prior_max_deg",
                format!("must be an angle within [0, 90] degrees, found {}", self.class_prior_max_deg),
            );
        }
        if self.refine_stride == 0 {
            return bad("refine_stride", "must be at least 1".into());
        }
        if self.fatten_px > MAX_FATTEN_PX {
            return bad("fatten_px", format!("must be at most {MAX_FATTEN_PX} pixels, found {}", self.fatten_px));
        }
        Ok(())
    }
}
