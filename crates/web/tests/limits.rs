//! One request must not take the machine: a polygon of a million vertices, or one that crosses
//! every row of the maps thousands of times, is answered within a second and without growing
//! the server's memory by more than 200 MB. Its own test binary, so that the peak memory
//! measured is this test's alone.
mod common;
use common::{request, serve, street};
use std::time::{Duration, Instant};

/// Peak resident memory of this process so far, bytes (Linux `VmHWM`).
fn peak_rss() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    let line = status.lines().find(|l| l.starts_with("VmHWM:")).unwrap();
    line.split_whitespace().nth(1).unwrap().parse::<u64>().unwrap() * 1024
}

fn polygon_json(points: impl Iterator<Item = [f64; 2]>) -> Vec<u8> {
    let pts: Vec<String> = points.map(|[x, y]| format!("[{x},{y}]")).collect();
    format!("{{\"regions\": [[{}]]}}", pts.join(",")).into_bytes()
}

#[test]
fn huge_polygons_are_answered_quickly_in_bounded_memory() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path(), 2);
    let addr = serve(dir.path());
    // A million vertices zigzagging over every row: beyond the body cap.
    let zigzag = |n: usize| (0..n).map(move |i| [(i % 192) as f64 + 0.25, if i % 2 == 0 { 0.0 } else { 127.9 }]);
    let cases = [
        (polygon_json(zigzag(1_000_000)), 413),
        // Within the body cap (400 000 vertices of one-digit numbers, 2.4 MB) but beyond the
        // polygon cap.
        (polygon_json((0..400_000).map(|i| [(i % 10) as f64, (i % 7) as f64])), 422),
        // Just under the polygon cap and crossing every row at each vertex: filled in linear time.
        (polygon_json(zigzag(99_998)), 200),
    ];
    // The bodies are built and the frame's maps read before the baseline: only the server's
    // handling of the requests is measured.
    let small = polygon_json([[10.0, 90.0], [150.0, 90.0], [150.0, 120.0], [10.0, 120.0]].into_iter());
    assert_eq!(request(addr, "POST", "/api/frames/000001/fit", &[], &small).status, 200);
    let base = peak_rss();
    for (body, want) in &cases {
        let t = Instant::now();
        let r = request(addr, "POST", "/api/frames/000001/fit", &[], body);
        let took = t.elapsed();
        assert!(
            r.status == *want || (*want == 200 && r.status == 422),
            "{} bytes: {} {}",
            body.len(),
            r.status,
            String::from_utf8_lossy(&r.body)
        );
        assert!(took < Duration::from_secs(1), "{} bytes answered in {took:?}", body.len());
        let extra = peak_rss().saturating_sub(base);
        assert!(extra < 200 << 20, "{} bytes: {} MB more memory", body.len(), extra >> 20);
    }
}
