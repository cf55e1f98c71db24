//! Many sequences at once. A manifest (`batch.toml`, [`manifest`]) lists the sequences and the
//! stages to run; each sequence is one task, run as a child process of the same `planeforge`
//! program ([`task`]) whose stages are the ordinary subcommands (`sfm`, `mvs`, `init`,
//! `propagate`, `preview`), each in its own process with its output in the task's log. Tasks run
//! on this machine N at a time ([`pool`]) or as a Slurm job array ([`slurm`]); a merge step
//! ([`merge`]) then exports every finished sequence at once. Each task leaves a record of its
//! stages and of the fingerprints of what they read and wrote ([`state`], [`fingerprint`]), so
//! a re-run redoes only what failed or changed and [`status`] answers from files.
pub mod error;
pub mod fingerprint;
pub mod layout;
pub mod manifest;
pub mod merge;
pub mod pool;
pub mod process;
pub mod slurm;
pub mod stages;
pub mod state;
pub mod status;
pub mod task;

pub use error::{Error, Result};
pub use manifest::{Check, Manifest, Stage};
