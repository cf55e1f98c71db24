//! Each stage of a sequence as a `planeforge` command line, with the fingerprints of what it
//! reads (decided before it runs) and of what it writes (taken after).
use crate::fingerprint::Fingerprint;
use crate::manifest::{Manifest, Sequence, Source, Stage};
use crate::state::StageRecord;
use planeforge_core::project::{Overrides, Project};
use planeforge_core::settings::CONFIG_FILE;
use std::path::{Path, PathBuf};

/// What to do for a stage.
#[derive(Debug)]
pub enum Plan {
    /// Nothing to run, and why.
    Skip { note: String, needs_labels: bool },
    /// A `planeforge` command, unless the recorded fingerprints still match.
    Run {
        args: Vec<String>,
        /// None when the inputs could not be read: the command runs and reports why.
        input: Option<String>,
        note: Option<String>,
    },
    /// No command: the stage is a check whose record the merge reads (export).
    Record { input: Option<String>, note: String },
    /// The stage cannot run, and why.
    Fail(String),
}

/// The settings tables that export and preview read (the rest only matter to fitting and
/// propagation).
pub const EXPORT_TABLES: [&str; 2] = ["workspace", "scale"];

/// `seq`'s overrides of the tables export and preview read.
pub fn export_settings(settings: &[(String, toml::Value)]) -> Vec<(String, toml::Value)> {
    settings.iter().filter(|(k, _)| EXPORT_TABLES.iter().any(|t| k.split('.').next() == Some(*t))).cloned().collect()
}

