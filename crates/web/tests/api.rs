//! The JSON API over a real socket on 127.0.0.1: label round trip, stale writes, traversal,
//! body limit, click-to-fit against ground truth, propagation and review states.
mod common;
use common::{get, request, serve, street};
use planeforge_core::labels::{LabelFile, Shape};
use planeforge_core::project::Overrides;
use planeforge_core::records::GtPlanes;

fn label_with(poly: Vec<[f64; 2]>, class: &str) -> LabelFile {
    let mut f = LabelFile::new("../colmap/images/000001.png", common::WIDTH as u32, common::HEIGHT as u32);
    f.shapes.push(Shape::region(class, 1, poly));
    f
}

fn frame_stem(addr: std::net::SocketAddr, i: usize) -> String {
    let frames = get(addr, "/api/frames").json();
    frames[i]["stem"].as_str().expect("stem").to_string()
}

#[test]
fn put_get_round_trip_and_stale_put_conflicts() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path(), 6);
    let addr = serve(dir.path());
    let stem = frame_stem(addr, 1);
    let url = format!("/api/frames/{stem}/labels");
    // Two tabs load the same (absent) file.
    let first = get(addr, &url);
    assert_eq!(first.status, 200);
    let tag_a = first.header("etag").expect("etag").to_string();
    assert_eq!(first.json()["shapes"].as_array().map(|a| a.len()), Some(0));

    let poly = vec![[10.0, 100.0], [150.0, 100.0], [150.0, 126.0], [10.0, 126.0]];
    let body = serde_json::to_vec(&label_with(poly.clone(), "road")).unwrap();
    let put = request(addr, "PUT", &url, &[("If-Match", &tag_a), ("Content-Type", "application/json")], &body);
    assert_eq!(put.status, 200, "{}", String::from_utf8_lossy(&put.body));
    let tag_b = put.header("etag").expect("etag").to_string();
    assert_ne!(tag_a, tag_b);

    let back = get(addr, &url);
    assert_eq!(back.header("etag"), Some(tag_b.as_str()));
    let file: LabelFile = serde_json::from_slice(&back.body).unwrap();
    assert_eq!(file.shapes.len(), 1);
    assert_eq!(file.shapes[0].points, poly);
    assert_eq!(file.shapes[0].plane(), Some(1));
    assert!(dir.path().join("labels").join(format!("{stem}.json")).is_file());

    // The second tab still holds tag A: its save must not overwrite the first tab's.
    let other = serde_json::to_vec(&label_with(vec![[0.0, 0.0], [5.0, 0.0], [5.0, 5.0]], "facade")).unwrap();
    let stale = request(addr, "PUT", &url, &[("If-Match", &tag_a)], &other);
    assert_eq!(stale.status, 409);
    assert_eq!(stale.header("etag"), Some(tag_b.as_str()));
    let still: LabelFile = serde_json::from_slice(&get(addr, &url).body).unwrap();
    assert_eq!(still.shapes[0].label, "road");

    // The frame is now a key frame in the list.
    let frames = get(addr, "/api/frames").json();
    assert_eq!(frames[1]["state"], "key");
    // And its plane is in the sequence's plane list, next to those of the other key frames.
    let planes = get(addr, "/api/planes").json();
    let mine: Vec<_> = planes
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["frames"].as_array().unwrap().contains(&stem.clone().into()))
        .collect();
    assert_eq!(mine.len(), 1, "{planes}");
    assert_eq!(mine[0]["plane_id"], 1);
    assert!(planes.as_array().unwrap().iter().any(|p| p["frames"].as_array().unwrap().contains(&"000000".into())));
}

#[test]
fn bad_label_json_is_400_with_position() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path(), 2);
    let addr = serve(dir.path());
    let stem = frame_stem(addr, 1);
    let r = request(addr, "PUT", &format!("/api/frames/{stem}/labels"), &[], b"{\"shapes\": [1,");
    assert_eq!(r.status, 400);
    assert!(r.json()["error"].as_str().unwrap().contains("line 1"), "{:?}", r.json());
}

