use std::path::PathBuf;

/// Everything that can go wrong reading or using COLMAP data. Each variant names the file and
/// the position (line or byte offset) so a user can open the file at the fault.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}:{line}: {msg}")]
    Text { path: PathBuf, line: usize, msg: String },
    #[error("{path}: at byte {offset}: {msg}")]
    Binary { path: PathBuf, offset: u64, msg: String },
    #[error("camera model {0} is not supported for projection")]
    UnsupportedModel(String),
    #[error("{0}")]
    Invalid(String),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;
