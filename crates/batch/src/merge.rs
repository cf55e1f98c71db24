//! The merge step: one export of every sequence whose task finished, through `planeforge
//! export` with all the projects at once, so that sequences become folders 00, 01, … in manifest
//! order and one train/test split spans them.
use crate::error::{Error, Result};
use crate::fingerprint::Fingerprint;
use crate::manifest::{Manifest, Stage};
use crate::process::{self, Lock};
use crate::stages::export_settings;
use crate::state::{self, LeftOut, MergeState, MergedSequence, StageStatus, Status, TaskState, STATE_VERSION};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

/// The export's own record of what it wrote (planeforge_core::export::outdir).
const EXPORT_MANIFEST: &str = planeforge_core::export::outdir::MANIFEST;

pub fn state_path(manifest: &Manifest) -> PathBuf {
    manifest.layout.merge_dir().join("state.json")
}

pub fn log_path(manifest: &Manifest) -> PathBuf {
    manifest.layout.merge_dir().join("merge.log")
}

/// Why a sequence is not in the merge, or None when it is.
fn left_out_reason(manifest: &Manifest, name: &str, st: Option<&TaskState>) -> Option<String> {
    let dir = manifest.layout.task(name);
    let Some(st) = st else { return Some("its task has not run yet".into()) };
    match st.status {
        Status::Running if Lock::is_held(&dir.lock()) => Some("its task is still running".into()),
        Status::Running => Some(format!("its last run ended before finishing (see {})", st.log.display())),
        Status::Failed => Some(format!(
            "its task failed{} (see {})",
            st.error.as_deref().map(|e| format!(": {e}")).unwrap_or_default(),
            st.log.display()
        )),
        Status::Done if st.needs_labels => Some("it has no key-frame labels yet".into()),
        Status::Done => match st.stage(Stage::Export) {
            Some(r) if r.status == StageStatus::Done => None,
            _ => Some("its last run did not include the export stage".into()),
        },
    }
}

