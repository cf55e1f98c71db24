//! One module per subcommand, each with its `Args` and `run`.
pub mod demo;
pub mod init;
pub mod inspect;
pub mod sfm;
pub mod synth;
