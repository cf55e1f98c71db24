//! The experiment's size and settings: the CPU size by default, `gpu_size` for the full one.
use crate::model::PLANE_SCALE;
use crate::train::Schedule;
use planeforge_core::export::sample::DepthSource;
use serde::Serialize;
use std::path::PathBuf;

/// What the caller chooses; everything else follows from the size.
#[derive(Clone, Debug)]
pub struct RetrainOptions {
    /// Output folder (one sub-folder per street seed, the summary table on top).
    pub out: PathBuf,
    /// 192×320, the published network and long training (for a GPU).
    pub gpu_size: bool,
    /// Street seeds: street A is generated from the seed, street B from seed + 1.
    pub seeds: Vec<u64>,
    /// Frames of street A and of street B, and every how many key-frame windows of B one is held
    /// out (None: the size's own).
    pub frames_a: Option<usize>,
    pub frames_b: Option<usize>,
    pub test_every: Option<usize>,
    pub pretrain_steps: Option<u64>,
    pub finetune_steps: Option<u64>,
    /// Adam learning rate of pre-training / fine-tuning.
    pub lr: Option<f64>,
    pub finetune_lr: Option<f64>,
    /// Depth of street B's training export.
    pub depth_b: DepthSource,
    /// Mask pixels without depth in the loss while fine-tuning.
    pub mask_invalid: bool,
    /// Start pre-training from axis-aligned street planes (`STREET_PRIOR`).
    pub plane_prior: bool,
    /// Scale of the plane head's output (PlaneRecover: 0.01).
    pub plane_scale: Option<f64>,
    /// Weight of the loss's best-plane assignment terms (`LossConfig::assign`).
    pub assign: Option<f64>,
    /// Learning-rate schedule of both trainings.
    pub schedule: Option<Schedule>,
    /// Mirror half of the training batches left to right.
    pub flip: Option<bool>,
    /// Redo every stage instead of reusing finished ones.
    pub fresh: bool,
}

impl Default for RetrainOptions {
    fn default() -> Self {
        RetrainOptions {
            out: PathBuf::from("retrain"),
            gpu_size: false,
            seeds: vec![1, 2, 3],
            frames_a: None,
            frames_b: None,
            test_every: None,
            pretrain_steps: None,
            finetune_steps: None,
            lr: None,
            finetune_lr: None,
            depth_b: DepthSource::Planes,
            mask_invalid: false,
            plane_prior: true,
            plane_scale: None,
            assign: None,
            schedule: None,
            flip: None,
            fresh: false,
        }
    }
}

/// The resolved settings of one run, written to `plan.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Plan {
    pub export_size: [u32; 2],
    pub width_factor: f64,
    pub synth_size: [usize; 2],
    pub frames_a: usize,
    pub frames_b: usize,
    pub keyframe_every: usize,
    /// Every this many key-frame windows of street B is held out for testing.
    pub test_every: usize,
    pub pretrain_steps: u64,
    pub finetune_steps: u64,
    pub batch: usize,
    pub lr: f64,
    pub finetune_lr: f64,
    pub depth_b: DepthSource,
    pub focal_scale_b: f64,
    pub mask_invalid: bool,
    pub plane_prior: bool,
    pub plane_scale: f64,
    pub assign: f64,
    pub schedule: Schedule,
    pub flip: bool,
}

impl Plan {
    pub fn new(o: &RetrainOptions) -> Plan {
        let mut p = if o.gpu_size {
            Plan {
                export_size: [192, 320],
                width_factor: 1.0,
                synth_size: [720, 1280],
                frames_a: 400,
                frames_b: 300,
                keyframe_every: 10,
                test_every: 10,
                pretrain_steps: 40_000,
                finetune_steps: 20_000,
                batch: 4,
                lr: 1e-4,
                finetune_lr: 1e-4,
                depth_b: o.depth_b,
                focal_scale_b: 0.8,
                mask_invalid: o.mask_invalid,
                plane_prior: o.plane_prior,
                plane_scale: PLANE_SCALE,
                // Not in PlaneRecover: without it both sizes' runs collapse onto one or two planes.
                assign: 1.0,
                schedule: Schedule::Constant,
                flip: false,
            }
        } else {
            Plan {
                export_size: [96, 160],
                width_factor: 0.25,
                synth_size: [270, 480],
                frames_a: 120,
                // 16 key-frame windows: every 4th (4 windows, ~40 frames) is held out.
                frames_b: 160,
                keyframe_every: 10,
                test_every: 4,
                pretrain_steps: 1500,
                finetune_steps: 1000,
                batch: 4,
                // Ten times PlaneRecover's rate: the CPU run has ~2,500 steps where the original had
                // 500,000, and the ×0.01 plane head otherwise cannot reach street-scale planes.
                lr: 1e-3,
                finetune_lr: 1e-3,
                depth_b: o.depth_b,
                focal_scale_b: 0.8,
                mask_invalid: o.mask_invalid,
                plane_prior: o.plane_prior,
                plane_scale: PLANE_SCALE,
                // Not in PlaneRecover: without it both sizes' runs collapse onto one or two planes.
                assign: 1.0,
                schedule: Schedule::Constant,
                flip: false,
            }
        };
        if let Some(v) = o.plane_scale {
            p.plane_scale = v;
        }
        if let Some(v) = o.assign {
            p.assign = v.max(0.0);
        }
        if let Some(v) = o.schedule {
            p.schedule = v;
        }
        if let Some(v) = o.flip {
            p.flip = v;
        }
        if let Some(n) = o.frames_a {
            p.frames_a = n;
        }
        if let Some(n) = o.frames_b {
            p.frames_b = n;
        }
        if let Some(n) = o.test_every {
            p.test_every = n.max(1);
        }
        if let Some(s) = o.pretrain_steps {
            p.pretrain_steps = s;
        }
        if let Some(s) = o.finetune_steps {
            p.finetune_steps = s;
        }
        if let Some(lr) = o.lr {
            p.lr = lr;
        }
        if let Some(lr) = o.finetune_lr {
            p.finetune_lr = lr;
        }
        p
    }
}
