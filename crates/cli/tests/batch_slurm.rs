//! `planeforge batch submit --slurm` on a real one-node Slurm cluster started on this machine by
//! `scripts/slurm-local.sh` (munged, slurmctld, slurmd; loopback only; stopped when the test
//! ends, also when it fails): the three-street batch as a job array plus a dependent merge job,
//! and `batch status` answering from Slurm.
mod batch_common;

use batch_common::*;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../scripts/slurm-local.sh")
}

/// The cluster, stopped on drop.
struct Cluster {
    dir: tempfile::TempDir,
    conf: String,
}

impl Cluster {
    /// None when this machine cannot run one (not root, Slurm not installed) outside CI.
    fn start() -> Option<Cluster> {
        // SAFETY: geteuid has no preconditions.
        let root = unsafe { libc::geteuid() } == 0;
        let installed = ["slurmctld", "slurmd", "munged", "sbatch"].iter().all(|p| {
            Command::new("sh").args(["-c", &format!("command -v {p}")]).output().is_ok_and(|o| o.status.success())
        });
        if !(root && installed) {
            let why = if root { "slurm-wlm and munge are not installed" } else { "the test cluster needs root" };
            if std::env::var_os("CI").is_some() {
                panic!("{why}; CI must run it (scripts/test.sh installs slurm-wlm and munge and runs as root)");
            }
            eprintln!("note: {why}; skipping the Slurm test (scripts/test.sh sets it up)");
            return None;
        }
        let dir = tempfile::Builder::new().prefix("planeforge-slurm-").tempdir().unwrap();
        let o = Command::new("bash").arg(script()).arg("start").arg(dir.path()).output().unwrap();
        assert!(o.status.success(), "the test cluster did not start:\n{}", text(&o));
        let conf = dir.path().join("slurm.conf").display().to_string();
        Some(Cluster { dir, conf })
    }

    fn env(&self) -> [(&str, &str); 1] {
        [("SLURM_CONF", self.conf.as_str())]
    }

    fn slurm(&self, program: &str, args: &[&str]) -> String {
        let o = Command::new(program).args(args).env("SLURM_CONF", &self.conf).output().unwrap();
        text(&o)
    }

    /// What the daemons logged, for a failure message.
    fn logs(&self) -> String {
        let mut s = String::new();
        for f in ["slurmctld.log", "slurmd.log", "jobcomp.txt"] {
            let p = self.dir.path().join("log").join(f);
            let t = std::fs::read_to_string(&p).unwrap_or_default();
            let lines: Vec<&str> = t.lines().collect();
            s.push_str(&format!("--- {}\n{}\n", p.display(), lines[lines.len().saturating_sub(15)..].join("\n")));
        }
        s
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        let _ = Command::new("bash").arg(script()).arg("stop").arg(self.dir.path()).output();
    }
}

