//! One module per subcommand, each with its `Args` and `run`.
pub mod batch;
pub mod bench;
pub mod demo;
pub mod eval;
pub mod experiment;
pub mod export;
pub mod init;
pub mod inspect;
pub mod label;
pub mod mesh;
pub mod predict;
pub mod preview;
pub mod propagate;
pub mod sfm;
pub mod synth;
pub mod train;
pub mod view;
