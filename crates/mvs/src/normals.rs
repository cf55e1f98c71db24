//! Normals from the finished depth map. A pixel's PatchMatch normal is weakly constrained (over
//! an 11-pixel window a few degrees of tilt move the source window by hundredths of a pixel),
//! while its depth is well measured; a least-squares plane through the kept neighbours that lie
//! on the pixel's own plane gives a much better normal.
use crate::patchmatch::State;
use crate::view::Intrinsics;
use nalgebra::{Matrix3, SymmetricEigen, Vector3};
use rayon::prelude::*;

const RADIUS: isize = 5;
const MIN_POINTS: usize = 10;
/// A neighbour is on the pixel's plane when its distance to it is below this share of the depth.
const ON_PLANE: f32 = 0.01;

/// Replaces the normals of kept pixels by fitted ones where enough neighbours support a fit.
pub fn refine(st: &mut State, keep: &[bool], k: &Intrinsics) {
    let (w, h) = (st.width, st.height);
    let point = |i: usize| {
        let r = k.ray(i % w, i / w);
        let d = st.depth[i];
        [d * r[0], d * r[1], d]
    };
    let fitted: Vec<Vec<(usize, [f32; 3])>> = (0..h)
        .into_par_iter()
        .map(|row| {
            let mut out = Vec::new();
            let mut pts: Vec<[f32; 3]> = Vec::with_capacity(121);
            for col in 0..w {
                let i = row * w + col;
                if !keep[i] {
                    continue;
                }
                let x = point(i);
                let n = st.normal[i];
                let p = -(n[0] * x[0] + n[1] * x[1] + n[2] * x[2]);
                pts.clear();
                for dr in -RADIUS..=RADIUS {
                    for dc in -RADIUS..=RADIUS {
                        let (r, c) = (row as isize + dr, col as isize + dc);
                        if r < 0 || c < 0 || r >= h as isize || c >= w as isize {
                            continue;
                        }
                        let j = r as usize * w + c as usize;
                        if !keep[j] {
                            continue;
                        }
                        let y = point(j);
                        if (n[0] * y[0] + n[1] * y[1] + n[2] * y[2] + p).abs() < ON_PLANE * x[2] {
                            pts.push(y);
                        }
                    }
                }
                if pts.len() < MIN_POINTS {
                    continue;
                }
                let m = pts.len() as f64;
                let mut c = Vector3::zeros();
                for q in &pts {
                    c += Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64);
                }
                c /= m;
                let mut cov = Matrix3::zeros();
                for q in &pts {
                    let v = Vector3::new(q[0] as f64, q[1] as f64, q[2] as f64) - c;
                    cov += v * v.transpose();
                }
                let eig = SymmetricEigen::new(cov);
                let (imin, _) =
                    eig.eigenvalues
                        .iter()
                        .enumerate()
                        .fold((0, f64::MAX), |b, (i, &v)| if v < b.1 { (i, v) } else { b });
                let mut nf = eig.eigenvectors.column(imin).into_owned();
                let ray = Vector3::new(x[0] as f64, x[1] as f64, x[2] as f64);
                if nf.dot(&ray) > 0.0 {
                    nf = -nf;
                }
                // Keep the fit only where it stays close to the plane PatchMatch found.
                let cos = nf.x * n[0] as f64 + nf.y * n[1] as f64 + nf.z * n[2] as f64;
                if cos > 0.866 && nf.dot(&ray) < -0.05 * ray.norm() {
                    out.push((i, [nf.x as f32, nf.y as f32, nf.z as f32]));
                }
            }
            out
        })
        .collect();
    for row in fitted {
        for (i, n) in row {
            st.normal[i] = n;
        }
    }
}