fn status(cluster: &Cluster, manifest: &str) -> Value {
    let o = planeforge_in(None, &["batch", "status", manifest, "--json"], &cluster.env());
    assert!(o.status.success(), "status failed: {}", text(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// Waits until Slurm has no job of `ids` queued or running, at most `limit`.
fn wait_for_jobs(cluster: &Cluster, ids: &str, limit: Duration) {
    let start = Instant::now();
    loop {
        let out = Command::new("squeue")
            .args(["-h", "-j", ids, "-o", "%i %T"])
            .env("SLURM_CONF", &cluster.conf)
            .output()
            .unwrap();
        let listed = String::from_utf8_lossy(&out.stdout);
        let live: Vec<&str> = listed.lines().filter(|l| !l.contains("COMPLETED") && !l.trim().is_empty()).collect();
        if live.is_empty() {
            return;
        }
        if start.elapsed() > limit {
            panic!(
                "jobs {ids} still queued or running after {limit:?}:\n{}\n{}\n{}",
                live.join("\n"),
                cluster.slurm("sinfo", &["-N", "-l"]),
                cluster.logs()
            );
        }
        std::thread::sleep(Duration::from_millis(500));
    }
}

#[test]
fn a_job_array_and_its_merge_job_on_a_one_node_cluster() {
    let Some(cluster) = Cluster::start() else { return };
    let dir = tempfile::tempdir().unwrap();
    let root = dir.path();
    let manifest = three_streets(root);
    let m = manifest.to_str().unwrap();

    let o = planeforge_in(
        None,
        &["batch", "submit", m, "--slurm", "--max-parallel", "2", "--cpus-per-task", "1", "--json"],
        &cluster.env(),
    );
    assert!(o.status.success(), "submit failed: {}\n{}", text(&o), cluster.logs());
    let sub: Value = serde_json::from_slice(&o.stdout).unwrap();
    let (array, merge) =
        (sub["array_job"].as_str().unwrap().to_string(), sub["merge_job"].as_str().unwrap().to_string());
    let script = std::fs::read_to_string(root.join("batch/slurm/task.sbatch")).unwrap();
    assert!(script.contains("#SBATCH --array=0-2%2\n"), "{script}");
    let merge_script = std::fs::read_to_string(root.join("batch/slurm/merge.sbatch")).unwrap();
    assert!(merge_script.contains(&format!("#SBATCH --dependency=afterok:{array}\n")), "{merge_script}");

    // While the array runs, the merge waits on it: Slurm says so through squeue (this cluster
    // keeps no accounting database, so sacct has nothing).
    let st = status(&cluster, m);
    assert!(st["slurm"]["source"].as_str().unwrap().starts_with("squeue"), "{st}");
    assert!(st["slurm"]["note"].as_str().unwrap().starts_with("sacct:"), "{st}");
    let merge_state = st["merge"]["slurm"]["state"].as_str().unwrap_or("");
    assert!(matches!(merge_state, "PENDING" | "RUNNING"), "merge job {merge} is {merge_state:?}: {st}");
    let o = planeforge_in(None, &["batch", "submit", m, "--slurm"], &cluster.env());
    assert!(
        !o.status.success() && text(&o).contains("still queued or running"),
        "no second submission over a live one: {}",
        text(&o)
    );

    wait_for_jobs(&cluster, &format!("{array},{merge}"), Duration::from_secs(300));
    let st = status(&cluster, m);
    let states: Vec<&str> = st["tasks"].as_array().unwrap().iter().map(|t| t["state"].as_str().unwrap()).collect();
    assert_eq!(states, vec!["done", "done", "done"], "{st}\n{}", cluster.logs());
    for (i, t) in st["tasks"].as_array().unwrap().iter().enumerate() {
        assert_eq!(t["slurm"]["id"], format!("{array}_{i}"), "{st}");
        assert_eq!(t["slurm"]["state"], "COMPLETED", "the job completion log says how it ended: {st}");
    }
    assert!(st["slurm"]["source"].as_str().unwrap().contains("job completion log"), "{st}");
    assert_eq!(st["merge"]["state"], "done", "{st}");
    assert_eq!(st["merge"]["slurm"]["state"], "COMPLETED", "{st}");
    let record: Value =
        serde_json::from_slice(&std::fs::read(root.join("batch/tasks/street-2/state.json")).unwrap()).unwrap();
    assert_eq!(record["slurm_job"], format!("{array}_1"), "{record}");
    check_export(&root.join("export"), &[&root.join("s1"), &root.join("s2"), &root.join("s3")]);
    let outs = [mtimes(&root.join("s1/out")), mtimes(&root.join("s2/out")), mtimes(&root.join("s3/out"))];

    // street-2 broken and submitted again: the other two find themselves up to date, street-2
    // fails, and Slurm cancels the merge, whose afterok can no longer hold.
    let config = root.join("s2/planeforge.toml");
    let good = std::fs::read(&config).unwrap();
    std::fs::write(&config, "this is [not toml\n").unwrap();
    let submit = |cluster: &Cluster| -> String {
        let o = planeforge_in(None, &["batch", "submit", m, "--slurm", "--json"], &cluster.env());
        assert!(o.status.success(), "submit failed: {}", text(&o));
        let sub: Value = serde_json::from_slice(&o.stdout).unwrap();
        format!("{},{}", sub["array_job"].as_str().unwrap(), sub["merge_job"].as_str().unwrap())
    };
    let ids = submit(&cluster);
    wait_for_jobs(&cluster, &ids, Duration::from_secs(120));
    let st = status(&cluster, m);
    let states: Vec<&str> = st["tasks"].as_array().unwrap().iter().map(|t| t["state"].as_str().unwrap()).collect();
    assert_eq!(states, vec!["up to date", "failed", "up to date"], "{st}");
    assert_eq!(st["tasks"][1]["slurm"]["state"], "FAILED", "{st}");
    assert!(
        st["tasks"][1]["last_lines"]
            .as_array()
            .unwrap()
            .iter()
            .any(|l| l.as_str().unwrap().contains("planeforge.toml: line 1")),
        "{st}"
    );
    assert_eq!(st["merge"]["state"], "cancelled by Slurm (a task of the array failed)", "{st}");
    let o = planeforge_in(None, &["batch", "status", m], &cluster.env());
    assert!(text(&o).contains("street-2  failed"), "{}", text(&o));

    // Fixed and submitted again: street-2 alone runs, then the merge; the others' outputs keep
    // their modification times.
    std::fs::write(&config, &good).unwrap();
    let ids = submit(&cluster);
    wait_for_jobs(&cluster, &ids, Duration::from_secs(120));
    let st = status(&cluster, m);
    let states: Vec<&str> = st["tasks"].as_array().unwrap().iter().map(|t| t["state"].as_str().unwrap()).collect();
    assert_eq!(states, vec!["up to date", "done", "up to date"], "{st}");
    assert_eq!(st["merge"]["state"], "done", "{st}");
    assert_eq!(mtimes(&root.join("s1/out")), outs[0]);
    assert_eq!(mtimes(&root.join("s3/out")), outs[2]);
    check_export(&root.join("export"), &[&root.join("s1"), &root.join("s2"), &root.join("s3")]);
}