#[test]
fn traversal_attempts_are_404() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path(), 2);
    std::fs::write(dir.path().join("secret.txt"), "TOPSECRET-CONTENT").unwrap();
    let addr = serve(dir.path());
    for target in [
        "/../planeforge.toml",
        "/ui/../planeforge.toml",
        "/ui/..%2f..%2fplaneforge.toml",
        "/%2e%2e/%2e%2e/etc/passwd",
        "/ui/%2e%2e%2fsecret.txt",
        "/api/frames/..%2fsecret.txt/image",
        "/api/frames/%2e%2e/labels",
        "/api/frames/%2Fetc%2Fpasswd/image",
        "//etc/passwd",
        "/etc/passwd",
        "/secret.txt",
        "/planeforge.toml",
        "/api/frames/../../secret.txt",
    ] {
        let r = get(addr, target);
        assert_eq!(r.status, 404, "{target}: {}", String::from_utf8_lossy(&r.body));
        assert!(!String::from_utf8_lossy(&r.body).contains("TOPSECRET"), "{target}");
        assert!(!String::from_utf8_lossy(&r.body).contains("[workspace]"), "{target}");
    }
    // An absolute URL in the request line is not a way out either.
    assert_eq!(get(addr, "http://127.0.0.1/etc/passwd").status, 404);
    // The UI itself is served.
    let index = get(addr, "/");
    assert_eq!(index.status, 200);
    assert!(String::from_utf8_lossy(&index.body).contains("<html"));
}

#[test]
fn oversized_body_is_413() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path(), 2);
    let addr = serve(dir.path());
    let stem = frame_stem(addr, 1);
    let big = vec![b' '; planeforge_web::MAX_BODY_BYTES + 1024];
    let r = request(addr, "PUT", &format!("/api/frames/{stem}/labels"), &[], &big);
    assert_eq!(r.status, 413);
    let r = request(addr, "POST", &format!("/api/frames/{stem}/fit"), &[], &big);
    assert_eq!(r.status, 413);
    assert!(!dir.path().join("labels").join(format!("{stem}.json")).exists());
}

/// Angle between two unit normals, degrees, ignoring orientation.
fn angle_deg(a: [f64; 3], b: [f64; 3]) -> f64 {
    let dot = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).abs().min(1.0);
    dot.acos().to_degrees()
}

#[test]
fn click_to_fit_matches_ground_truth_road() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path(), 2);
    let addr = serve(dir.path());
    let stem = frame_stem(addr, 1);
    let gt: GtPlanes = serde_json::from_slice(&std::fs::read(dir.path().join("gt/planes.json")).unwrap()).unwrap();
    let seg = image::open(dir.path().join(format!("gt/segmentation/{stem}.png"))).unwrap().to_luma16();
    // A road pixel below the centre (the bottom rows have no dense depth, as in COLMAP).
    let (x, y) = common::ROAD_SEED;
    let id = seg.get_pixel(x, y).0[0] as u32;
    assert!(id > 0, "no plane under the seed");
    let plane = gt.planes.iter().find(|p| p.id == id - 1).expect("gt plane");
    let body = serde_json::json!({ "seed": [x as f64 + 0.5, y as f64 + 0.5] }).to_string();
    let r = request(addr, "POST", &format!("/api/frames/{stem}/fit"), &[], body.as_bytes());
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    let a = r.json();
    let n: Vec<f64> = a["plane_world"].as_array().unwrap()[..3].iter().map(|v| v.as_f64().unwrap()).collect();
    let err = angle_deg([n[0], n[1], n[2]], plane.n);
    assert!(err < 2.0, "normal off by {err:.2}° from the {} plane", plane.class);
    assert!(!a["polygons"].as_array().unwrap().is_empty());
    assert!(a["inlier_ratio"].as_f64().unwrap() > 0.5, "{a}");
}

#[test]
fn propagate_updates_states_and_review_sticks() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path(), 6);
    let addr = serve(dir.path());
    let before = get(addr, "/api/frames").json();
    assert_eq!(before[0]["state"], "key");
    assert_eq!(before[1]["state"], "unlabelled");
    let stem0 = before[0]["stem"].as_str().unwrap().to_string();
    let r = request(addr, "POST", &format!("/api/frames/{stem0}/propagate"), &[], b"");
    assert_eq!(r.status, 200, "{}", String::from_utf8_lossy(&r.body));
    assert!(r.json()["frames_written"].as_u64().unwrap() >= 2);
    let after = get(addr, "/api/frames").json();
    let s1 = after[1]["state"].as_str().unwrap();
    assert!(s1 == "propagated" || s1 == "needs_review", "{s1}");
    let stem1 = after[1]["stem"].as_str().unwrap().to_string();
    let q = get(addr, &format!("/api/frames/{stem1}/quality"));
    assert_eq!(q.status, 200);
    assert!(!q.json()["labels"].as_array().unwrap().is_empty());
    let png = get(addr, &format!("/api/frames/{stem1}/overlay.png"));
    assert_eq!(png.status, 200);
    assert_eq!(&png.body[1..4], b"PNG");

    let body = br#"{"state":"rejected"}"#;
    assert_eq!(request(addr, "PUT", &format!("/api/frames/{stem1}/review"), &[], body).status, 200);
    assert_eq!(get(addr, "/api/frames").json()[1]["state"], "rejected");
    let review: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("review.json")).unwrap()).unwrap();
    assert_eq!(review["frames"][&stem1], "rejected");
    let bad = request(addr, "PUT", &format!("/api/frames/{stem1}/review"), &[], br#"{"state":"maybe"}"#);
    assert_eq!(bad.status, 400);
}

