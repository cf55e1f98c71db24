//! Shared by the batch tests: small synthetic streets, a manifest over them, the planeforge
//! program, and the checks a merged PlaneRecover export must pass.
#![allow(dead_code)]
use planeforge_net::data::{Export, Split};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::SystemTime;

pub fn planeforge(args: &[&str]) -> Output {
    planeforge_in(None, args, &[])
}

/// Runs the program in `dir` (or here) with extra environment variables.
pub fn planeforge_in(dir: Option<&Path>, args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_planeforge"));
    cmd.args(args);
    if let Some(d) = dir {
        cmd.current_dir(d);
    }
    for (k, v) in env {
        cmd.env(k, v);
    }
    cmd.output().expect("running planeforge")
}

pub fn text(o: &Output) -> String {
    format!("{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

/// A ten-frame street, 320×192, key frames 0 and 5 (a second or two on two cores).
pub fn street(dir: &Path, seed: u64) {
    let out = dir.to_str().unwrap();
    let o = planeforge(&[
        "synth",
        "--out",
        out,
        "--frames",
        "10",
        "--seed",
        &seed.to_string(),
        "--width",
        "320",
        "--height",
        "192",
        "--keyframe-every",
        "5",
        "--no-shadows",
    ]);
    assert!(o.status.success(), "synth failed: {}", text(&o));
}

/// Three streets s1..s3 (seeds 1..3) in `root` and `batch.toml` over them.
pub fn three_streets(root: &Path) -> PathBuf {
    for k in 1..=3 {
        street(&root.join(format!("s{k}")), k);
    }
    let manifest = root.join("batch.toml");
    std::fs::write(
        &manifest,
        "stages = [\"propagate\", \"export\"]\n\
         [export]\nformat = \"planerecover\"\nout = \"export\"\n\
         [[sequence]]\nname = \"street-1\"\nproject = \"s1\"\n\
         [[sequence]]\nname = \"street-2\"\nproject = \"s2\"\n\
         [[sequence]]\nname = \"street-3\"\nproject = \"s3\"\n",
    )
    .unwrap();
    manifest
}

/// Modification times of every file under `dir`.
pub fn mtimes(dir: &Path) -> BTreeMap<PathBuf, SystemTime> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            // Hidden entries are the output folder's lock and staging, not results.
            if p.file_name().is_some_and(|n| n.to_string_lossy().starts_with('.')) {
                continue;
            }
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.clone(), std::fs::metadata(&p).unwrap().modified().unwrap());
            }
        }
    }
    out
}

/// The merged export holds exactly the `expected` projects as folders 00, 01, … in that order,
/// and PlaneRecover's loader accepts its train and test lists with every sample decoded.
pub fn check_export(export: &Path, expected: &[&Path]) {
    let mut samples = 0;
    for split in [Split::Train, Split::Test] {
        let e =
            Export::open(export, split).unwrap_or_else(|err| panic!("{split:?} list of {}: {err}", export.display()));
        assert_eq!((e.height, e.width), (192, 320));
        for i in 0..e.len() {
            let s = e.load(i).unwrap_or_else(|err| panic!("sample {i}: {err}"));
            assert_eq!(s.label.len(), 192 * 320);
            assert!(s.label.contains(&1), "sample {i} has planar pixels");
        }
        samples += e.len();
    }
    assert_eq!(samples, 10 * expected.len(), "every frame of every sequence, once");

    // sources.csv: folder → project, ten frames per folder.
    let csv = std::fs::read_to_string(export.join("sources.csv")).unwrap();
    let mut by_folder: BTreeMap<String, (String, usize)> = BTreeMap::new();
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let entry = by_folder.entry(f[0].to_string()).or_insert((f[3].to_string(), 0));
        assert_eq!(entry.0, f[3], "one project per folder");
        entry.1 += 1;
    }
    let want: BTreeMap<String, (String, usize)> = expected
        .iter()
        .enumerate()
        .map(|(i, p)| (format!("{i:02}"), (std::fs::canonicalize(p).unwrap().display().to_string(), 10)))
        .collect();
    assert_eq!(by_folder, want);
    // No folder of an earlier, larger export is listed.
    for list in std::fs::read_dir(export).unwrap() {
        let p = list.unwrap().path();
        if p.extension().is_some_and(|e| e == "txt") {
            for l in std::fs::read_to_string(&p).unwrap().lines() {
                assert!(want.contains_key(l.split(' ').next().unwrap()), "{}: {l}", p.display());
            }
        }
    }
}
