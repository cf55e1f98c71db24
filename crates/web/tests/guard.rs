//! The label server as any web page the user opens can reach it: foreign Host (DNS rebinding),
//! cross-origin "simple" requests, missing token or content type are refused and change nothing
//! on disk; a workspace whose images.txt climbs out of images/ is refused; a broken review.json
//! is never overwritten; a save without an edit keeps the file's version; size caps; a client that
//! never finishes its header is disconnected.
mod common;
use common::{get, raw_request, request, serve, street, token};
use planeforge_core::labels::{LabelFile, Shape};
use std::path::{Path, PathBuf};

/// Every file under `dir` with its bytes, in path order.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    let files = walkdir::WalkDir::new(dir).sort_by_file_name().into_iter().map(Result::unwrap);
    files
        .filter(|e| e.file_type().is_file())
        .map(|e| (e.path().to_path_buf(), std::fs::read(e.path()).unwrap()))
        .collect()
}

#[test]
fn foreign_hosts_origins_and_simple_requests_change_nothing() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path(), 6);
    let addr = serve(dir.path());
    // A review state to lose, and a propagated frame.
    assert_eq!(request(addr, "POST", "/api/frames/000000/propagate", &[], b"").status, 200);
    assert_eq!(request(addr, "PUT", "/api/frames/000001/review", &[], br#"{"state":"accepted"}"#).status, 200);
    let before = snapshot(dir.path());
    let host = addr.to_string();
    let tok = token(addr);
    let label = serde_json::to_vec(&LabelFile::new("x.png", 192, 128)).unwrap();
    let evil_host = format!("evil.example:{}", addr.port());
    let attempts: Vec<(&str, &str, Vec<(&str, &str)>, &[u8], u16)> = vec![
        // The cross-origin "simple" request of the issue: text/plain, foreign Origin, no token.
        (
            "POST",
            "/api/frames/000000/propagate",
            vec![("Host", &host), ("Origin", "http://evil.example"), ("Content-Type", "text/plain")],
            b"",
            403,
        ),
        // Same with the server's token guessed right but a foreign Origin.
        (
            "POST",
            "/api/frames/000000/propagate",
            vec![
                ("Host", &host),
                ("Origin", "http://evil.example"),
                ("Content-Type", "application/json"),
                ("X-Planeforge-Token", &tok),
            ],
            b"",
            403,
        ),
        // A form post from a page: no JSON content type.
        (
            "PUT",
            "/api/frames/000001/review",
            vec![("Host", &host), ("Content-Type", "application/x-www-form-urlencoded"), ("X-Planeforge-Token", &tok)],
            br#"{"state":null}"#,
            415,
        ),
        // JSON without the token.
        (
            "PUT",
            "/api/frames/000001/review",
            vec![("Host", &host), ("Content-Type", "application/json")],
            br#"{"state":null}"#,
            403,
        ),
        (
            "PUT",
            "/api/frames/000001/review",
            vec![("Host", &host), ("Content-Type", "application/json"), ("X-Planeforge-Token", "0000")],
            br#"{"state":null}"#,
            403,
        ),
        // DNS rebinding: a foreign name for 127.0.0.1, reads and writes, token and all.
        (
            "PUT",
            "/api/frames/000002/labels",
            vec![("Host", &evil_host), ("Content-Type", "application/json"), ("X-Planeforge-Token", &tok)],
            &label,
            421,
        ),
        (
            "POST",
            "/api/frames/000000/propagate",
            vec![("Host", &evil_host), ("Content-Type", "application/json"), ("X-Planeforge-Token", &tok)],
            b"",
            421,
        ),
        ("GET", "/api/frames/000001/labels", vec![("Host", &evil_host)], b"", 421),
        ("GET", "/", vec![("Host", &evil_host)], b"", 421),
        ("GET", "/api/frames", vec![], b"", 421),
    ];
    for (method, target, headers, body, want) in &attempts {
        let r = raw_request(addr, method, target, headers, body);
        assert_eq!(r.status, *want, "{method} {target} {headers:?}: {}", String::from_utf8_lossy(&r.body));
        assert!(!String::from_utf8_lossy(&r.body).contains(&tok), "the token leaked to {headers:?}");
    }
    assert!(snapshot(dir.path()) == before, "a refused request changed the project");
    // The server's own page carries the token, and its own origin passes.
    let page = String::from_utf8_lossy(&get(addr, "/").body).into_owned();
    assert!(page.contains(&format!(r#"<meta name="planeforge-token" content="{tok}">"#)));
    let origin = format!("http://{host}");
    let ok = request(addr, "PUT", "/api/frames/000001/review", &[("Origin", &origin)], br#"{"state":"rejected"}"#);
    assert_eq!(ok.status, 200, "{}", String::from_utf8_lossy(&ok.body));
    let local = format!("localhost:{}", addr.port());
    assert_eq!(raw_request(addr, "GET", "/api/project", &[("Host", &local)], b"").status, 200);
}

#[test]
fn images_outside_the_workspace_are_not_served() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path(), 2);
    std::fs::write(dir.path().join("secret.txt"), "TOPSECRET-CONTENT").unwrap();
    // A link inside images/ that points out of it.
    let img = dir.path().join("colmap/images/000001.png");
    std::fs::remove_file(&img).unwrap();
    std::os::unix::fs::symlink(dir.path().join("secret.txt"), &img).unwrap();
    let addr = serve(dir.path());
    let r = get(addr, "/api/frames/000001/image");
    assert_eq!(r.status, 403, "{}", String::from_utf8_lossy(&r.body));
    assert!(!String::from_utf8_lossy(&r.body).contains("TOPSECRET"));
    assert_eq!(get(addr, "/api/frames/000000/image").status, 200);

    // images.txt naming a file outside images/: the project does not open.
    let images = dir.path().join("colmap/sparse/images.txt");
    let images = if images.is_file() { images } else { dir.path().join("colmap/sparse/0/images.txt") };
    let text = std::fs::read_to_string(&images).unwrap().replace("000000.png", "../../../../etc/passwd");
    std::fs::write(&images, text).unwrap();
    for bin in ["images.bin", "cameras.bin", "points3D.bin"] {
        let _ = std::fs::remove_file(images.with_file_name(bin));
    }
    let err = planeforge_web::open(dir.path(), &planeforge_core::project::Overrides::none()).err().expect("refused");
    assert!(format!("{err:#}").contains("../../../../etc/passwd"), "{err:#}");
}

#[test]
fn a_broken_review_file_is_never_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path(), 6);
    let addr = serve(dir.path());
    assert_eq!(request(addr, "POST", "/api/frames/000000/propagate", &[], b"").status, 200);
    let broken = "{\"frames\": {\"000001\": \"accepted\",\n  \"000002\": rejected}}\n";
    std::fs::write(dir.path().join("review.json"), broken).unwrap();
    let r = request(addr, "PUT", "/api/frames/000003/review", &[], br#"{"state":"accepted"}"#);
    assert_eq!(r.status, 409);
    let msg = r.json()["error"].as_str().unwrap().to_string();
    assert!(msg.contains("review.json") && msg.contains("line 2"), "{msg}");
    let r = request(addr, "POST", "/api/frames/000000/propagate", &[], b"");
    assert_eq!(r.status, 422, "{}", String::from_utf8_lossy(&r.body));
    assert_eq!(std::fs::read_to_string(dir.path().join("review.json")).unwrap(), broken);
    let info = get(addr, "/api/project").json();
    assert!(info["review_error"].as_str().is_some_and(|e| e.contains("line 2")), "{info}");
}

#[test]
fn a_save_without_an_edit_keeps_the_version() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path(), 2);
    let addr = serve(dir.path());
    // Coordinates with all their digits, as a browser's JSON.stringify writes them.
    let mut file = LabelFile::new("../colmap/images/000001.png", 192, 128);
    let mut x: u64 = 0x9e3779b97f4a7c15;
    for k in 0..40 {
        let pts: Vec<[f64; 2]> = (0..250)
            .map(|_| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                let a = (x >> 11) as f64 / (1u64 << 53) as f64;
                let b = ((x >> 3) % 1_000_003) as f64 / 1_000_003.0;
                [a * 191.0, 60.0 + b * 60.0]
            })
            .collect();
        file.shapes.push(Shape::region("road", 1 + k % 3, pts));
    }
    let body = serde_json::to_vec(&file).unwrap();
    let url = "/api/frames/000001/labels";
    let first = request(addr, "PUT", url, &[], &body);
    assert_eq!(first.status, 200, "{}", String::from_utf8_lossy(&first.body));
    let saved: LabelFile = serde_json::from_slice(&get(addr, url).body).unwrap();
    for (a, b) in saved.shapes.iter().zip(&file.shapes) {
        for (p, q) in a.points.iter().zip(&b.points) {
            assert!(p[0].to_bits() == q[0].to_bits() && p[1].to_bits() == q[1].to_bits(), "{p:?} != {q:?}");
        }
    }
    let tag = first.header("etag").unwrap().to_string();
    let again = request(addr, "PUT", url, &[("If-Match", &tag)], &get(addr, url).body);
    assert_eq!(again.status, 200);
    assert_eq!(again.header("etag"), Some(tag.as_str()), "the version changed without an edit");
}

