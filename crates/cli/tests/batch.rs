//! `planeforge batch` on this machine: three synthetic streets through `batch run --jobs 2`, a
//! broken sequence that the others survive, a re-run that redoes only what changed, a sequence
//! waiting for labels, and manifests refused before anything starts.
mod batch_common;

use batch_common::*;
use serde_json::Value;
use std::path::Path;

fn status_json(manifest: &Path) -> Value {
    let o = planeforge(&["batch", "status", manifest.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "status failed: {}", text(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn task_states(status: &Value) -> Vec<String> {
    status["tasks"].as_array().unwrap().iter().map(|t| t["state"].as_str().unwrap().to_string()).collect()
}

#[test]
fn three_streets_run_survive_a_broken_one_and_redo_only_what_changed() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let manifest = three_streets(root);
    let m = manifest.to_str().unwrap();
    let export = root.join("export");
    let (s1, s2, s3) = (root.join("s1"), root.join("s2"), root.join("s3"));

    // All three, two at a time.
    let o = planeforge(&["batch", "run", m, "--jobs", "2"]);
    assert!(o.status.success(), "batch run failed: {}", text(&o));
    assert!(text(&o).contains("merged export"), "{}", text(&o));
    check_export(&export, &[&s1, &s2, &s3]);
    let seqs: Value = serde_json::from_slice(&std::fs::read(root.join("batch/merge/sequences.json")).unwrap()).unwrap();
    assert_eq!(seqs[1]["name"], "street-2");
    assert_eq!(task_states(&status_json(&manifest)), vec!["done", "done", "done"]);
    let state: Value =
        serde_json::from_slice(&std::fs::read(root.join("batch/tasks/street-1/state.json")).unwrap()).unwrap();
    let propagate = &state["stages"][0];
    assert_eq!((propagate["stage"].as_str(), propagate["status"].as_str()), (Some("propagate"), Some("done")));
    assert_eq!(propagate["input"].as_str().map(str::len), Some(64), "{state}");
    assert!(propagate["command"][1] == "propagate", "{state}");
    let first = [mtimes(&s1.join("out")), mtimes(&s2.join("out")), mtimes(&s3.join("out"))];
    assert!(first.iter().all(|m| m.len() == 21), "ten planes, ten segmentation files and the run record each");

    // An unchanged batch runs nothing: every task and the merge are up to date.
    let o = planeforge(&["batch", "run", m, "--jobs", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("3 up to date") && text(&o).contains("up to date"), "{}", text(&o));
    assert_eq!(task_states(&status_json(&manifest)), vec!["up to date", "up to date", "up to date"]);
    let export_before = mtimes(&export);
    assert_eq!(mtimes(&export), export_before);

    // street-2 made unreadable: the other two finish, the merge exports them, the batch fails
    // naming street-2 with the end of its log.
    let config = s2.join("planeforge.toml");
    let good = std::fs::read(&config).unwrap();
    std::fs::write(&config, "this is [not toml\n").unwrap();
    let o = planeforge(&["batch", "run", m, "--jobs", "2"]);
    let out = text(&o);
    assert!(!o.status.success(), "a failed sequence fails the batch: {out}");
    assert!(out.contains("error: 1 of 3 sequence(s) failed: street-2"), "{out}");
    assert!(out.contains("failed: street-2 (propagate failed (exit code 1))"), "{out}");
    assert!(
        out.contains("| error: opening the project") && out.contains("planeforge.toml: line 1"),
        "log lines: {out}"
    );
    check_export(&export, &[&s1, &s3]);
    let st = status_json(&manifest);
    assert_eq!(task_states(&st), vec!["up to date", "failed", "up to date"]);
    assert!(st["tasks"][1]["error"].as_str().unwrap().contains("propagate failed"), "{st}");
    assert_eq!(st["merge"]["record"]["left_out"][0]["name"], "street-2", "{st}");
    assert_eq!(mtimes(&s1.join("out")), first[0]);
    assert_eq!(mtimes(&s3.join("out")), first[2]);

    // Fixed: only street-2 runs again; the others' outputs keep their modification times.
    std::fs::write(&config, &good).unwrap();
    let o = planeforge(&["batch", "run", m, "--jobs", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("3 done (2 up to date"), "{}", text(&o));
    assert_eq!(task_states(&status_json(&manifest)), vec!["up to date", "done", "up to date"]);
    assert_eq!(mtimes(&s1.join("out")), first[0], "street-1 untouched");
    assert_eq!(mtimes(&s3.join("out")), first[2], "street-3 untouched");
    let again = mtimes(&s2.join("out"));
    assert_eq!(again.len(), 21);
    assert!(again.iter().all(|(p, t)| first[1].get(p).is_some_and(|t0| t > t0)), "street-2 propagated anew");
    check_export(&export, &[&s1, &s2, &s3]);

    // A changed key frame is a changed input: that sequence alone runs again.
    let label = s3.join("labels/000005.json");
    let mut v: Value = serde_json::from_slice(&std::fs::read(&label).unwrap()).unwrap();
    v["flags"] = serde_json::json!({"reviewed": true});
    std::fs::write(&label, serde_json::to_vec_pretty(&v).unwrap()).unwrap();
    let o = planeforge(&["batch", "run", m, "--jobs", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(task_states(&status_json(&manifest)), vec!["up to date", "up to date", "done"]);
    assert_eq!(mtimes(&s1.join("out")), first[0]);

    // A deleted output is a change too.
    std::fs::remove_file(s1.join("out/planes/000004.json")).unwrap();
    let o = planeforge(&["batch", "run", m]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(task_states(&status_json(&manifest)), vec!["done", "up to date", "up to date"]);
    assert!(s1.join("out/planes/000004.json").is_file());
}

#[test]
fn a_workspace_entry_is_initialised_and_waits_for_its_labels() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    street(&root.join("s1"), 1);
    street(&root.join("raw"), 4);
    let manifest = root.join("batch.toml");
    std::fs::write(
        &manifest,
        "stages = [\"init\", \"propagate\", \"preview\", \"export\"]\n\
         [export]\nformat = \"planerecover\"\nout = \"export\"\n\
         [[sequence]]\nname = \"labelled\"\nproject = \"s1\"\n\
         [[sequence]]\nname = \"fresh\"\nworkspace = \"raw/colmap\"\nscale = 1.25\n\
         [sequence.settings]\npropagate.ahead = 4\n",
    )
    .unwrap();
    let m = manifest.to_str().unwrap();
    let o = planeforge(&["batch", "run", m]);
    let out = text(&o);
    assert!(o.status.success(), "a sequence without labels is not a failure: {out}");
    assert!(out.contains("fresh: propagate skipped: no key-frame labels in"), "{out}");
    assert!(out.contains("left out of the export: fresh: it has no key-frame labels yet"), "{out}");
    let project = root.join("batch/tasks/fresh/project");
    let config = std::fs::read_to_string(project.join("planeforge.toml")).unwrap();
    assert!(config.contains("factor = 1.25"), "init got the entry's scale:\n{config}");
    assert!(root.join("batch/tasks/labelled/preview/index.html").is_file(), "the preview stage ran");
    let st = status_json(&manifest);
    assert_eq!(task_states(&st), vec!["done", "needs labels"]);
    // "init does not apply" to a project entry, and says so.
    assert!(st["tasks"][0]["stages"].as_str().unwrap().contains("init skipped"), "{st}");
    check_export(&root.join("export"), &[&root.join("s1")]);

    // Labelled now (the street's own key frames): propagate runs with the entry's settings, and
    // init, whose workspace did not change, does not run again.
    for f in ["000000.json", "000005.json"] {
        std::fs::copy(root.join("raw/labels").join(f), project.join("labels").join(f)).unwrap();
    }
    let config_time = std::fs::metadata(project.join("planeforge.toml")).unwrap().modified().unwrap();
    let o = planeforge(&["batch", "run", m]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(task_states(&status_json(&manifest)), vec!["up to date", "done"]);
    assert_eq!(std::fs::metadata(project.join("planeforge.toml")).unwrap().modified().unwrap(), config_time);
    let state: Value =
        serde_json::from_slice(&std::fs::read(root.join("batch/tasks/fresh/state.json")).unwrap()).unwrap();
    let stages = state["stages"].as_array().unwrap();
    let propagate = stages.iter().find(|s| s["stage"] == "propagate").unwrap();
    assert!(propagate["command"].as_array().unwrap().iter().any(|a| a == "propagate.ahead=4"), "{propagate}");
    assert_eq!(stages.iter().find(|s| s["stage"] == "init").unwrap()["ran"], false);
    check_export(&root.join("export"), &[&root.join("s1"), &project]);
}

#[test]
fn bad_manifests_name_the_entry_and_line_and_start_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let root = std::fs::canonicalize(dir.path()).unwrap();
    std::fs::create_dir_all(root.join("a")).unwrap();
    std::fs::write(root.join("a/planeforge.toml"), "").unwrap();
    let head = "stages = [\"propagate\"]\n[[sequence]]\nname = \"one\"\nproject = \"a\"\n";
    let entry = |body: &str| format!("{head}[[sequence]]\n{body}");
    let cases = [
        (
            "unknown key",
            entry("name = \"two\"\nprojekt = \"a\"\n"),
            "line 7: sequence 2 (\"two\"): unknown field `projekt`".to_string(),
        ),
        (
            "missing folder",
            entry("name = \"two\"\nproject = \"nowhere\"\n"),
            format!("line 7: sequence 2 (\"two\"): project folder {} not found", root.join("nowhere").display()),
        ),
        (
            "duplicate name",
            entry("name = \"one\"\nproject = \"a\"\n"),
            "line 6: sequence 2 (\"one\"): the name is already used by the sequence at line 3".to_string(),
        ),
    ];
    for (what, manifest, want) in cases {
        let path = root.join("batch.toml");
        std::fs::write(&path, manifest).unwrap();
        for cmd in [&["batch", "run"][..], &["batch", "submit", "--slurm", "--dry-run"][..], &["batch", "check"][..]] {
            let mut args = cmd.to_vec();
            args.insert(2, path.to_str().unwrap());
            let o = planeforge(&args);
            let out = text(&o);
            assert!(!o.status.success(), "{what}: {cmd:?} accepted it: {out}");
            assert!(out.contains(&want), "{what}: {cmd:?}: want {want:?} in {out}");
        }
        assert!(!root.join("batch").exists(), "{what}: nothing started, nothing written");
    }
}

#[test]
fn a_dry_run_prints_the_array_and_the_merge_job() {
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    for k in ["a", "b"] {
        std::fs::create_dir_all(root.join(k)).unwrap();
        std::fs::write(root.join(k).join("planeforge.toml"), "").unwrap();
    }
    let path = root.join("batch.toml");
    std::fs::write(
        &path,
        "stages = [\"propagate\", \"export\"]\n[export]\nformat = \"planerecover\"\nout = \"e\"\n\
         [[sequence]]\nname = \"a\"\nproject = \"a\"\n[[sequence]]\nname = \"b\"\nproject = \"b\"\n",
    )
    .unwrap();
    let o = planeforge(&[
        "batch",
        "submit",
        path.to_str().unwrap(),
        "--slurm",
        "--dry-run",
        "--partition",
        "gpu",
        "--gres",
        "gpu:1",
        "--time",
        "01:00:00",
        "--max-parallel",
        "1",
    ]);
    let out = text(&o);
    assert!(o.status.success(), "{out}");
    for want in [
        "#SBATCH --array=0-1%1",
        "#SBATCH --partition=gpu",
        "#SBATCH --gres=gpu:1",
        "batch task",
        "--index \"$SLURM_ARRAY_TASK_ID\"",
        "#SBATCH --dependency=afterok:ARRAY_JOB_ID",
        "batch merge",
    ] {
        assert!(out.contains(want), "{want:?} missing:\n{out}");
    }
    assert!(!root.join("batch").exists(), "a dry run writes nothing");
}
