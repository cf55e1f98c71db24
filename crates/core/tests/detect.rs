//! Plane growing and proposals on a hand-built depth map of a road and a facade with known
//! parameters; mask → polygon round trips.
use nalgebra::{Vector2, Vector3};
use planeforge_colmap::{Camera, CameraModel, DenseMap, DepthMap, NormalMap};
use planeforge_core::detect::{
    grow_from_seed, mask_to_polygons, mask_to_polygons_with, propose_planes, DetectSettings,
};
use planeforge_core::labels::raster::{labelled_planes, rasterise, LabelledPlane, Mask};
use planeforge_core::labels::{LabelFile, Shape};
use planeforge_core::Plane;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64;

const W: usize = 160;
const H: usize = 120;

fn camera() -> Camera {
    Camera {
        id: 1,
        model: CameraModel::Pinhole,
        width: W as u64,
        height: H as u64,
        params: vec![100.0, 100.0, 80.0, 60.0],
    }
}

fn road() -> Plane {
    Plane::new(Vector3::new(0.0, -1.0, 0.0), 1.5).unwrap()
}

/// A facade 4 m to the right, turned 10° towards the camera.
fn facade() -> Plane {
    let a = 10f64.to_radians();
    Plane::new(Vector3::new(-a.cos(), 0.0, a.sin()), 4.0).unwrap()
}

