//! The assisted-labelling routes on the small synthetic street: click-to-fit refined at image
//! edges and its clicks, proposals that respect the labels, brush strokes, saved fits, outlines of
//! propagated planes, thumbnails, depth values and which overlays a project has.
mod common;
use common::{get, request, serve, street};
use planeforge_core::labels::raster::{labelled_planes, rasterise, LabelledPlane, Mask};
use planeforge_core::labels::LabelFile;
use serde_json::{json, Value};

fn post(addr: std::net::SocketAddr, url: &str, body: &Value) -> Value {
    let r = request(addr, "POST", url, &[("Content-Type", "application/json")], body.to_string().as_bytes());
    assert_eq!(r.status, 200, "{url}: {}", String::from_utf8_lossy(&r.body));
    r.json()
}

fn rings(v: &Value) -> Vec<Vec<[f64; 2]>> {
    v.as_array()
        .map(|a| {
            a.iter()
                .map(|ring| {
                    ring.as_array().unwrap().iter().map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()]).collect()
                })
                .collect()
        })
        .unwrap_or_default()
}

/// The answer's region (polygons minus holes) at image resolution.
fn mask_of(a: &Value) -> Mask {
    let lp =
        LabelledPlane { plane_id: 0, class: String::new(), regions: rings(&a["polygons"]), holes: rings(&a["holes"]) };
    let (w, h) = (common::WIDTH, common::HEIGHT);
    rasterise(&lp, w as u32, h as u32, w, h)
}

fn gt_mask(dir: &std::path::Path, stem: &str, x: u32, y: u32) -> Mask {
    let seg = image::open(dir.join(format!("gt/segmentation/{stem}.png"))).unwrap().to_luma16();
    let id = seg.get_pixel(x, y).0[0];
    let mut m = Mask::new(seg.width() as usize, seg.height() as usize);
    for (c, r, p) in seg.enumerate_pixels() {
        m.set(r as usize, c as usize, p.0[0] == id);
    }
    m
}

fn iou(a: &Mask, b: &Mask) -> f64 {
    let i = a.data.iter().zip(&b.data).filter(|(x, y)| **x && **y).count();
    let u = a.data.iter().zip(&b.data).filter(|(x, y)| **x || **y).count();
    i as f64 / u.max(1) as f64
}

#[test]
fn click_to_fit_is_refined_outlined_and_takes_clicks() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path(), 2);
    let addr = serve(dir.path());
    let url = "/api/frames/000001/fit";
    let (x, y) = common::ROAD_SEED;
    let seed = [x as f64 + 0.5, y as f64 + 0.5];
    let raw = post(addr, url, &json!({ "seed": seed, "refine": false }));
    let refined = post(addr, url, &json!({ "seed": seed }));
    let truth = gt_mask(dir.path(), "000001", x, y);
    let (iou_raw, iou_refined) = (iou(&mask_of(&raw), &truth), iou(&mask_of(&refined), &truth));
    eprintln!("road IoU with the ground truth: depth only {iou_raw:.3}, refined at image edges {iou_refined:.3}");
    assert!(iou_refined >= iou_raw - 0.005, "refinement lost: {iou_raw:.3} → {iou_refined:.3}");
    assert!(iou_refined > 0.8, "{iou_refined:.3}");
    for p in rings(&refined["polygons"]) {
        assert!(p.len() <= 200, "{} vertices", p.len());
    }
    assert_eq!(refined["suggested_class"], "road");
    // A negative click takes the part around it away and says how much; an off-plane positive
    // click adds nothing.
    let cut = post(addr, url, &json!({ "seed": seed, "negative": [[seed[0] - 30.0, seed[1]]] }));
    assert!(cut["pixels"].as_u64() < refined["pixels"].as_u64(), "{} vs {}", cut["pixels"], refined["pixels"]);
    assert_eq!(cut["clicks"][0]["positive"], false);
    assert!(cut["clicks"][0]["pixels"].as_u64().unwrap() > 0);
    let facade = post(addr, url, &json!({ "seed": seed, "positive": [[165.5, 30.5]] }));
    assert_eq!(facade["clicks"][0]["off_plane"], true, "{}", facade["clicks"]);
    assert_eq!(facade["pixels"], refined["pixels"]);
    let too_many = json!({ "seed": seed, "positive": vec![[1.0, 1.0]; 65] });
    let r = request(addr, "POST", url, &[("Content-Type", "application/json")], too_many.to_string().as_bytes());
    assert_eq!(r.status, 422);
}

