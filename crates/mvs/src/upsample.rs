//! From one scale to the next finer one: each fine pixel takes the plane of one of the 3×3 coarse
//! pixels around it, the one a joint bilateral weight (distance, intensity likeness in the fine
//! image, confidence) prefers. Choosing a plane rather than averaging depths keeps edges sharp.
use crate::image::Gray;
use crate::ncc::MAX_COST;
use crate::patchmatch::State;
use crate::view::Intrinsics;
use rayon::prelude::*;

pub fn upsample(
    coarse: &State,
    kc: &Intrinsics,
    img_c: &Gray,
    fine: &Gray,
    kf: &Intrinsics,
    nv: usize,
    sigma_color: f32,
) -> State {
    let (wf, hf) = (fine.width, fine.height);
    let (wc, hc) = (coarse.width, coarse.height);
    let (sx, sy) = (wc as f32 / wf as f32, hc as f32 / hf as f32);
    let ck = 1.0 / (2.0 * sigma_color * sigma_color);
    let rows: Vec<(Vec<f32>, Vec<[f32; 3]>)> = (0..hf)
        .into_par_iter()
        .map(|row| {
            let mut depth = Vec::with_capacity(wf);
            let mut normal = Vec::with_capacity(wf);
            for col in 0..wf {
                let xc = (col as f32 + 0.5) * sx - 0.5;
                let yc = (row as f32 + 0.5) * sy - 0.5;
                let (ci, ri) = (xc.round() as isize, yc.round() as isize);
                let value = fine.at(col, row);
                let mut best = (f32::MIN, 0usize, 0usize);
                for dr in -1..=1 {
                    for dc in -1..=1 {
                        let (c, r) = (ci + dc, ri + dr);
                        if c < 0 || r < 0 || c >= wc as isize || r >= hc as isize {
                            continue;
                        }
                        let (c, r) = (c as usize, r as usize);
                        let i = r * wc + c;
                        let dist2 = (c as f32 - xc).powi(2) + (r as f32 - yc).powi(2);
                        let dv = img_c.at(c, r) - value;
                        let conf = coarse.cost[i].min(MAX_COST);
                        let w = -dist2 / 2.0 - dv * dv * ck - conf * conf / 0.18;
                        if w > best.0 {
                            best = (w, c, r);
                        }
                    }
                }
                let (_, c, r) = best;
                let i = r * wc + c;
                let n = coarse.normal[i];
                let rc = kc.ray(c, r);
                let rf = kf.ray(col, row);
                let a = n[0] * rc[0] + n[1] * rc[1] + n[2] * rc[2];
                let b = n[0] * rf[0] + n[1] * rf[1] + n[2] * rf[2];
                let d0 = coarse.depth[i];
                let d = d0 * a / b;
                depth.push(if b < -0.01 && d > 0.5 * d0 && d < 2.0 * d0 { d } else { d0 });
                normal.push(n);
            }
            (depth, normal)
        })
        .collect();
    let n = wf * hf;
    let mut st = State {
        width: wf,
        height: hf,
        nv,
        depth: Vec::with_capacity(n),
        normal: Vec::with_capacity(n),
        cost: vec![MAX_COST; n],
        vcost: vec![MAX_COST; n * nv],
    };
    for (d, nn) in rows {
        st.depth.extend(d);
        st.normal.extend(nn);
    }
    st
}
