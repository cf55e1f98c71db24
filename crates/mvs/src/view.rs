//! Cameras at a map's scale and the relative geometry of a source view.
use crate::image::Sampler;
use nalgebra::{Matrix3, Vector3};
use planeforge_colmap::Pose;

/// Pinhole intrinsics (pixels, sparse-model convention: the principal point is measured from the
/// image's upper-left corner).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
}

impl Intrinsics {
    /// The same camera for an image scaled from `from` to `to` pixels (as COLMAP scales it).
    pub fn scaled(&self, from: (usize, usize), to: (usize, usize)) -> Intrinsics {
        let sx = to.0 as f32 / from.0 as f32;
        let sy = to.1 as f32 / from.1 as f32;
        Intrinsics { fx: self.fx * sx, fy: self.fy * sy, cx: self.cx * sx, cy: self.cy * sy }
    }
    /// Ray through pixel (col, row)'s centre, scaled to z = 1.
    #[inline]
    pub fn ray(&self, col: usize, row: usize) -> [f32; 3] {
        [(col as f32 + 0.5 - self.cx) / self.fx, (row as f32 + 0.5 - self.cy) / self.fy, 1.0]
    }
    /// Pixel coordinates of a camera-frame point (None behind the camera).
    #[inline]
    pub fn project(&self, x: [f32; 3]) -> Option<[f32; 2]> {
        (x[2] > 1e-6).then(|| [self.fx * x[0] / x[2] + self.cx, self.fy * x[1] / x[2] + self.cy])
    }
}

/// A source view as seen from the reference camera: X_src = R·X_ref + t.
pub struct SourceView<'a> {
    pub r: [[f32; 3]; 3],
    pub t: [f32; 3],
    /// X_ref = R_inv·X_src + t_inv.
    pub r_inv: [[f32; 3]; 3],
    pub t_inv: [f32; 3],
    /// The source camera's centre in the reference frame.
    pub center: [f32; 3],
    pub k: Intrinsics,
    pub image: &'a Sampler,
    /// Geometric pass: the source's depth map at the image's size (≤ 0 = none).
    pub depth: Option<&'a [f32]>,
}

fn m3(m: &Matrix3<f64>) -> [[f32; 3]; 3] {
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| m[(i, j)] as f32))
}
fn v3(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

impl<'a> SourceView<'a> {
    pub fn new(
        ref_pose: &Pose,
        src_pose: &Pose,
        k: Intrinsics,
        image: &'a Sampler,
        depth: Option<&'a [f32]>,
    ) -> SourceView<'a> {
        let rel = src_pose.compose(&ref_pose.inverse());
        let r = rel.rotation_matrix();
        let t = rel.translation;
        let r_inv = r.transpose();
        let t_inv = -(r_inv * t);
        SourceView { r: m3(&r), t: v3(&t), r_inv: m3(&r_inv), t_inv: v3(&t_inv), center: v3(&t_inv), k, image, depth }
    }
}
