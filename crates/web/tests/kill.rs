//! Killing the server while it saves: the label file is always one whole version, old or new.
//!
//! The server runs as a child process (this same executable, told by the environment to serve) and
//! is sent SIGKILL while several large saves of distinct versions are in flight. After each kill the
//! file on disk must parse and equal one of the versions sent, and a version the server confirmed
//! must not be rolled back. The kill counts as landing inside a save when the atomic write's temp
//! file is left behind; rounds go on until that has happened a few times.
//!
//! `harness = false`: the child mode needs no test of its own, and every step runs under a deadline
//! (a watchdog ends the whole run; the child exits when its stdin closes, so nothing outlives it).
mod common;
use planeforge_core::labels::{LabelFile, Shape};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};

const NAME: &str = "killed_during_save_leaves_old_or_new_file";
const CHILD_ENV: &str = "PLANEFORGE_WEB_KILL_CHILD";
const STEM: &str = "000001";
/// Saves sent at once in a round.
const SAVES: usize = 6;
/// Rounds that must end with the kill inside a save, and the most rounds tried to get them.
const WANT_INTERRUPTED: usize = 3;
const MAX_ROUNDS: usize = 40;
/// Every kind of kill moment is tried at least twice.
const MIN_ROUNDS: usize = 6;
/// The whole run, child starts and all, ends here.
const DEADLINE: Duration = Duration::from_secs(120);

fn main() {
    if let Some(project) = std::env::var_os(CHILD_ENV) {
        serve_until_stdin_closes(Path::new(&project));
        return;
    }
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().any(|a| a == "--list") {
        println!("{NAME}: test");
        return;
    }
    let filters: Vec<&String> = args.iter().filter(|a| !a.starts_with('-')).collect();
    if !filters.is_empty() && !filters.iter().any(|f| NAME.contains(f.as_str())) {
        println!("running 0 tests");
        return;
    }
    std::thread::spawn(|| {
        std::thread::sleep(DEADLINE);
        eprintln!("{NAME}: still running after {DEADLINE:?}; giving up");
        std::process::exit(2);
    });
    println!("running 1 test");
    let t = Instant::now();
    killed_during_save_leaves_old_or_new_file();
    println!("test {NAME} ... ok ({:.1} s)", t.elapsed().as_secs_f64());
}

/// Child mode: serve the project on a free port, print it, and exit when the parent goes away.
fn serve_until_stdin_closes(project: &Path) {
    std::thread::spawn(|| {
        let mut sink = [0u8; 64];
        while matches!(std::io::stdin().read(&mut sink), Ok(n) if n > 0) {}
        std::process::exit(0);
    });
    let p = planeforge_web::open(project, &planeforge_core::project::Overrides::none()).expect("open project");
    let token = p.token().to_string();
    let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().expect("runtime");
    rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.expect("bind");
        println!("PORT {} {token}", listener.local_addr().expect("addr").port());
        std::io::stdout().flush().expect("stdout");
        planeforge_web::serve(p, listener, std::future::pending()).await.expect("serve");
    });
}

/// The server child, killed (SIGKILL) and reaped when dropped.
struct Server {
    child: Child,
    addr: SocketAddr,
    token: String,
}