#[test]
fn label_files_beyond_the_caps_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path(), 2);
    let addr = serve(dir.path());
    let url = "/api/frames/000001/labels";
    // 10 000 small shapes (about 2 MB): refused before any fit.
    let mut many = LabelFile::new("x.png", 192, 128);
    for k in 0..10_000 {
        let (x, y) = ((k % 190) as f64, (k / 190 % 120) as f64);
        many.shapes.push(Shape::region("facade", 1, vec![[x, y], [x + 1.0, y], [x + 1.0, y + 1.0]]));
    }
    let t = std::time::Instant::now();
    let r = request(addr, "PUT", url, &[], &serde_json::to_vec(&many).unwrap());
    assert_eq!(r.status, 422, "{}", String::from_utf8_lossy(&r.body));
    assert!(r.json()["error"].as_str().unwrap().contains("10000 shapes"), "{}", r.json());
    assert!(t.elapsed().as_secs_f64() < 5.0, "{:?}", t.elapsed());
    // 300 planes in one frame: its label map holds 255.
    let mut planes = LabelFile::new("x.png", 192, 128);
    for k in 0..300u32 {
        let x = (k % 190) as f64;
        planes.shapes.push(Shape::region("facade", k + 1, vec![[x, 0.0], [x + 1.0, 0.0], [x, 5.0]]));
    }
    let r = request(addr, "PUT", url, &[], &serde_json::to_vec(&planes).unwrap());
    assert_eq!(r.status, 422, "{}", String::from_utf8_lossy(&r.body));
    assert!(!dir.path().join("labels/000001.json").exists());
}

#[test]
fn a_client_that_never_finishes_its_header_is_disconnected() {
    use std::io::{Read, Write};
    let dir = tempfile::tempdir().unwrap();
    street(dir.path(), 2);
    let addr = serve(dir.path());
    let mut slow = std::net::TcpStream::connect(addr).unwrap();
    slow.write_all(b"GET /api/project HTTP/1.1\r\nHost: ").unwrap();
    slow.set_read_timeout(Some(planeforge_web::HEADER_READ_TIMEOUT * 3)).unwrap();
    let t = std::time::Instant::now();
    let mut buf = Vec::new();
    // The server closes the connection (end of stream or a reset), well before the read timeout.
    let closed = match slow.read_to_end(&mut buf) {
        Ok(_) => true,
        Err(e) => e.kind() != std::io::ErrorKind::WouldBlock && e.kind() != std::io::ErrorKind::TimedOut,
    };
    let took = t.elapsed();
    assert!(closed, "still open after {took:?}");
    assert!(took < planeforge_web::HEADER_READ_TIMEOUT * 2, "closed after {took:?}");
    // The server still answers others.
    assert_eq!(get(addr, "/api/project").status, 200);
}
