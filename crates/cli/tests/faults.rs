//! The CLI under faults and careless input, on small synthetic streets: output that cannot be
//! written fails the run and leaves the previous one, a dense map with an absurd header is one
//! frame's warning, settings out of range name their key and line, `--jobs` beyond the machine,
//! export of a street partly out of reach, and the label server's propagation in metres once a
//! road is labelled on a `camera_height` project (the same bytes as the CLI's).
use planeforge_core::synth::{self, NoisePreset, SynthConfig};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::Duration;

fn planeforge() -> Command {
    Command::new(env!("CARGO_BIN_EXE_planeforge"))
}

fn run(cmd: &mut Command) -> Output {
    cmd.output().expect("run planeforge")
}

fn text(o: &Output) -> String {
    format!("{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr))
}

fn street(dir: &Path, frames: usize, keyframe_every: usize) {
    let config = SynthConfig {
        seed: 5,
        frames,
        width: 192,
        height: 108,
        noise: NoisePreset::Colmap,
        keyframe_every,
        shadows: false,
        ..SynthConfig::default()
    };
    synth::generate(&config, dir, &mut |_| {}).expect("synthetic street");
}

/// Every file under `dir` with its bytes, in path order.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let files = walkdir::WalkDir::new(dir).sort_by_file_name().into_iter().map(Result::unwrap);
    files
        .filter(|e| e.file_type().is_file())
        .map(|e| (e.path().strip_prefix(dir).unwrap().to_path_buf(), std::fs::read(e.path()).unwrap()))
        .collect()
}

fn chmod(path: &Path, mode: u32) {
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(path, std::fs::Permissions::from_mode(mode)).unwrap();
}

#[test]
fn unwritable_output_fails_naming_the_frames_and_keeps_the_previous_run() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("street");
    street(&dir, 12, 5);
    let first = run(planeforge().arg("propagate").arg(&dir));
    assert!(first.status.success(), "{}", text(&first));
    let before = snapshot(&dir.join("out"));
    let mut sizes: Vec<usize> = before.iter().map(|(_, b)| b.len()).collect();
    sizes.sort_unstable();

    // A full disk, as a limit on file size: nothing can be written, or about half the files.
    for limit in [64, sizes[sizes.len() / 2] as u64] {
        let mut cmd = planeforge();
        cmd.arg("propagate").arg(&dir).args(["--set", "propagate.ahead=3"]);
        // SAFETY: only async-signal-safe calls between fork and exec.
        unsafe {
            cmd.pre_exec(move || {
                libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
                let r = libc::rlimit { rlim_cur: limit, rlim_max: limit };
                if libc::setrlimit(libc::RLIMIT_FSIZE, &r) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let o = run(&mut cmd);
        let t = text(&o);
        assert!(!o.status.success(), "limit {limit}: exit 0\n{t}");
        assert!(t.contains("frame(s) could not be written (0000"), "limit {limit}: {t}");
        assert!(t.contains("previous output is left as it was"), "limit {limit}: {t}");
        assert!(snapshot(&dir.join("out")) == before, "limit {limit}: out/ changed");
    }

    // A read-only out/: as an unprivileged user when the tests run as root (root ignores modes).
    chmod(tmp.path(), 0o755);
    chmod(&dir.join("out"), 0o555);
    let mut cmd = planeforge();
    cmd.arg("propagate").arg(&dir).args(["--set", "propagate.ahead=3"]);
    if unsafe { libc::geteuid() } == 0 {
        // SAFETY: only async-signal-safe calls between fork and exec.
        unsafe {
            cmd.pre_exec(|| {
                if libc::setgid(65534) != 0 || libc::setuid(65534) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
    }
    let o = run(&mut cmd);
    chmod(&dir.join("out"), 0o755);
    let t = text(&o);
    assert!(!o.status.success(), "read-only out/: exit 0\n{t}");
    assert!(t.contains("could not be written") && t.contains("000000") && t.contains("ermission denied"), "{t}");
    assert!(snapshot(&dir.join("out")) == before, "read-only out/ changed");
}

#[test]
fn an_absurd_dense_map_header_is_one_frames_warning() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    street(dir, 12, 5);
    // The header claims 100000×100000 and the (sparse) file is exactly that long.
    let path = dir.join("colmap/stereo/depth_maps/000003.png.geometric.bin");
    let header = b"100000&100000&1&";
    std::fs::write(&path, header).unwrap();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&path)
        .unwrap()
        .set_len(header.len() as u64 + 4 * 100_000 * 100_000)
        .unwrap();
    let o = run(planeforge().arg("propagate").arg(dir));
    std::fs::remove_file(&path).unwrap();
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("warning: 000003.png") && t.contains("100000×100000"), "{t}");
    assert!(t.contains("11 of 12 frame(s) written"), "{t}");
    let record: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("out/run.json")).unwrap()).unwrap();
    assert_eq!(record["frames"]["000003"]["state"], "skipped");
    assert_eq!(record["frames"]["000004"]["state"], "written");
}

