use std::path::PathBuf;

/// Errors of the network crate; each names the file or sample it is about.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error(transparent)]
    Core(#[from] planeforge_core::Error),
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {msg}")]
    Format { path: PathBuf, msg: String },
    #[error("{path}: {source}")]
    Image {
        path: PathBuf,
        #[source]
        source: image::ImageError,
    },
    /// Problems with one or more samples of an export, found before training starts.
    #[error("{root}: {} bad sample(s):\n{}", problems.len(), problems.join("\n"))]
    Export { root: PathBuf, problems: Vec<String> },
    #[error("{path}: checkpoint: {msg}")]
    Checkpoint { path: PathBuf, msg: String },
    #[error("{0}")]
    Invalid(String),
}

pub type Result<T, E = Error> = std::result::Result<T, E>;

impl Error {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Error {
        Error::Io { path: path.into(), source }
    }
    pub fn format(path: impl Into<PathBuf>, msg: impl Into<String>) -> Error {
        Error::Format { path: path.into(), msg: msg.into() }
    }
    pub fn image(path: impl Into<PathBuf>, source: image::ImageError) -> Error {
        Error::Image { path: path.into(), source }
    }
}