fn gauss(rng: &mut Pcg64) -> f64 {
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Nearest of the two planes per pixel (up to 60 m), 0.2 % depth noise, 10 % holes; and the
/// label (1 road, 2 facade, 0 none) of the visible plane.
fn scene() -> (DepthMap, Vec<u8>) {
    let mut rng = Pcg64::seed_from_u64(1);
    let cam = camera();
    let mut depth = vec![0f32; W * H];
    let mut label = vec![0u8; W * H];
    for r in 0..H {
        for c in 0..W {
            let ray = cam.unproject(&Vector2::new(c as f64 + 0.5, r as f64 + 0.5)).unwrap();
            let mut best: Option<(f64, u8)> = None;
            for (k, p) in [road(), facade()].iter().enumerate() {
                if let Some(z) = p.ray_depth(&ray).filter(|&z| z < 60.0) {
                    if best.is_none_or(|(b, _)| z < b) {
                        best = Some((z, k as u8 + 1));
                    }
                }
            }
            if let Some((z, k)) = best {
                label[r * W + c] = k;
                if rng.random::<f64>() >= 0.1 {
                    depth[r * W + c] = (z * (1.0 + 0.002 * gauss(&mut rng))) as f32;
                }
            }
        }
    }
    (DepthMap::new(W, H, depth), label)
}

fn angle_deg(a: &Plane, b: &Plane) -> f64 {
    a.n.dot(&b.n).abs().min(1.0).acos().to_degrees()
}

fn iou(mask: &Mask, label: &[u8], k: u8) -> f64 {
    let inter = (0..W * H).filter(|&i| mask.data[i] && label[i] == k).count() as f64;
    let union = (0..W * H).filter(|&i| mask.data[i] || label[i] == k).count() as f64;
    inter / union
}

#[test]
fn grows_road_and_facade_from_clicks() {
    let (depth, label) = scene();
    let s = DetectSettings::default();
    for (seed, truth, k) in [((40, 100), road(), 1u8), ((150, 40), facade(), 2u8)] {
        assert_eq!(label[seed.1 * W + seed.0], k);
        let (plane, mask) = grow_from_seed(&depth, None, &camera(), seed, &s).unwrap();
        assert!(angle_deg(&plane, &truth) < 0.5, "plane {k}: {}°", angle_deg(&plane, &truth));
        assert!((plane.d - truth.d).abs() < 0.01 * truth.d, "plane {k}: d {} vs {}", plane.d, truth.d);
        let j = iou(&mask, &label, k);
        assert!(j > 0.9, "plane {k}: IoU {j}");
    }
}

/// A wall 35 m ahead seen with a long lens (f = 500: a pixel is 7 cm there), depth noise of 1 %
/// (35 cm, as stereo gives that far) and normals 4° off: a window around the click is too small
/// for its depth to give the wall's tilt, its normals give it.
#[test]
fn grows_a_far_wall_from_its_normals() {
    let mut rng = Pcg64::seed_from_u64(2);
    let cam = Camera { params: vec![500.0, 500.0, 80.0, 60.0], ..camera() };
    let wall = Plane::new(Vector3::new(0.1, 0.0, -1.0), 35.0).unwrap();
    let (mut depth, mut normals) = (vec![0f32; W * H], vec![0f32; 3 * W * H]);
    for r in 0..H {
        for c in 0..W {
            let i = r * W + c;
            let ray = cam.unproject(&Vector2::new(c as f64 + 0.5, r as f64 + 0.5)).unwrap();
            let z = wall.ray_depth(&ray).unwrap();
            depth[i] = (z * (1.0 + 0.01 * gauss(&mut rng))) as f32;
            let tilt =
                Vector3::new(gauss(&mut rng), gauss(&mut rng), gauss(&mut rng)) * 4f64.to_radians() / 3f64.sqrt();
            let n = (wall.n.into_inner() + tilt).normalize();
            for (k, v) in n.iter().enumerate() {
                normals[k * W * H + i] = *v as f32;
            }
        }
    }
    let depth = DepthMap::new(W, H, depth);
    let normals = NormalMap(DenseMap { width: W, height: H, channels: 3, data: normals });
    let (plane, mask) =
        grow_from_seed(&depth, Some(&normals), &cam, (80, 60), &DetectSettings::default()).expect("the wall grows");
    assert!(angle_deg(&plane, &wall) < 2.0, "wall normal {}° off", angle_deg(&plane, &wall));
    let share = mask.count() as f64 / (W * H) as f64;
    // About two-thirds of the pixels lie within the 1 % + 2 cm tolerance at this noise.
    assert!(share > 0.6, "{share:.3} of the wall grown");
}

#[test]
fn proposes_the_two_dominant_planes() {
    let (depth, label) = scene();
    let planes = propose_planes(&depth, None, &camera(), 4, &DetectSettings::default());
    assert!(planes.len() >= 2, "{} planes", planes.len());
    for (truth, k) in [(road(), 1u8), (facade(), 2u8)] {
        let best = planes.iter().min_by(|a, b| angle_deg(&a.0, &truth).total_cmp(&angle_deg(&b.0, &truth))).unwrap();
        assert!(angle_deg(&best.0, &truth) < 0.5, "plane {k}: {}°", angle_deg(&best.0, &truth));
        assert!((best.0.d - truth.d).abs() < 0.01 * truth.d);
        assert!(iou(&best.1, &label, k) > 0.9, "plane {k}: IoU {}", iou(&best.1, &label, k));
    }
    // Masks of different proposals do not overlap on pixels with depth.
    for i in 0..planes.len() {
        for j in i + 1..planes.len() {
            let both =
                (0..W * H).filter(|&p| planes[i].1.data[p] && planes[j].1.data[p] && depth.0.data[p] > 0.0).count();
            assert_eq!(both, 0);
        }
    }
}

#[test]
fn no_plane_without_depth_or_outside_the_map() {
    let (depth, _) = scene();
    let s = DetectSettings::default();
    assert!(grow_from_seed(&depth, None, &camera(), (W, 10), &s).is_none());
    // Top-left corner: sky (no depth anywhere near).
    assert!(grow_from_seed(&depth, None, &camera(), (5, 5), &s).is_none());
    let empty = DepthMap::new(W, H, vec![0.0; W * H]);
    assert!(propose_planes(&empty, None, &camera(), 3, &s).is_empty());
    let nan = DepthMap::new(W, H, vec![f32::NAN; W * H]);
    assert!(propose_planes(&nan, None, &camera(), 3, &s).is_empty());
}

fn rasterise_all(polys: &[Vec<[f64; 2]>], w: usize, h: usize) -> Mask {
    let mut out = Mask::new(w, h);
    for p in polys {
        let lp = LabelledPlane { plane_id: 0, class: String::new(), regions: vec![p.clone()], holes: vec![] };
        let m = rasterise(&lp, w as u32, h as u32, w, h);
        out.data.iter_mut().zip(&m.data).for_each(|(a, b)| *a |= *b);
    }
    out
}

#[test]
fn mask_boundaries_round_trip() {
    // A rectangle, an L, and two pixels touching only at a corner (two 4-connected regions).
    let mut m = Mask::new(12, 10);
    for r in 1..4 {
        for c in 1..5 {
            m.set(r, c, true);
        }
    }
    for r in 5..9 {
        m.set(r, 1, true);
    }
    for c in 1..5 {
        m.set(8, c, true);
    }
    m.set(2, 8, true);
    m.set(3, 9, true);
    let exact = mask_to_polygons_with(&m, 0.0);
    assert_eq!(exact.len(), 4);
    assert_eq!(rasterise_all(&exact, 12, 10), m);
    // The rectangle is its 4 corners; the L its 6.
    let mut sizes: Vec<usize> = exact.iter().map(|p| p.len()).collect();
    sizes.sort();
    assert_eq!(sizes, vec![4, 4, 4, 6]);
    assert!(exact.iter().any(|p| p.contains(&[1.0, 1.0]) && p.contains(&[5.0, 4.0]) && p.len() == 4));
    // Through a LabelMe file (JSON text and back) as one plane's polygons, plus a hole.
    let mut file = LabelFile::new("k.jpg", 12, 10);
    file.shapes.extend(exact.iter().map(|p| Shape::region("facade", 5, p.clone())));
    file.shapes.push(Shape::hole("facade", 5, vec![[2.0, 2.0], [3.0, 2.0], [3.0, 3.0], [2.0, 3.0]]));
    let text = serde_json::to_string(&file).unwrap();
    let back: LabelFile = serde_json::from_str(&text).unwrap();
    let planes = labelled_planes(&back);
    assert_eq!(planes.len(), 1);
    assert_eq!((planes[0].plane_id, planes[0].regions.len(), planes[0].holes.len()), (5, 4, 1));
    let mut want = m.clone();
    want.set(2, 2, false);
    assert_eq!(rasterise(&planes[0], 12, 10, 12, 10), want);
    // A grown plane's simplified outline re-rasterises to nearly the same mask.
    let (depth, _) = scene();
    let (_, grown) = grow_from_seed(&depth, None, &camera(), (40, 100), &DetectSettings::default()).unwrap();
    let polys = mask_to_polygons(&grown);
    let back = rasterise_all(&polys, W, H);
    let inter = (0..W * H).filter(|&i| back.data[i] && grown.data[i]).count() as f64;
    let union = (0..W * H).filter(|&i| back.data[i] || grown.data[i]).count() as f64;
    assert!(inter / union > 0.95, "IoU {}", inter / union);
    let vertices: usize = polys.iter().map(|p| p.len()).sum();
    assert!(vertices < 400, "{vertices} vertices");
}
