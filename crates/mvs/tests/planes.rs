//! A fronto-parallel and a slanted textured plane are recovered to 0.5 % in depth and 2° in
//! normal by the whole stereo (both passes), on the reference image of a five-camera workspace.
mod common;
use common::{true_depth, write_workspace, Plane, H, W};
use planeforge_colmap::{DepthMap, NormalMap};
use planeforge_mvs::{Options, Request, Stereo};

struct Errors {
    coverage: f64,
    median_rel: f64,
    p90_rel: f64,
    median_deg: f64,
    p90_deg: f64,
}

fn recover(p: &Plane, kind: &str) -> Errors {
    let dir = tempfile::tempdir().unwrap();
    write_workspace(dir.path(), p);
    let opts = Options { scales: 2, ..Options::default() };
    let stereo = Stereo::open(dir.path(), &opts).unwrap();
    stereo.run(&Request { frames: Some("0".into()), overwrite: false }, &|_| {}).unwrap();
    // The reference alone has no source with photometric maps, so compute them all first.
    stereo.run(&Request::default(), &|_| {}).unwrap();
    let depth = DepthMap::read(&dir.path().join(format!("stereo/depth_maps/0.png.{kind}.bin"))).unwrap();
    let normal = NormalMap::read(&dir.path().join(format!("stereo/normal_maps/0.png.{kind}.bin"))).unwrap();
    assert_eq!((depth.width(), depth.height()), (W, H));
    let n_true = p.n;
    let (mut rel, mut deg) = (Vec::new(), Vec::new());
    let margin = 8;
    let mut total = 0;
    for row in margin..H - margin {
        for col in margin..W - margin {
            total += 1;
            let d = depth.depth(row, col) as f64;
            if d <= 0.0 {
                continue;
            }
            let t = true_depth(p, col, row);
            rel.push((d - t).abs() / t);
            let n = normal.normal(row, col);
            let cos = (n[0] as f64 * n_true.x + n[1] as f64 * n_true.y + n[2] as f64 * n_true.z).clamp(-1.0, 1.0);
            deg.push(cos.acos().to_degrees());
        }
    }
    rel.sort_by(f64::total_cmp);
    deg.sort_by(f64::total_cmp);
    let q = |v: &[f64], f: f64| v[((v.len() - 1) as f64 * f) as usize];
    let e = Errors {
        coverage: rel.len() as f64 / total as f64,
        median_rel: q(&rel, 0.5),
        p90_rel: q(&rel, 0.9),
        median_deg: q(&deg, 0.5),
        p90_deg: q(&deg, 0.9),
    };
    eprintln!(
        "{kind}: coverage {:.3}, depth error median {:.4} % p90 {:.4} %, normal median {:.2}° p90 {:.2}°",
        e.coverage,
        100.0 * e.median_rel,
        100.0 * e.p90_rel,
        e.median_deg,
        e.p90_deg
    );
    e
}

fn check(p: Plane) {
    for kind in ["photometric", "geometric"] {
        let e = recover(&p, kind);
        assert!(e.coverage > 0.9, "{kind}: coverage {:.3}", e.coverage);
        assert!(e.p90_rel < 0.005, "{kind}: 90 % of depths within {:.3} %", 100.0 * e.p90_rel);
        assert!(e.p90_deg < 2.0, "{kind}: 90 % of normals within {:.2}°", e.p90_deg);
    }
}

#[test]
fn fronto_parallel_plane() {
    check(Plane::tilted(5.0, 0.0));
}

#[test]
fn slanted_plane() {
    check(Plane::tilted(5.0, 40.0));
}
