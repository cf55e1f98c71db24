//! Results of propagation flow into a `Sink` (the `out/` writer, the UI cache, the evaluator)
//! instead of being written where they are computed.
use crate::records::FramePlanes;
use image::GrayImage;

/// One frame's propagated answer.
#[derive(Clone, Debug)]
pub struct FrameResult {
    /// Index in the scene's sequence order.
    pub frame_index: usize,
    /// File stem of the image (`000012` for `000012.png`), used for output names.
    pub stem: String,
    /// 0 = non-planar, k = `planes.labels[i]` with `label == k`.
    pub labels: GrayImage,
    pub planes: FramePlanes,
}

pub trait Sink: Sync {
    fn accept(&self, result: &FrameResult) -> crate::Result<()>;
}