impl Server {
    fn start(project: &Path) -> Server {
        let mut child = Command::new(std::env::current_exe().expect("own executable"))
            .env(CHILD_ENV, project)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .expect("start the server child");
        let stdout = child.stdout.take().expect("child stdout");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stdout).lines() {
                let Ok(line) = line else { break };
                if let Some(p) = line.trim().strip_prefix("PORT ") {
                    let (port, token) = p.split_once(' ').unwrap_or((p, ""));
                    let _ = tx.send(port.parse::<u16>().ok().map(|port| (port, token.to_string())));
                }
            }
        });
        let (port, token) = match rx.recv_timeout(Duration::from_secs(30)) {
            Ok(Some(p)) => p,
            other => {
                let _ = child.kill();
                let _ = child.wait();
                panic!("the server child did not report its port: {other:?}");
            }
        };
        Server { child, addr: SocketAddr::from(([127, 0, 0, 1], port)), token }
    }

    fn kill(mut self) {
        self.child.kill().expect("SIGKILL the server");
        self.child.wait().expect("reap the server");
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Version `v` of the label file: its shapes carry `v` in their label and it has its own size
/// (about 1–2 MB of JSON in the request, several on disk), so a torn write cannot pass for it.
fn version(v: usize) -> LabelFile {
    let mut f = LabelFile::new("../colmap/images/000001.png", common::WIDTH as u32, common::HEIGHT as u32);
    let shapes = 1200 + 97 * (v % 11);
    for k in 0..shapes {
        let pts = (0..40)
            .map(|j| {
                let a = j as f64 * std::f64::consts::TAU / 40.0;
                [((k % 150) as f64 + 9.0 * a.cos() + 0.25 * v as f64).clamp(0.0, 191.0), 60.0 + 9.0 * a.sin()]
            })
            .map(|[x, y]| [(x * 100.0).round() / 100.0, (y * 100.0).round() / 100.0])
            .collect();
        f.shapes.push(Shape::region(&format!("v{v}"), 1 + (k % 5) as u32, pts));
    }
    f
}

/// One unconditional PUT; Some(status) when an answer came back.
fn put(addr: SocketAddr, token: &str, body: &[u8]) -> Option<u16> {
    let mut s = TcpStream::connect_timeout(&addr, Duration::from_secs(5)).ok()?;
    s.set_write_timeout(Some(Duration::from_secs(20))).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(20))).ok()?;
    let head = format!(
        "PUT /api/frames/{STEM}/labels HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Type: application/json\r\nX-Planeforge-Token: {token}\r\nContent-Length: {}\r\n\r\n",
        body.len()
    );
    s.write_all(head.as_bytes()).ok()?;
    s.write_all(body).ok()?;
    let mut answer = Vec::new();
    let _ = s.read_to_end(&mut answer);
    let line = String::from_utf8_lossy(&answer[..answer.len().min(32)]).into_owned();
    line.split(' ').nth(1).and_then(|c| c.parse().ok())
}

/// The atomic write's temp files left in the labels folder.
fn temp_files(labels: &Path) -> Vec<PathBuf> {
    std::fs::read_dir(labels)
        .map(|d| d.filter_map(|e| e.ok()).map(|e| e.path()).collect::<Vec<_>>())
        .unwrap_or_default()
        .into_iter()
        .filter(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with(&format!(".{STEM}.json.tmp"))))
        .collect()
}

/// Polls `cond` until it holds; fails the round after 30 s.
fn wait_for(round: usize, what: &str, cond: impl Fn() -> bool) {
    let t = Instant::now();
    while !cond() {
        assert!(t.elapsed() < Duration::from_secs(30), "round {round}: waited 30 s for {what}");
        std::thread::sleep(Duration::from_micros(100));
    }
}

/// Which version the file on disk is; panics when it is none of them whole.
fn version_on_disk(path: &Path, versions: &[(usize, LabelFile)], round: usize) -> usize {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("round {round}: reading {}: {e}", path.display()));
    let file: LabelFile = serde_json::from_slice(&bytes)
        .unwrap_or_else(|e| panic!("round {round}: torn label file ({} bytes): {e}", bytes.len()));
    let tag = file.shapes.first().map(|s| s.label.clone()).unwrap_or_default();
    let v: usize = tag
        .strip_prefix('v')
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("round {round}: unexpected first label {tag:?}"));
    let (_, expected) =
        versions.iter().find(|(w, _)| *w == v).unwrap_or_else(|| panic!("round {round}: version {v} was never sent"));
    assert!(file == *expected, "round {round}: the file claims version {v} but differs from it");
    v
}

