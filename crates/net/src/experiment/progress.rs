//! What an experiment tells its caller while it runs (the CLI draws bars from it).

/// Progress of a long experiment. Every method has a silent default.
pub trait Progress: Sync {
    /// A named stage begins.
    fn stage(&self, _name: &str) {}
    /// A stage finished after `seconds`.
    fn stage_done(&self, _name: &str, _seconds: f64) {}
    /// A counted part of the current stage begins (`total` steps).
    fn start(&self, _what: &str, _total: u64) {}
    /// `done` of the counted part's steps are finished.
    fn advance(&self, _done: u64, _message: &str) {}
    /// The counted part is over.
    fn finish(&self) {}
    /// A line for the user (a stage reused, a count).
    fn note(&self, _message: &str) {}
}

/// Reports nothing.
pub struct Quiet;

impl Progress for Quiet {}