#[test]
fn settings_out_of_range_name_key_and_line_and_jobs_are_clamped() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    street(dir, 6, 5);
    let config = dir.join("planeforge.toml");
    let original = std::fs::read_to_string(&config).unwrap();
    for (edit, key) in [
        ("max_depth_m = nan", "[fit] max_depth_m"),
        ("ransac_iterations = 0", "[fit] ransac_iterations"),
        ("normal_cos_min = 2.0", "[fit] normal_cos_min"),
        ("max_dpeth_m = 40.0", "max_dpeth_m"),
    ] {
        // The key's own line replaced, or a line added under [fit] for a key the file lacks.
        let name = edit.split(' ').next().unwrap();
        let lines: Vec<&str> = original.lines().collect();
        let fit = lines.iter().position(|l| *l == "[fit]").unwrap();
        let mut edited: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        match (fit..lines.len()).find(|&i| lines[i].starts_with(&format!("{name} = "))) {
            Some(i) => edited[i] = edit.to_string(),
            None => edited.insert(fit + 1, edit.to_string()),
        }
        let text_in = edited.join("\n");
        let line = text_in.lines().position(|l| l == edit).unwrap() + 1;
        std::fs::write(&config, &text_in).unwrap();
        let o = run(planeforge().arg("propagate").arg(dir));
        let t = text(&o);
        assert!(!o.status.success(), "{edit}: exit 0\n{t}");
        assert!(t.contains(key) && t.contains(&format!("line {line}")), "{edit}: {t}");
        assert!(!dir.join("out/run.json").exists());
    }
    std::fs::write(&config, &original).unwrap();
    let o = run(planeforge().arg("propagate").arg(dir).args(["--set", "scale.factor=1e-300"]));
    assert!(!o.status.success() && text(&o).contains("override scale.factor"), "{}", text(&o));
    let o = run(planeforge()
        .arg("export")
        .arg(dir)
        .args(["--format", "labelme", "--out"])
        .arg(dir.join("x"))
        .args(["--set", "propagate.normal_max_deg=-1"]));
    assert!(!o.status.success() && text(&o).contains("override propagate.normal_max_deg"), "{}", text(&o));

    let o = run(planeforge().arg("propagate").arg(dir).args(["--jobs", "0"]));
    assert!(!o.status.success() && text(&o).contains("--jobs 0"), "{}", text(&o));
    let o = run(planeforge().arg("propagate").arg(dir).args(["--jobs", "5000"]));
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("--jobs 5000 is more than"), "{t}");
}

#[test]
fn export_leaves_out_frames_out_of_reach_and_refuses_missing_ones() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("street");
    // Key frames 0 and 10 of 20: with 5 ahead and 4 behind, frames 16..19 are out of reach.
    street(&dir, 20, 10);
    let o = run(planeforge().arg("propagate").arg(&dir));
    assert!(o.status.success() && text(&o).contains("4 out of reach"), "{}", text(&o));
    let export = |out: &str| {
        run(planeforge()
            .arg("export")
            .arg(&dir)
            .args(["--format", "labelme", "--json", "--out"])
            .arg(tmp.path().join(out)))
    };
    let o = export("a");
    assert!(o.status.success(), "{}", text(&o));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["frames"], 16);
    assert_eq!(report["skipped_out_of_reach"], 4);
    assert_eq!(report["skipped_missing"], 0);
    // A frame the run wrote whose file went missing is an error naming it.
    std::fs::remove_file(dir.join("out/segmentation/000012.png")).unwrap();
    let o = export("b");
    let t = text(&o);
    assert!(!o.status.success() && t.contains("000012.png") && t.contains("--skip-missing"), "{t}");
}

