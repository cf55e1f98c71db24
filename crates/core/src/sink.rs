//! Results of propagation flow into a `Sink` (the `out/` writer, the UI cache, the evaluator)
//! instead of being written where they are computed. A run hands every frame's answer to
//! [`Sink::accept`] and then, once, what became of every frame it was asked for to
//! [`Sink::finish`]; a sink that keeps results (the `out/` writer) commits them there.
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

/// What became of one frame a run was asked for.
#[derive(Clone, Debug, PartialEq)]
pub enum FrameOutcome {
    /// Its answer was accepted by the sink.
    Written,
    /// No key frame reaches it with the run's `ahead`/`behind`.
    OutOfReach,
    /// Its input could not be used (no depth map, a bad map): the reason. The rest of the run goes on.
    Skipped(String),
    /// Its answer could not be stored (the sink's error), or the run stopped before it after
    /// another frame's write failed.
    NotWritten(String),
}

/// Every frame a run was asked for, in frame order, with its outcome.
#[derive(Clone, Debug, Default)]
pub struct RunOutcome {
    /// (frame index, stem, outcome).
    pub frames: Vec<(usize, String, FrameOutcome)>,
    /// The run was asked for some frames only (`--frames`, the UI's window): frames outside it
    /// keep what an earlier run wrote.
    pub partial: bool,
}

impl RunOutcome {
    pub fn count(&self, pred: impl Fn(&FrameOutcome) -> bool) -> usize {
        self.frames.iter().filter(|f| pred(&f.2)).count()
    }
    /// Frames whose answer was not stored, with the cause.
    pub fn not_written(&self) -> Vec<(&str, &str)> {
        self.frames
            .iter()
            .filter_map(|(_, stem, o)| match o {
                FrameOutcome::NotWritten(why) => Some((stem.as_str(), why.as_str())),
                _ => None,
            })
            .collect()
    }
}

pub trait Sink: Sync {
    /// Takes one frame's answer. An error stops the run: frames not yet started are not computed.
    fn accept(&self, result: &FrameResult) -> crate::Result<()>;
    /// Called once after the last frame. A sink that stores results commits them here when every
    /// frame it was handed was stored, and leaves what it held before otherwise.
    fn finish(&self, _outcome: &RunOutcome) -> crate::Result<()> {
        Ok(())
    }
}
