//! Killing the server while it saves: the label file is always a whole version, old or new.
mod common;
use planeforge_core::labels::{LabelFile, Shape};
use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpStream};
use std::process::{Command, Stdio};
use std::time::Duration;

const CHILD_ENV: &str = "PLANEFORGE_WEB_KILL_CHILD";

/// In the child process only: serve the project named by the environment until killed.
#[test]
fn serve_for_kill_test() {
    let Ok(project) = std::env::var(CHILD_ENV) else { return };
    let p = planeforge_web::open(std::path::Path::new(&project)).expect("open");
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().expect("rt");
    rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.expect("bind");
        println!("PORT {}", listener.local_addr().expect("addr").port());
        std::io::stdout().flush().ok();
        planeforge_web::serve(p, listener, std::future::pending()).await.expect("serve");
    });
}

/// A label file of `n` polygons, tagged with `version` in every shape's label.
fn version(v: usize, n: usize) -> Vec<u8> {
    let mut f = LabelFile::new("x.png", common::WIDTH as u32, common::HEIGHT as u32);
    for k in 0..n {
        let x = (k % 100) as f64;
        f.shapes.push(Shape::region(&format!("v{v}"), 1 + (k % 5) as u32, vec![[x, 1.0], [x + 5.0, 1.0], [x, 9.0]]));
    }
    serde_json::to_vec(&f).unwrap()
}

#[test]
#[ignore = "hangs waiting on the child server; run by hand with --ignored until fixed"]
fn killed_during_save_leaves_old_or_new_file() {
    if std::env::var(CHILD_ENV).is_ok() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    common::street(dir.path(), 2);
    let exe = std::env::current_exe().unwrap();
    let stem = "000001";
    let path = dir.path().join("labels").join(format!("{stem}.json"));
    let mut written: Vec<usize> = Vec::new();
    for round in 0..6usize {
        let mut child = Command::new(&exe)
            .args(["serve_for_kill_test", "--exact", "--nocapture", "--test-threads=1"])
            .env(CHILD_ENV, dir.path())
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut out = BufReader::new(child.stdout.take().unwrap());
        let mut port = None;
        let mut line = String::new();
        while out.read_line(&mut line).unwrap() > 0 {
            if let Some(p) = line.trim().strip_prefix("PORT ") {
                port = p.parse::<u16>().ok();
                break;
            }
            line.clear();
        }
        let addr = SocketAddr::from(([127, 0, 0, 1], port.expect("child port")));
        // Saves of growing files, without waiting for answers; the kill lands somewhere among them.
        let mut streams = Vec::new();
        for k in 0..8 {
            let v = round * 100 + k;
            let body = version(v, 2000 + 500 * k);
            let mut s = TcpStream::connect(addr).unwrap();
            let head = format!(
                "PUT /api/frames/{stem}/labels HTTP/1.1\r\nHost: x\r\nConnection: close\r\nContent-Length: {}\r\n\r\n",
                body.len()
            );
            let _ = s.write_all(head.as_bytes());
            let _ = s.write_all(&body);
            written.push(v);
            streams.push(s);
        }
        std::thread::sleep(Duration::from_millis(5 + 7 * round as u64));
        child.kill().unwrap();
        child.wait().unwrap();
        drop(streams);
        if path.exists() {
            let bytes = std::fs::read(&path).unwrap();
            let file: LabelFile = serde_json::from_slice(&bytes)
                .unwrap_or_else(|e| panic!("round {round}: torn label file ({} bytes): {e}", bytes.len()));
            let tag = file.shapes[0].label.clone();
            assert!(file.shapes.iter().all(|s| s.label == tag), "round {round}: mixed versions");
            let v: usize = tag[1..].parse().unwrap();
            assert!(written.contains(&v));
            assert_eq!(file.shapes.len(), 2000 + 500 * (v % 100), "round {round}: version {v} incomplete");
        }
    }
}
