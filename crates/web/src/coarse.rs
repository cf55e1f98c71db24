//! Frame maps at half resolution for the proposals a person waits for (click-to-fit, propose
//! planes): growing a plane costs time per pixel, and a proposal's outline is edited anyway. What
//! is saved is refitted from the full maps.
//!
//! Pixel (c, r) of the halved map is the 2×2 block [2c, 2c + 2) × [2r, 2r + 2) of the full one; its
//! centre is the block's centre, which is where the camera scaled to the halved size puts it.
use planeforge_colmap::{DenseMap, DepthMap, NormalMap};
use planeforge_core::propagate::FrameMaps;

/// Largest relative depth spread within a block that still counts as one surface; blocks that
/// straddle a depth edge get no depth rather than a point floating between the two surfaces.
/// Generous, because ground seen at a grazing angle changes depth by several per cent a row.
const BLOCK_REL_SPREAD: f32 = 0.1;

/// `maps` halved until it has at most `max_pixels` pixels (or a side is odd or would drop below
/// 32 pixels); None when it is small enough already.
pub fn for_proposals(maps: &FrameMaps, max_pixels: usize) -> Option<FrameMaps> {
    let mut out: Option<FrameMaps> = None;
    loop {
        let cur = out.as_ref().unwrap_or(maps);
        let (w, h) = (cur.width(), cur.height());
        if w * h <= max_pixels || w % 2 == 1 || h % 2 == 1 || w < 64 || h < 64 {
            return out;
        }
        let next = halve(cur);
        out = Some(next);
    }
}

/// One halving: a block's depth is the harmonic mean of its valid depths when they agree (inverse
/// depth is affine in the pixel on a plane, so the block centre of a planar patch gets exactly its
/// depth when all four are valid), its normal the normalised sum of theirs. One valid pixel is
/// enough: sparse depth (LiDAR scan lines far apart near the bottom of the frame) would otherwise
/// leave the halved map empty where it thins out.
pub fn halve(maps: &FrameMaps) -> FrameMaps {
    let (w, h) = (maps.width(), maps.height());
    let (hw, hh) = (w / 2, h / 2);
    let mut depth = vec![0f32; hw * hh];
    let normals_in = maps
        .normals
        .as_ref()
        .filter(|n| n.width() == w && n.height() == h && n.0.channels == 3 && n.0.data.len() == 3 * w * h);
    let mut normals = normals_in.map(|_| vec![0f32; 3 * hw * hh]);
    let full = maps.depth.0.data.len() >= w * h;
    for r in 0..hh {
        for c in 0..hw {
            if !full {
                break;
            }
            let block = [(2 * r, 2 * c), (2 * r, 2 * c + 1), (2 * r + 1, 2 * c), (2 * r + 1, 2 * c + 1)];
            let valid: Vec<(usize, usize)> = block
                .into_iter()
                .filter(|&(rr, cc)| {
                    let v = maps.depth.depth(rr, cc);
                    v.is_finite() && v > 0.0
                })
                .collect();
            if valid.is_empty() {
                continue;
            }
            let z: Vec<f32> = valid.iter().map(|&(rr, cc)| maps.depth.depth(rr, cc)).collect();
            let (lo, hi) = z.iter().fold((f32::MAX, f32::MIN), |(lo, hi), &v| (lo.min(v), hi.max(v)));
            if hi - lo > BLOCK_REL_SPREAD * lo {
                continue;
            }
            let i = r * hw + c;
            depth[i] = z.len() as f32 / z.iter().map(|v| 1.0 / v).sum::<f32>();
            if let (Some(src), Some(dst)) = (normals_in, normals.as_mut()) {
                let mut n = [0f32; 3];
                for &(rr, cc) in &valid {
                    let m = src.normal(rr, cc);
                    for k in 0..3 {
                        n[k] += m[k];
                    }
                }
                let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                if len > 1e-6 && len.is_finite() {
                    for k in 0..3 {
                        dst[k * hw * hh + i] = n[k] / len;
                    }
                }
            }
        }
    }
    FrameMaps {
        camera: maps.camera.scaled_to(hw as u64, hh as u64),
        depth: DepthMap::new(hw, hh, depth),
        normals: normals.map(|data| NormalMap(DenseMap { width: hw, height: hh, channels: 3, data })),
        second_depth: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use planeforge_colmap::{Camera, CameraModel};

    fn maps(w: usize, h: usize, z: impl Fn(usize, usize) -> f32) -> FrameMaps {
        let camera = Camera {
            id: 1,
            model: CameraModel::Pinhole,
            width: w as u64,
            height: h as u64,
            params: vec![100.0, 100.0, w as f64 / 2.0, h as f64 / 2.0],
        };
        let data = (0..h).flat_map(|r| (0..w).map(move |c| (r, c))).map(|(r, c)| z(r, c)).collect();
        FrameMaps { camera, depth: DepthMap::new(w, h, data), normals: None, second_depth: None }
    }

    #[test]
    fn blocks_average_agreeing_depths_keep_holes_and_drop_edges() {
        // Left half near 10 m, right half at 20 m, a hole at (1, 1); the edge falls inside block column 2.
        let m = maps(10, 4, |r, c| {
            if (r, c) == (1, 1) {
                0.0
            } else if c < 5 {
                10.0 + 0.01 * c as f32
            } else {
                20.0
            }
        });
        let half = halve(&m);
        assert_eq!((half.width(), half.height()), (5, 2));
        // The block with a hole keeps its three depths' harmonic mean.
        let three = 3.0 / (1.0 / 10.0f32 + 1.0 / 10.01 + 1.0 / 10.0);
        assert!((half.depth.depth(0, 0) - three).abs() < 1e-4, "block with a hole: {}", half.depth.depth(0, 0));
        assert!((half.depth.depth(1, 0) - 10.005).abs() < 1e-4);
        assert!((half.depth.depth(0, 1) - 10.025).abs() < 1e-4);
        assert_eq!(half.depth.depth(0, 2), 0.0, "block across the depth edge");
        assert_eq!(half.depth.depth(1, 4), 20.0);
        // The camera follows: focal and principal point halved.
        assert_eq!(half.camera.params, vec![50.0, 50.0, 2.5, 1.0]);
        assert_eq!((half.camera.width, half.camera.height), (5, 2));
    }

    #[test]
    fn a_slanted_plane_keeps_its_depth_at_block_centres() {
        // Ground 1.5 m below a camera with f = 100 and the horizon at row 0: z = 150 / (v), v the
        // pixel-centre row; rows change depth by up to 8 % near the top.
        let m = maps(64, 64, |r, _| 150.0 / (r as f32 + 12.5));
        let half = halve(&m);
        for r in 0..32 {
            let v = 2.0 * r as f32 + 1.0 + 12.0; // block centre row in full-map pixel-centre terms
            let want = 150.0 / v;
            let got = half.depth.depth(r, 5);
            assert!((got - want).abs() <= 1e-4 * want, "row {r}: {got} vs {want}");
        }
    }

    #[test]
    fn halves_until_within_budget_and_stops_at_odd_sides() {
        let m = maps(256, 128, |_, _| 5.0);
        assert!(for_proposals(&m, 256 * 128).is_none());
        let q = for_proposals(&m, 256 * 128 / 4).expect("halved");
        assert_eq!((q.width(), q.height()), (128, 64));
        let odd = maps(255, 128, |_, _| 5.0);
        assert!(for_proposals(&odd, 1000).is_none());
    }
}