fn overrides(seq: &Sequence) -> Overrides {
    let mut o = Overrides::none();
    for (k, v) in &seq.settings {
        o.set(k, v.clone());
    }
    o
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

/// Plans `stage` of `seq`; `prev` is its record from the last run.
pub fn plan(manifest: &Manifest, seq: &Sequence, stage: Stage, prev: Option<&StageRecord>) -> Plan {
    let version = env!("CARGO_PKG_VERSION");
    match stage {
        Stage::Sfm => {
            let Source::Images { dir, camera_model, camera_params } = &seq.source else {
                return Plan::Skip { note: "the entry gives no images".into(), needs_labels: false };
            };
            let ws = seq.sfm_workspace.clone().unwrap_or_default();
            let mut args = vec!["sfm".into(), "--images".into(), s(dir), "--workspace".into(), s(&ws)];
            args.extend(["--camera-model".into(), camera_model.clone()]);
            if let Some(p) = camera_params {
                args.extend(["--camera-params".into(), p.iter().map(f64::to_string).collect::<Vec<_>>().join(",")]);
            }
            let o = &seq.sfm;
            for (flag, v) in
                [("--overlap", o.overlap), ("--max-image-size", o.max_image_size), ("--max-features", o.max_features)]
            {
                if let Some(v) = v {
                    args.extend([flag.into(), v.to_string()]);
                }
            }
            if let Some(c) = &o.colmap {
                args.extend(["--colmap".into(), c.clone()]);
            }
            // The workspace is the batch's own: an earlier run's results are replaced.
            if ["database.db", "sparse", "dense", "logs"].iter().any(|n| ws.join(n).exists()) {
                args.push("--force".into());
            }
            let mut f = Fingerprint::new("sfm");
            f.str(version).tree_stat("images", dir).value("camera", &(camera_model, camera_params)).value("options", o);
            Plan::Run { args, input: Some(f.finish()), note: None }
        }
        Stage::Mvs => {
            let Some(ws) = &seq.workspace else {
                return Plan::Skip { note: "the entry gives no images or workspace".into(), needs_labels: false };
            };
            let input = workspace_fingerprint("mvs", ws, false).value("options", &seq.mvs).finish();
            let mut args = vec!["mvs".into(), s(ws)];
            if let Some(n) = seq.mvs.max_image_size {
                args.extend(["--max-image-size".into(), n.to_string()]);
            }
            if let Some(k) = seq.mvs.sources {
                args.extend(["--sources".into(), k.to_string()]);
            }
            // Maps of other inputs are stale; maps of a run that stopped half-way are resumed.
            if prev.is_some_and(|p| p.input.as_deref().is_some_and(|i| i != input)) {
                args.push("--overwrite".into());
            }
            Plan::Run { args, input: Some(input), note: None }
        }
        Stage::Init => {
            let Some(ws) = &seq.workspace else {
                return Plan::Skip { note: "the entry names an existing project".into(), needs_labels: false };
            };
            let config = seq.project.join(CONFIG_FILE);
            let mut force = false;
            if config.is_file() {
                let ours = prev.and_then(|p| p.output.as_deref()) == Some(config_fingerprint(&config).as_str());
                if seq.project_given && !ours {
                    return Plan::Skip {
                        note: format!("{} exists and was not written by this batch; left as it is", config.display()),
                        needs_labels: false,
                    };
                }
                force = true;
            }
            let mut args = vec!["init".into(), s(&seq.project), "--colmap".into(), s(ws)];
            let i = &seq.init;
            if let Some(v) = i.scale {
                args.extend(["--scale".into(), v.to_string()]);
            }
            if let Some(v) = i.camera_height {
                args.extend(["--camera-height".into(), v.to_string()]);
            }
            if let Some(v) = &i.poses {
                args.extend(["--poses".into(), s(v)]);
            }
            if let Some(v) = &i.model {
                args.extend(["--model".into(), v.clone()]);
            }
            if let Some(v) = &i.depth {
                args.extend(["--depth".into(), v.clone()]);
            }
            if let Some(v) = &i.timestamps {
                args.extend(["--timestamps".into(), s(v)]);
            }
            if force {
                args.push("--force".into());
            }
            let mut f = workspace_fingerprint("init", ws, true);
            f.value("options", i).value("project", &seq.project);
            if let Some(p) = &i.poses {
                f.tree_content("poses", p);
            }
            if let Some(t) = &i.timestamps {
                f.file("timestamps", t);
            }
            Plan::Run { args, input: Some(f.finish()), note: None }
        }
        Stage::Propagate | Stage::Preview | Stage::Export => {
            let opened = match open(seq) {
                Ok(o) => o,
                // A command reports why the project does not open in its own words, in the log.
                Err(_) if stage == Stage::Propagate => {
                    return Plan::Run { args: propagate_args(seq), input: None, note: None };
                }
                Err(_) if stage == Stage::Preview => {
                    return Plan::Run { args: preview_args(manifest, seq), input: None, note: None };
                }
                Err(e) => return Plan::Fail(format!("the project does not open: {e}")),
            };
            if opened.key_frames == 0 {
                return Plan::Skip {
                    note: format!(
                        "no key-frame labels in {}: label a few frames (`planeforge label {}`) and run the batch again",
                        opened.labels.display(),
                        seq.project.display()
                    ),
                    needs_labels: true,
                };
            }
            let mut f = Fingerprint::new(stage.name());
            f.str(version).str(&opened.fingerprint);
            match stage {
                Stage::Propagate => Plan::Run { args: propagate_args(seq), input: Some(f.finish()), note: None },
                Stage::Preview => {
                    f.tree_stat("out", &opened.out).value("options", &manifest.preview);
                    Plan::Run { args: preview_args(manifest, seq), input: Some(f.finish()), note: None }
                }
                _ => {
                    f.tree_stat("out", &opened.out);
                    Plan::Record { input: Some(f.finish()), note: "goes into the merged export".into() }
                }
            }
        }
    }
}

fn propagate_args(seq: &Sequence) -> Vec<String> {
    let mut args = vec!["propagate".into(), s(&seq.project)];
    args.extend(seq.set_args());
    args
}

fn preview_args(manifest: &Manifest, seq: &Sequence) -> Vec<String> {
    let task = manifest.layout.task(&seq.name);
    let mut args =
        vec!["preview".to_string(), s(&seq.project), "--out".into(), s(&task.preview()), "--overwrite".into()];
    let o = &manifest.preview;
    if let Some(v) = o.panel_width {
        args.extend(["--panel-width".into(), v.to_string()]);
    }
    if let Some(v) = &o.depth_range {
        args.extend(["--depth-range".into(), v.clone()]);
    }
    if let Some(v) = o.sheet_frames {
        args.extend(["--sheet-frames".into(), v.to_string()]);
    }
    if let Some(v) = o.sheet_columns {
        args.extend(["--sheet-columns".into(), v.to_string()]);
    }
    args.extend(crate::manifest::set_args(&export_settings(&seq.settings)));
    args
}

/// What a stage wrote, fingerprinted after it ran.
pub fn output_fingerprint(manifest: &Manifest, seq: &Sequence, stage: Stage) -> Option<String> {
    let mut f = Fingerprint::new(stage.name());
    match stage {
        Stage::Sfm => {
            let ws = seq.sfm_workspace.as_ref()?;
            f.tree_content("sparse", &ws.join("sparse")).tree_stat("dense", &ws.join("dense"));
        }
        Stage::Mvs => {
            f.tree_stat("stereo", &seq.workspace.as_ref()?.join("stereo"));
        }
        Stage::Init => return Some(config_fingerprint(&seq.project.join(CONFIG_FILE))),
        Stage::Propagate => {
            let opened = open(seq).ok()?;
            f.tree_stat("out", &opened.out);
        }
        Stage::Preview => {
            f.tree_stat("preview", &manifest.layout.task(&seq.name).preview());
        }
        Stage::Export => return None,
    }
    Some(f.finish())
}

fn config_fingerprint(config: &Path) -> String {
    Fingerprint::new("config").file("planeforge.toml", config).finish()
}

fn workspace_fingerprint(kind: &str, ws: &Path, with_stereo: bool) -> Fingerprint {
    let mut f = Fingerprint::new(kind);
    f.str(env!("CARGO_PKG_VERSION")).tree_content("sparse", &ws.join("sparse")).tree_stat("images", &ws.join("images"));
    if with_stereo {
        f.tree_stat("stereo", &ws.join("stereo"));
    }
    f
}

/// A project as the label-needing stages see it.
struct Opened {
    key_frames: usize,
    labels: PathBuf,
    out: PathBuf,
    /// Settings with overrides, labels, the workspace's model, maps and images.
    fingerprint: String,
}

fn open(seq: &Sequence) -> std::result::Result<Opened, String> {
    let project = Project::open(&seq.project, &overrides(seq)).map_err(|e| e.to_string())?;
    let st = &project.settings;
    let ws = &project.scene.workspace;
    let mut f = Fingerprint::new("project");
    f.value("settings", &seq.settings)
        .file("planeforge.toml", &st.config_path())
        .tree_content("labels", &st.labels_dir())
        .tree_content("sparse", &ws.sparse_dir)
        .tree_stat("images", &ws.images_dir);
    if let Some(stereo) = &ws.stereo_dir {
        f.tree_stat("stereo", stereo);
    }
    if let Some(p) = st.poses_path() {
        f.tree_content("poses", &p);
    }
    if let Some(t) = st.timestamps_path() {
        f.file("timestamps", &t);
    }
    Ok(Opened {
        key_frames: project.keys.len(),
        labels: st.labels_dir(),
        out: project.out().path().to_path_buf(),
        fingerprint: f.finish(),
    })
}

/// The out/ folder of a sequence's project (for the merge's fingerprint).
pub fn out_fingerprint(seq: &Sequence) -> Option<String> {
    let opened = open(seq).ok()?;
    Some(Fingerprint::new("out").str(&opened.fingerprint).tree_stat("out", &opened.out).finish())
}