#[test]
fn concurrent_puts_from_one_version_let_exactly_one_win() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path(), 3);
    let addr = serve(dir.path());
    let stem = frame_stem(addr, 2);
    let url = format!("/api/frames/{stem}/labels");
    let loaded = get(addr, &url).header("etag").expect("etag").to_string();
    // Eight tabs that all loaded the same version save at once.
    let threads: Vec<_> = (0..8)
        .map(|k| {
            let (url, tag) = (url.clone(), loaded.clone());
            std::thread::spawn(move || {
                let poly = vec![[k as f64, 0.0], [k as f64 + 20.0, 0.0], [k as f64 + 20.0, 20.0]];
                let body = serde_json::to_vec(&label_with(poly, &format!("tab{k}"))).unwrap();
                let r = request(addr, "PUT", &url, &[("If-Match", &tag)], &body);
                (k, r.status, r.header("etag").map(str::to_string))
            })
        })
        .collect();
    let answers: Vec<_> = threads.into_iter().map(|t| t.join().unwrap()).collect();
    let winners: Vec<_> = answers.iter().filter(|a| a.1 == 200).collect();
    assert_eq!(winners.len(), 1, "{answers:?}");
    assert!(answers.iter().all(|a| a.1 == 200 || a.1 == 409), "{answers:?}");
    // Every loser was told the winner's version, and the file is the winner's.
    let (k, _, tag) = winners[0];
    assert!(answers.iter().filter(|a| a.1 == 409).all(|a| a.2 == *tag), "{answers:?}");
    let file: LabelFile = serde_json::from_slice(&get(addr, &url).body).unwrap();
    assert_eq!(file.shapes[0].label, format!("tab{k}"));
}

/// Whether image point (x, y) is inside `poly` (even-odd).
fn inside(poly: &[[f64; 2]], x: f64, y: f64) -> bool {
    let mut inside = false;
    let mut j = poly.len() - 1;
    for i in 0..poly.len() {
        let ([xi, yi], [xj, yj]) = (poly[i], poly[j]);
        if (yi > y) != (yj > y) && x < (xj - xi) * (y - yi) / (yj - yi) + xi {
            inside = !inside;
        }
        j = i;
    }
    inside
}

#[test]
fn click_to_fit_in_halved_maps_keeps_the_plane_and_image_coordinates() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path(), 2);
    let gt: GtPlanes = serde_json::from_slice(&std::fs::read(dir.path().join("gt/planes.json")).unwrap()).unwrap();
    let seg = image::open(dir.path().join("gt/segmentation/000001.png")).unwrap().to_luma16();
    let (x, y) = common::ROAD_SEED;
    let id = seg.get_pixel(x, y).0[0] as u32;
    let plane = gt.planes.iter().find(|p| p.id + 1 == id).expect("gt plane");
    let true_pixels = seg.pixels().filter(|p| p.0[0] as u32 == id).count() as f64;

    let project = planeforge_web::Project::open(dir.path(), &Overrides::none()).unwrap();
    let full = project.fit_seed(1, x as f64 + 0.5, y as f64 + 0.5).unwrap().expect("plane in the full maps");
    // Proposals in maps halved once (96×64 for the 192×128 street), as 1280×720 frames are by default.
    let mut project = planeforge_web::Project::open(dir.path(), &Overrides::none()).unwrap();
    project.proposal_max_pixels = common::WIDTH * common::HEIGHT / 4;
    let maps = project.proposal_maps(1).unwrap().expect("maps");
    assert_eq!((maps.width(), maps.height()), (common::WIDTH / 2, common::HEIGHT / 2));
    let half = project.fit_seed(1, x as f64 + 0.5, y as f64 + 0.5).unwrap().expect("plane in the halved maps");
    let n = |a: &planeforge_web::project::FitAnswer| [a.plane_world[0], a.plane_world[1], a.plane_world[2]];
    let err = angle_deg(n(&half), plane.n);
    assert!(err < 2.0, "halved maps: normal off by {err:.2}°");
    // The outline is in image pixels: it holds the seed, and its area matches the full-resolution one.
    assert!(half.polygons.iter().any(|p| inside(p, x as f64 + 0.5, y as f64 + 0.5)), "seed outside the outline");
    let ratio = half.pixels as f64 / full.pixels as f64;
    assert!((0.85..1.15).contains(&ratio), "area {} vs {} image pixels in the full maps", half.pixels, full.pixels);
    assert!(half.pixels as f64 <= 1.1 * true_pixels, "{} pixels grown, the road has {true_pixels}", half.pixels);
}
