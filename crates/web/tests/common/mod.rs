//! Test helpers: a small synthetic street project, a server on 127.0.0.1, and a plain HTTP/1.1
//! client over TcpStream (one request per connection).
#![allow(dead_code)]
use planeforge_core::synth::{self, NoisePreset, SynthConfig};
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::time::Duration;

pub const WIDTH: usize = 192;
pub const HEIGHT: usize = 128;
/// A road pixel of the test street with dense depth around it.
pub const ROAD_SEED: (u32, u32) = (96, 100);

/// A synthetic street of `frames` frames with labels on frames 0 and 4.
pub fn street(dir: &Path, frames: usize) {
    let config = SynthConfig {
        seed: 3,
        frames,
        width: WIDTH,
        height: HEIGHT,
        keyframe_every: 4,
        noise: NoisePreset::parse("colmap").expect("preset"),
        shadows: false,
        ..SynthConfig::default()
    };
    synth::generate(&config, dir, &mut |_| {}).expect("synthetic street");
}

/// Tokens of the servers this test process started, by address: `request` sends them the way the
/// UI does.
static TOKENS: std::sync::Mutex<Vec<(SocketAddr, String)>> = std::sync::Mutex::new(Vec::new());

/// The token of the server at `addr`.
pub fn token(addr: SocketAddr) -> String {
    TOKENS.lock().unwrap().iter().find(|(a, _)| *a == addr).map(|(_, t)| t.clone()).unwrap_or_default()
}

/// Serves `project` on a free port in a background thread; the server lives as long as the test.
pub fn serve(project: &Path) -> SocketAddr {
    let p = planeforge_web::open(project, &planeforge_core::project::Overrides::none()).expect("open project");
    serve_opened(p)
}

/// Serves an opened project on a free port in a background thread.
pub fn serve_opened(p: std::sync::Arc<planeforge_web::Project>) -> SocketAddr {
    let token = p.token().to_string();
    let std_listener = std::net::TcpListener::bind("127.0.0.1:0").expect("bind");
    std_listener.set_nonblocking(true).expect("nonblocking");
    let addr = std_listener.local_addr().expect("addr");
    TOKENS.lock().unwrap().push((addr, token));
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().expect("rt");
        rt.block_on(async move {
            let listener = tokio::net::TcpListener::from_std(std_listener).expect("listener");
            planeforge_web::serve(p, listener, std::future::pending()).await.expect("serve");
        });
    });
    addr
}

pub struct Reply {
    pub status: u16,
    pub headers: Vec<(String, String)>,
    pub body: Vec<u8>,
}

impl Reply {
    pub fn header(&self, name: &str) -> Option<&str> {
        self.headers.iter().find(|(k, _)| k.eq_ignore_ascii_case(name)).map(|(_, v)| v.as_str())
    }
    pub fn json(&self) -> serde_json::Value {
        serde_json::from_slice(&self.body).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&self.body)))
    }
}

/// Sends one request with `target` written verbatim into the request line, as the UI would:
/// `Host` the server's address and, for anything but GET, the server's token and a JSON content
/// type unless `headers` give their own.
pub fn request(addr: SocketAddr, method: &str, target: &str, headers: &[(&str, &str)], body: &[u8]) -> Reply {
    let host = addr.to_string();
    let token = token(addr);
    let given = |name: &str| headers.iter().any(|(k, _)| k.eq_ignore_ascii_case(name));
    let mut all: Vec<(&str, &str)> = vec![("Host", host.as_str())];
    if method != "GET" {
        if !given("X-Planeforge-Token") {
            all.push(("X-Planeforge-Token", token.as_str()));
        }
        if !given("Content-Type") {
            all.push(("Content-Type", "application/json"));
        }
    }
    all.extend_from_slice(headers);
    raw_request(addr, method, target, &all, body)
}

/// Sends one request with exactly these headers (plus `Connection` and `Content-Length`).
pub fn raw_request(addr: SocketAddr, method: &str, target: &str, headers: &[(&str, &str)], body: &[u8]) -> Reply {
    let mut s = TcpStream::connect(addr).expect("connect");
    s.set_read_timeout(Some(Duration::from_secs(60))).ok();
    let mut head = format!("{method} {target} HTTP/1.1\r\nConnection: close\r\n");
    for (k, v) in headers {
        head.push_str(&format!("{k}: {v}\r\n"));
    }
    head.push_str(&format!("Content-Length: {}\r\n\r\n", body.len()));
    s.write_all(head.as_bytes()).expect("write head");
    // The server may answer (413) and close before it has read a large body.
    let _ = s.write_all(body);
    let mut raw = Vec::new();
    let _ = s.read_to_end(&mut raw);
    parse(&raw)
}

fn parse(raw: &[u8]) -> Reply {
    let split = raw.windows(4).position(|w| w == b"\r\n\r\n").expect("response head");
    let head = String::from_utf8_lossy(&raw[..split]).into_owned();
    let mut lines = head.split("\r\n");
    let status: u16 = lines.next().and_then(|l| l.split(' ').nth(1)).and_then(|s| s.parse().ok()).expect("status");
    let headers: Vec<(String, String)> =
        lines.filter_map(|l| l.split_once(':').map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))).collect();
    let mut body = raw[split + 4..].to_vec();
    let chunked =
        headers.iter().any(|(k, v)| k.eq_ignore_ascii_case("transfer-encoding") && v.eq_ignore_ascii_case("chunked"));
    if chunked {
        body = dechunk(&body);
    }
    Reply { status, headers, body }
}

fn dechunk(mut b: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    while let Some(eol) = b.windows(2).position(|w| w == b"\r\n") {
        let n = usize::from_str_radix(String::from_utf8_lossy(&b[..eol]).trim(), 16).unwrap_or(0);
        if n == 0 {
            break;
        }
        out.extend_from_slice(&b[eol + 2..eol + 2 + n]);
        b = &b[eol + 4 + n..];
    }
    out
}

pub fn get(addr: SocketAddr, target: &str) -> Reply {
    request(addr, "GET", target, &[], b"")
}