#[test]
fn proposals_skip_labelled_pixels_and_join_the_labelled_plane() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path(), 2);
    let addr = serve(dir.path());
    let file: LabelFile =
        serde_json::from_slice(&std::fs::read(dir.path().join("labels/000000.json")).unwrap()).unwrap();
    let planes = labelled_planes(&file);
    let road = planes.iter().find(|p| p.class == "road").expect("a road plane").clone();
    // The road labelled only in its lower half: the rest of it is proposed, as the road.
    let cut_y = common::HEIGHT as f64 * 0.75;
    let lower: Vec<Vec<[f64; 2]>> =
        road.regions.iter().map(|r| r.iter().map(|p| [p[0], p[1].max(cut_y)]).collect()).collect();
    let sent = json!([{ "plane_id": road.plane_id, "class": "road", "regions": lower, "holes": road.holes }]);
    let a = post(addr, "/api/frames/000000/propose", &json!({ "max_planes": 8, "planes": sent }));
    let list = a["planes"].as_array().unwrap();
    assert!(!list.is_empty());
    let labelled = rasterise(
        &LabelledPlane { plane_id: road.plane_id, class: "road".into(), regions: lower, holes: road.holes.clone() },
        common::WIDTH as u32,
        common::HEIGHT as u32,
        common::WIDTH,
        common::HEIGHT,
    );
    for p in list {
        let m = mask_of(p);
        let both = m.data.iter().zip(&labelled.data).filter(|(x, y)| **x && **y).count();
        assert!(both as f64 <= 0.03 * m.count() as f64, "a proposal covers {both} labelled pixels of {}", m.count());
    }
    let joined: Vec<&Value> = list.iter().filter(|p| p["merge_into"] == road.plane_id).collect();
    assert!(
        !joined.is_empty(),
        "no proposal continues the road: {:?}",
        list.iter().map(|p| (&p["suggested_class"], &p["pixels"])).collect::<Vec<_>>()
    );
    assert!(joined.iter().all(|p| p["suggested_class"] == "road"));
    // Without labels the road itself comes back, as a new plane.
    let bare = post(addr, "/api/frames/000000/propose", &json!({ "max_planes": 8 }));
    assert!(bare["planes"].as_array().unwrap().iter().all(|p| p.get("merge_into").is_none()));
}

#[test]
fn brush_strokes_paint_and_erase_a_plane() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path(), 2);
    let addr = serve(dir.path());
    let url = "/api/frames/000001/paint";
    let line = json!({ "strokes": [{ "points": [[20.0, 20.0], [100.0, 20.0]], "radius": 5.0 }] });
    let a = post(addr, url, &line);
    let px = a["pixels"].as_u64().unwrap() as f64;
    let want = 80.0 * 10.0 + std::f64::consts::PI * 25.0;
    assert!((px - want).abs() < 0.05 * want, "{px} pixels, a 10 px wide 80 px stroke covers {want:.0}");
    assert_eq!(a["regions"].as_array().unwrap().len(), 1);
    let erase = json!({ "regions": a["regions"], "strokes": [{ "points": [[60.0, 10.0], [60.0, 30.0]], "radius": 3.0, "erase": true }] });
    let b = post(addr, url, &erase);
    assert_eq!(b["regions"].as_array().unwrap().len(), 2, "the eraser cut the stroke in two");
    assert!(b["pixels"].as_u64().unwrap() < a["pixels"].as_u64().unwrap());
    let bad = request(addr, "POST", url, &[("Content-Type", "application/json")], br#"{"strokes": 3}"#);
    assert_eq!(bad.status, 400);
}

#[test]
fn saved_fits_outlines_thumbnails_depth_and_overlays() {
    let dir = tempfile::tempdir().unwrap();
    street(dir.path(), 6);
    let addr = serve(dir.path());
    let fits = get(addr, "/api/frames/000000/fits").json();
    let fits = fits["fits"].as_array().unwrap();
    assert!(!fits.is_empty() && fits.iter().any(|f| f["fit"]["inlier_ratio"].as_f64().is_some_and(|v| v > 0.5)));
    let planes = get(addr, "/api/planes").json();
    assert!(planes.as_array().unwrap().iter().any(|p| p["plane_world"].is_array()), "{planes}");
    let info = get(addr, "/api/project").json();
    assert_eq!(info["maps"], json!({ "depth": true, "normals": "map" }));

    let thumb = get(addr, "/api/frames/000002/thumb.jpg");
    assert_eq!(thumb.status, 200);
    let img = image::load_from_memory(&thumb.body).unwrap();
    assert_eq!(img.width(), planeforge_web::assist::THUMB_WIDTH);
    let depth = get(addr, "/api/frames/000002/depth.f32");
    let (w, h): (usize, usize) =
        (depth.header("x-width").unwrap().parse().unwrap(), depth.header("x-height").unwrap().parse().unwrap());
    assert_eq!(depth.body.len(), 4 * w * h);
    let z: Vec<f32> = depth.body.chunks(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
    let (x, y) = common::ROAD_SEED;
    let at = z[(y as usize * h / common::HEIGHT) * w + x as usize * w / common::WIDTH];
    assert!(at > 1.0 && at < 100.0, "depth under the road seed: {at}");
    let png = get(addr, "/api/frames/000002/depth.png");
    let range: Vec<f32> = png.header("x-depth-range").unwrap().split(' ').map(|v| v.parse().unwrap()).collect();
    assert!(range[0] > 0.0 && range[1] > range[0]);

    // Fix: the propagated planes as at most 10 regions per plane of at most 200 vertices.
    assert_eq!(request(addr, "POST", "/api/frames/000000/propagate", &[], b"").status, 200);
    let fixed: LabelFile = serde_json::from_slice(&get(addr, "/api/frames/000002/propagated-labels").body).unwrap();
    let mut per: std::collections::BTreeMap<u32, (usize, usize)> = Default::default();
    for s in &fixed.shapes {
        let e = per.entry(s.plane_id.unwrap()).or_default();
        if s.is_hole() {
            e.1 += 1;
        } else {
            e.0 += 1;
        }
        assert!(s.points.len() <= 200, "a polygon of {} vertices", s.points.len());
    }
    assert!(!per.is_empty() && per.values().all(|&(r, _)| r <= 10), "{per:?}");

    // A project without normal maps says so.
    std::fs::remove_dir_all(dir.path().join("colmap/stereo/normal_maps")).unwrap();
    let bare = serve(dir.path());
    assert_eq!(get(bare, "/api/project").json()["maps"]["normals"], Value::Null);
}