/// Runs the merge with `exe` as the `planeforge` program; returns its record (status done or
/// failed). An error means it could not start (no [export], another merge running).
pub fn run(manifest: &Manifest, exe: &Path) -> Result<MergeState> {
    let Some(spec) = &manifest.export else {
        return Err(Error::Invalid(format!(
            "{}: no [export] table, so there is nothing to merge",
            manifest.path.display()
        )));
    };
    let dir = manifest.layout.merge_dir();
    let Some(_lock) = Lock::try_acquire(&dir.join("merge.lock"))? else {
        return Err(Error::Invalid(format!("another merge of {} is running", manifest.path.display())));
    };
    let log_path = log_path(manifest);
    let mut log = process::open_log(&log_path)?;
    let prev = MergeState::read(&state_path(manifest)).unwrap_or(None);

    let mut included = Vec::new();
    let mut left_out = Vec::new();
    for seq in manifest.sequences.iter().filter(|s| s.has(Stage::Export)) {
        let st = TaskState::read(&manifest.layout.task(&seq.name).state()).unwrap_or(None);
        match left_out_reason(manifest, &seq.name, st.as_ref()) {
            Some(reason) => left_out.push(LeftOut { name: seq.name.clone(), reason }),
            None => {
                let input = st.as_ref().and_then(|s| s.stage(Stage::Export)).and_then(|r| r.input.clone());
                included.push((seq, input));
            }
        }
    }
    let mut ms = MergeState {
        planeforge_batch: STATE_VERSION,
        status: Status::Running,
        started: state::now(),
        finished: None,
        host: state::host_name(),
        pid: std::process::id(),
        slurm_job: state::slurm_job(),
        out: spec.out.clone(),
        log: log_path.clone(),
        ran: false,
        input: None,
        output: None,
        sequences: included
            .iter()
            .enumerate()
            .map(|(i, (s, _))| MergedSequence {
                folder: format!("{i:02}"),
                name: s.name.clone(),
                project: s.project.clone(),
            })
            .collect(),
        left_out,
        exit: None,
        error: None,
    };
    process::log_line(
        &mut log,
        &log_path,
        &format!(
            "\n==== {} merge on {}, pid {}: {} sequence(s) into {}",
            state::utc(ms.started),
            ms.host,
            ms.pid,
            ms.sequences.len(),
            spec.out.display()
        ),
    )?;
    for l in &ms.left_out {
        process::log_line(&mut log, &log_path, &format!("left out: {}: {}", l.name, l.reason))?;
    }
    let fail = |mut ms: MergeState, log: &mut std::fs::File, msg: String| -> Result<MergeState> {
        process::log_line(log, &log_path, &format!("==== merge failed: {msg}"))?;
        ms.status = Status::Failed;
        ms.error = Some(msg);
        ms.finished = Some(state::now());
        ms.write(&state_path(manifest))?;
        Ok(ms)
    };
    if included.is_empty() {
        return fail(ms, &mut log, "no sequence is ready to export".into());
    }
    // `planeforge export` takes one set of overrides for all its projects.
    let settings = export_settings(&included[0].0.settings);
    if let Some((other, _)) = included.iter().find(|(s, _)| export_settings(&s.settings) != settings) {
        return fail(
            ms,
            &mut log,
            format!(
                "sequences {:?} and {:?} override [workspace] or [scale] differently, and one export takes one set of overrides: \
                 put those settings in each project's planeforge.toml",
                included[0].0.name, other.name
            ),
        );
    }
    let out = &spec.out;
    let is_export = out.join(EXPORT_MANIFEST).is_file();
    let empty = !out.exists() || std::fs::read_dir(out).map(|mut d| d.next().is_none()).unwrap_or(false);
    if !is_export && !empty {
        return fail(
            ms,
            &mut log,
            format!("{} is not empty and holds no planeforge export; choose another [export] out", out.display()),
        );
    }

    let mut f = Fingerprint::new("merge");
    f.str(env!("CARGO_PKG_VERSION"))
        .value("format", &spec.format)
        .value("out", &spec.out)
        .value("flags", &spec.flags)
        .value("settings", &settings);
    for (seq, input) in &included {
        f.value("sequence", &(&seq.name, &seq.project, input));
    }
    let input = f.finish();
    ms.input = Some(input.clone());
    let output_now = || Fingerprint::new("merged").tree_stat("out", out).finish();
    if let Some(p) = &prev {
        if p.status == Status::Done && p.input.as_deref() == Some(&input) && p.output.as_deref() == Some(&output_now())
        {
            process::log_line(&mut log, &log_path, "==== merge up to date (inputs and export unchanged)")?;
            ms.status = Status::Done;
            ms.output = p.output.clone();
            ms.finished = Some(state::now());
            ms.write(&state_path(manifest))?;
            return Ok(ms);
        }
    }
    ms.write(&state_path(manifest))?;

    let mut args: Vec<String> = vec!["export".into()];
    args.extend(included.iter().map(|(s, _)| s.project.display().to_string()));
    args.extend(["--format".into(), spec.format.name().into(), "--out".into(), out.display().to_string()]);
    if is_export {
        args.push("--overwrite".into());
    }
    args.extend(spec.flags.iter().cloned());
    args.extend(crate::manifest::set_args(&settings));
    let line = process::shown(exe, &args).iter().map(|w| process::shell_quote(w)).collect::<Vec<_>>().join(" ");
    process::log_line(&mut log, &log_path, &format!("$ {line}"))?;
    let started = Instant::now();
    let status = Command::new(exe)
        .args(&args)
        .stdin(Stdio::null())
        .stdout(log.try_clone().map_err(|e| Error::io(&log_path, e))?)
        .stderr(log.try_clone().map_err(|e| Error::io(&log_path, e))?)
        .status()
        .map_err(|e| Error::Program { program: exe.display().to_string(), msg: format!("cannot start: {e}") })?;
    let secs = started.elapsed().as_secs_f64();
    ms.ran = true;
    if !status.success() {
        ms.exit = Some(process::describe(status));
        let msg = format!("planeforge export failed ({}) after {secs:.1} s", process::describe(status));
        return fail(ms, &mut log, msg);
    }
    ms.output = Some(output_now());
    ms.status = Status::Done;
    ms.finished = Some(state::now());
    crate::state::write_sequences(&manifest.layout.merge_dir().join("sequences.json"), &ms.sequences)?;
    ms.write(&state_path(manifest))?;
    process::log_line(&mut log, &log_path, &format!("==== merge done in {secs:.1} s"))?;
    Ok(ms)
}
