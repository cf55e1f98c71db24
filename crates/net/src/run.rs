//! A run folder: what a training run writes and `predict` reads.
//!
//! ```text
//! RUN/run.json        RunInfo: network width, input size, loss settings, step reached
//! RUN/model.bpk       weights (burnpack), the latest checkpoint
//! RUN/optimizer.bpk   Adam state of the same step (resume)
//! RUN/metrics.csv     step,loss,depth,planar,samples_per_s,seconds
//! ```
//! All three files of a checkpoint are written atomically (temp + fsync + rename), run.json
//! last, so a run interrupted at any point resumes from a consistent step.
use crate::error::{Error, Result};
use crate::loss::LossConfig;
use crate::model::{NetConfig, PlaneNet};
use burn::module::Module;
use burn::optim::ModuleOptimizer;
use burn::store::ModuleRecord;
use burn::tensor::{Bytes, Device};
use planeforge_core::atomic::{read_json, write_atomic, write_json};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

pub const RUN_FILE: &str = "run.json";
pub const MODEL_FILE: &str = "model.bpk";
pub const OPTIM_FILE: &str = "optimizer.bpk";
pub const METRICS_FILE: &str = "metrics.csv";

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    pub width_factor: f64,
    /// Scale of the plane head's output (runs written before it was a setting used 0.01).
    #[serde(default = "default_plane_scale")]
    pub plane_scale: f64,
    /// Input size the network was trained at.
    pub height: usize,
    pub width: usize,
    pub alpha: f64,
    pub mask_invalid: bool,
    /// Weight of the loss's best-plane assignment terms (runs written before it was a setting: 0).
    #[serde(default)]
    pub assign: f64,
    /// Optimiser steps done when the checkpoint was written.
    pub step: u64,
    pub seed: u64,
    /// The export trained on.
    #[serde(default)]
    pub data: Option<PathBuf>,
}

fn default_plane_scale() -> f64 {
    crate::model::PLANE_SCALE
}

impl RunInfo {
    pub fn net(&self) -> NetConfig {
        NetConfig::new(self.width_factor).with_plane_scale(self.plane_scale)
    }
    pub fn loss(&self) -> LossConfig {
        LossConfig { alpha: self.alpha, mask_invalid: self.mask_invalid, assign: self.assign }
    }
}

/// One row of `metrics.csv`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MetricsRow {
    pub step: u64,
    pub loss: f64,
    pub depth: f64,
    pub planar: f64,
    pub samples_per_s: f64,
    pub seconds: f64,
}

const METRICS_HEADER: &str = "step,loss,depth,planar,samples_per_s,seconds";

pub fn metrics_csv(rows: &[MetricsRow]) -> String {
    let mut s = String::from(METRICS_HEADER);
    s.push('\n');
    for r in rows {
        s.push_str(&format!(
            "{},{:.6},{:.6},{:.6},{:.3},{:.3}\n",
            r.step, r.loss, r.depth, r.planar, r.samples_per_s, r.seconds
        ));
    }
    s
}

pub fn parse_metrics(path: &Path, text: &str) -> Result<Vec<MetricsRow>> {
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if i == 0 {
            if line != METRICS_HEADER {
                return Err(Error::format(path, format!("line 1: expected header `{METRICS_HEADER}`")));
            }
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let num = |j: usize| -> Result<f64> {
            f.get(j)
                .and_then(|v| v.parse::<f64>().ok())
                .ok_or_else(|| Error::format(path, format!("line {}: field {} is not a number", i + 1, j + 1)))
        };
        if f.len() != 6 {
            return Err(Error::format(path, format!("line {}: expected 6 fields, found {}", i + 1, f.len())));
        }
        rows.push(MetricsRow {
            step: num(0)? as u64,
            loss: num(1)?,
            depth: num(2)?,
            planar: num(3)?,
            samples_per_s: num(4)?,
            seconds: num(5)?,
        });
    }
    Ok(rows)
}

fn record_err(path: &Path, e: impl std::fmt::Display) -> Error {
    Error::Checkpoint { path: path.to_path_buf(), msg: e.to_string() }
}

/// Writes the network's weights to `path` atomically (burnpack).
pub fn save_model(model: &PlaneNet, path: &Path) -> Result<()> {
    let bytes = model.clone().into_record().into_bytes().map_err(|e| record_err(path, e))?;
    write_atomic(path, &bytes)?;
    Ok(())
}

/// Loads weights saved by [`save_model`] into a network of the given shape.
pub fn load_model(cfg: &NetConfig, path: &Path, device: &Device) -> Result<PlaneNet> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let record = ModuleRecord::from_bytes(Bytes::from_bytes_vec(bytes)).map_err(|e| record_err(path, e))?;
    cfg.init(device).try_load_record(record).map_err(|e| record_err(path, e))
}

pub fn save_optimizer(optim: &ModuleOptimizer, path: &Path) -> Result<()> {
    let bytes = optim.into_bytes().map_err(|e| record_err(path, e))?;
    write_atomic(path, &bytes)?;
    Ok(())
}

pub fn load_optimizer(optim: ModuleOptimizer, path: &Path) -> Result<ModuleOptimizer> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    optim.from_bytes(Bytes::from_bytes_vec(bytes)).map_err(|e| record_err(path, e))
}

pub fn read_info(run: &Path) -> Result<RunInfo> {
    Ok(read_json(&run.join(RUN_FILE))?)
}

pub fn write_info(run: &Path, info: &RunInfo) -> Result<()> {
    Ok(write_json(&run.join(RUN_FILE), info)?)
}

/// A trained network ready for inference (no autodiff).
pub fn open_trained(run: &Path, device: &Device) -> Result<(RunInfo, PlaneNet)> {
    let info = read_info(run)?;
    let model = load_model(&info.net(), &run.join(MODEL_FILE), device)?;
    Ok((info, model))
}