fn killed_during_save_leaves_old_or_new_file() {
    let dir = tempfile::tempdir().expect("temp dir");
    common::street(dir.path(), 2);
    let labels = dir.path().join("labels");
    let path = labels.join(format!("{STEM}.json"));
    let mut versions: Vec<(usize, LabelFile)> = Vec::new();
    // The version on disk before each round (None: no file yet).
    let mut old: Option<usize> = None;
    let mut interrupted = 0;
    let mut confirmed_total = 0;
    let mut rounds = 0;
    let (mut kept_old, mut took_new) = (0, 0);
    while (interrupted < WANT_INTERRUPTED || rounds < MIN_ROUNDS) && rounds < MAX_ROUNDS {
        let round = rounds;
        rounds += 1;
        let server = Server::start(dir.path());
        // A restarted server serves exactly what is on disk.
        if let Some(v) = old {
            let r = common::get(server.addr, &format!("/api/frames/{STEM}/labels"));
            assert_eq!(r.status, 200, "round {round}: reading the labels back");
            let file: LabelFile = serde_json::from_slice(&r.body).expect("served label file");
            assert_eq!(file.shapes[0].label, format!("v{v}"), "round {round}: served labels differ from the disk");
        }
        let before = std::fs::metadata(&path).ok().and_then(|m| m.modified().ok());
        let mut senders = Vec::new();
        let finished = Arc::new(AtomicUsize::new(0));
        let (done_tx, done_rx) = mpsc::channel();
        for k in 0..SAVES {
            let v = 1 + round * SAVES + k;
            let file = version(v);
            let body = serde_json::to_vec(&file).expect("serialise");
            assert!(body.len() < planeforge_web::MAX_BODY_BYTES, "version {v} is {} bytes", body.len());
            versions.push((v, file));
            let (addr, tx, finished) = (server.addr, done_tx.clone(), finished.clone());
            let token = server.token.clone();
            senders.push(std::thread::spawn(move || {
                let status = put(addr, &token, &body);
                finished.fetch_add(1, Ordering::SeqCst);
                let _ = tx.send((v, status));
            }));
        }
        drop(done_tx);
        // Where the kill lands, by round: as soon as the first write's temp file appears (the old
        // version is on disk), or once the file was replaced and then while a later save is being
        // written, or a few milliseconds after the first replacement (between saves).
        // Temp files are named per writer: `.<name>.tmp-<pid>-<thread>-<n>`.
        let prefix = format!(".{STEM}.json.tmp-{}-", server.child.id());
        let tmp_exists = || {
            temp_files(&labels).iter().any(|p| p.file_name().is_some_and(|n| n.to_string_lossy().starts_with(&prefix)))
        };
        let all_done = || finished.load(Ordering::SeqCst) == SAVES;
        let replaced = || std::fs::metadata(&path).ok().and_then(|m| m.modified().ok()) != before;
        match round % 3 {
            0 => wait_for(round, "a save to start writing", || tmp_exists() || all_done()),
            1 => {
                wait_for(round, "a save to reach the disk", replaced);
                wait_for(round, "a second save to start writing", || tmp_exists() || all_done());
            }
            _ => {
                wait_for(round, "a save to be answered", || finished.load(Ordering::SeqCst) > 0);
                std::thread::sleep(Duration::from_millis((round % 5) as u64 * 2));
            }
        }
        server.kill();
        let left = temp_files(&labels);
        if !left.is_empty() {
            interrupted += 1;
        }
        for s in senders {
            s.join().expect("sender thread");
        }
        let confirmed: Vec<usize> = done_rx.try_iter().filter(|(_, s)| *s == Some(200)).map(|(v, _)| v).collect();
        confirmed_total += confirmed.len();
        // Before the first save ever finished there is no file at all, which is the old state too.
        let now = (old.is_some() || path.exists()).then(|| version_on_disk(&path, &versions, round));
        let this_round = 1 + round * SAVES..1 + (round + 1) * SAVES;
        let new = now.is_some_and(|v| this_round.contains(&v));
        assert!(
            new || now == old,
            "round {round}: version {now:?} is neither the old one ({old:?}) nor one of this round's"
        );
        if !confirmed.is_empty() {
            assert!(new, "round {round}: saves {confirmed:?} were confirmed, yet the file is {now:?}");
        }
        if new {
            took_new += 1;
        } else {
            kept_old += 1;
        }
        for p in left {
            // Cleared so that the next round's count starts afresh.
            std::fs::remove_file(&p).expect("remove temp file");
        }
        old = now;
    }
    eprintln!(
        "{NAME}: {rounds} round(s), {interrupted} killed inside a write; {kept_old} left the old version, {took_new} a new \
         one; {confirmed_total} save(s) confirmed before a kill"
    );
    assert!(
        interrupted >= WANT_INTERRUPTED,
        "only {interrupted} of {rounds} kills landed inside a write; the test did not exercise a torn save"
    );
}
