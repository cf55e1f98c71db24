//! The batch crate's errors: each names the file, and for the manifest the line.
use std::fmt;
use std::path::PathBuf;

pub type Result<T> = std::result::Result<T, Error>;

/// One problem in the manifest, at a line (1-based; 0 when the file as a whole is meant).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Problem {
    pub line: usize,
    pub msg: String,
}

#[derive(Debug, thiserror::Error)]
pub enum Error {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// Everything wrong with a manifest, found before anything starts.
    #[error("{}", ManifestProblems { path, problems })]
    Manifest { path: PathBuf, problems: Vec<Problem> },
    /// A file of the batch folder (state, submission record) that does not parse.
    #[error("{}: {msg}", path.display())]
    Format { path: PathBuf, msg: String },
    /// An external program (sbatch, squeue, sacct) that could not be run or refused.
    #[error("{program}: {msg}")]
    Program { program: String, msg: String },
    #[error("{0}")]
    Invalid(String),
    #[error(transparent)]
    Core(#[from] planeforge_core::Error),
}

impl Error {
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Error {
        Error::Io { path: path.into(), source }
    }
}

struct ManifestProblems<'a> {
    path: &'a PathBuf,
    problems: &'a [Problem],
}

impl fmt::Display for ManifestProblems<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let at = |p: &Problem| if p.line > 0 { format!("line {}: ", p.line) } else { String::new() };
        match self.problems {
            [one] => write!(f, "{}: {}{}", self.path.display(), at(one), one.msg),
            many => {
                write!(f, "{}: {} problems; nothing was started", self.path.display(), many.len())?;
                for p in many {
                    write!(f, "\n  {}{}", at(p), p.msg)?;
                }
                Ok(())
            }
        }
    }
}