/// One request to the label server; (status, body).
fn http(addr: SocketAddr, method: &str, path: &str, token: &str, body: &[u8]) -> (u16, Vec<u8>) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(120))).unwrap();
    let head = format!(
        "{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Type: application/json\r\n\
         X-Planeforge-Token: {token}\r\nContent-Length: {}\r\n\r\n",
        body.len()
    );
    s.write_all(head.as_bytes()).unwrap();
    s.write_all(body).unwrap();
    let mut raw = Vec::new();
    s.read_to_end(&mut raw).unwrap();
    let split = raw.windows(4).position(|w| w == b"\r\n\r\n").unwrap();
    let status = String::from_utf8_lossy(&raw[..split]).split(' ').nth(1).unwrap().parse().unwrap();
    let head = String::from_utf8_lossy(&raw[..split]).to_ascii_lowercase();
    let mut body = raw[split + 4..].to_vec();
    if head.contains("transfer-encoding: chunked") {
        let mut out = Vec::new();
        let mut b = &body[..];
        while let Some(eol) = b.windows(2).position(|w| w == b"\r\n") {
            let n = usize::from_str_radix(String::from_utf8_lossy(&b[..eol]).trim(), 16).unwrap_or(0);
            if n == 0 {
                break;
            }
            out.extend_from_slice(&b[eol + 2..eol + 2 + n]);
            b = &b[eol + 4 + n..];
        }
        body = out;
    }
    (status, body)
}

/// `planeforge label` as a child; killed when dropped.
struct Label(std::process::Child);

impl Drop for Label {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn label_server_propagates_in_metres_once_a_road_is_labelled() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    street(dir, 12, 10);
    let config = dir.join("planeforge.toml");
    let toml = std::fs::read_to_string(&config).unwrap();
    let toml: String = toml
        .lines()
        .map(|l| if l.starts_with("factor = ") { "camera_height = 1.6".to_string() } else { l.to_string() })
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::write(&config, toml).unwrap();
    // No key frame yet: the road that sets the scale is labelled through the server.
    let road = std::fs::read(dir.join("labels/000000.json")).unwrap();
    std::fs::remove_dir_all(dir.join("labels")).unwrap();
    std::fs::create_dir_all(dir.join("labels")).unwrap();

    let mut child = planeforge()
        .arg("label")
        .arg(dir)
        .args(["--port", "0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let lines = BufReader::new(child.stdout.take().unwrap());
    let _server = Label(child);
    let (mut addr, mut token) = (None, None);
    for line in lines.lines() {
        let line = line.unwrap();
        if let Some(url) = line.split("http://").nth(1) {
            addr = url.split('/').next().and_then(|a| a.parse::<SocketAddr>().ok());
        }
        if let Some(t) = line.split("X-Planeforge-Token): ").nth(1) {
            token = Some(t.trim().to_string());
            break;
        }
    }
    let (addr, token) = (addr.expect("address"), token.expect("token"));
    let info =
        |addr| serde_json::from_slice::<serde_json::Value>(&http(addr, "GET", "/api/project", "", b"").1).unwrap();
    assert!(info(addr)["metres_per_unit"].is_null(), "{}", info(addr));

    let (status, body) = http(addr, "PUT", "/api/frames/000000/labels", &token, &road);
    assert_eq!(status, 200, "{}", String::from_utf8_lossy(&body));
    let mpu = info(addr)["metres_per_unit"].as_f64().expect("scale resolved after the road was saved");
    assert!((mpu - 1.0).abs() > 1e-3, "{mpu}");
    let (status, body) = http(addr, "POST", "/api/frames/000000/propagate", &token, b"");
    assert_eq!(status, 200, "{}", String::from_utf8_lossy(&body));
    let answer: serde_json::Value = serde_json::from_slice(&body).unwrap();
    assert_eq!(answer["metres_per_unit"].as_f64(), Some(mpu));
    let targets: Vec<String> =
        answer["targets"].as_array().unwrap().iter().map(|t| t.as_str().unwrap().to_string()).collect();
    assert_eq!(targets.len(), 6);

    // The CLI on the same labels, into another folder: the same bytes.
    let cli_out = tmp.path().join("cli-out");
    let o = run(planeforge()
        .arg("propagate")
        .arg(dir)
        .args(["--json", "--frames"])
        .arg(format!("{}..{}", targets[0], targets[targets.len() - 1]))
        .arg("--out")
        .arg(&cli_out));
    assert!(o.status.success(), "{}", text(&o));
    let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(summary["metres_per_unit"].as_f64(), Some(mpu));
    for stem in &targets {
        for file in [format!("segmentation/{stem}.png"), format!("planes/{stem}.json")] {
            let a = std::fs::read(dir.join("out").join(&file)).unwrap();
            let b = std::fs::read(cli_out.join(&file)).unwrap();
            assert!(a == b, "{file} differs between the server and the CLI");
        }
    }
}
