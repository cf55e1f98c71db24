//! PlaneAE / PlaneTR `.npz` samples (spec/labelme.md §4–5): `train/<n>.npz`, `val/<n>.npz`,
//! `train.txt`, `val.txt` (one file name per line). Per sample, as PlaneNet's records hold them:
//! `image` u8 H×W×3 **BGR**; `plane` f32 20×3, n·d in PlaneNet's camera axes (x right, y forward,
//! z up: (x, y, z)_pn = (x, z, −y)_ours), zero rows after `num_planes`; `segmentation` u8 H×W,
//! 0..K−1 = planes by descending area, **20 = non-planar**; `depth` f32 metres (0 = none);
//! `normal` f32 H×W×3 (the plane normal in PlaneNet axes on planar pixels); `semantics`,
//! `boundary` zeros; `num_planes` i64 [K]; `image_path`; `info` f32[20] = 4×4 intrinsics
//! row-major in the integer pixel grid, width, height, 1000, 0. At most 20 planes: the smallest
//! beyond 20 become non-planar and are counted.
use super::npy::{self, Array};
use super::outdir::OutDir;
use super::resize::Size;
use super::sample::{self, Want};
use super::{ExportOptions, FrameOut, Job};
use crate::error::{Error, Result};

pub const MAX_PLANES: usize = 20;
pub const NON_PLANAR: u8 = 20;

/// OpenCV camera axes → PlaneNet's.
pub fn to_planenet_axes(v: [f64; 3]) -> [f64; 3] {
    [v[0], v[2], -v[1]]
}

fn file_name(j: &Job<'_>) -> String {
    format!("{:02}_{:06}.npz", j.seq, j.frame.index)
}

pub(crate) fn write_frame(dir: &OutDir, j: &Job<'_>, opts: &ExportOptions, size: Size) -> Result<FrameOut> {
    let s = sample::sample_frame(j.project, j.frame, size, opts.fit, Want { image: true, depth: Some(opts.depth) })?;
    let (h, w) = (size.height as usize, size.width as usize);
    let img = s.image.as_ref().ok_or_else(|| Error::Invalid("image not resampled".into()))?;
    let bgr: Vec<u8> = img.as_raw().chunks_exact(3).flat_map(|p| [p[2], p[1], p[0]]).collect();
    // Planes by descending area (then label), capped.
    let mut recs: Vec<_> = s.planes.labels.iter().collect();
    recs.sort_by(|a, b| b.pixels.cmp(&a.pixels).then(a.label.cmp(&b.label)));
    let over = recs.len().saturating_sub(MAX_PLANES) as u64;
    recs.truncate(MAX_PLANES);
    let mut map = [NON_PLANAR; 256];
    let mut plane = vec![0f32; MAX_PLANES * 3];
    let mut normals: Vec<[f32; 3]> = vec![[0.0; 3]; 256];
    for (i, l) in recs.iter().enumerate() {
        map[l.label as usize] = i as u8;
        let nd = to_planenet_axes([-l.d_cam * l.n_cam[0], -l.d_cam * l.n_cam[1], -l.d_cam * l.n_cam[2]]);
        for c in 0..3 {
            plane[i * 3 + c] = nd[c] as f32;
        }
        let n = to_planenet_axes(l.n_cam);
        normals[l.label as usize] = [n[0] as f32, n[1] as f32, n[2] as f32];
    }
    let seg: Vec<u8> = s.labels.as_raw().iter().map(|&v| map[v as usize]).collect();
    let normal: Vec<f32> = s
        .labels
        .as_raw()
        .iter()
        .flat_map(|&v| if map[v as usize] == NON_PLANAR { [0.0; 3] } else { normals[v as usize] })
        .collect();
    let depth = s.depth.clone().unwrap_or_else(|| vec![0.0; h * w]);
    let (fx, fy, cx, cy) = s.k.integer_grid();
    let info: Vec<f32> =
        [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, w as f64, h as f64, 1000.0, 0.0]
            .iter()
            .map(|&v| v as f32)
            .collect();
    let split = if j.test { "val" } else { "train" };
    let name = file_name(j);
    let members = [
        ("image", Array::u8(&[h, w, 3], &bgr)),
        ("plane", Array::f32(&[MAX_PLANES, 3], &plane)),
        ("depth", Array::f32(&[h, w], &depth)),
        ("normal", Array::f32(&[h, w, 3], &normal)),
        ("semantics", Array::u8(&[h, w], &vec![0; h * w])),
        ("segmentation", Array::u8(&[h, w], &seg)),
        ("boundary", Array::u8(&[h, w, 2], &vec![0; h * w * 2])),
        ("num_planes", Array::i64(&[1], &[recs.len() as i64])),
        ("image_path", Array::string(&j.project.image_path(j.frame)?.display().to_string())),
        ("info", Array::f32(&[20], &info)),
    ];
    dir.write(&format!("{split}/{name}"), &npy::npz(&members)?)?;
    let stats = super::planerecover::depth_to_cm(&depth).1;
    Ok(FrameOut {
        depth: stats,
        no_depth: s.no_depth_map,
        planes: recs.len() as u64,
        over_cap: over,
        ..Default::default()
    })
}

pub(crate) fn write_lists(dir: &OutDir, jobs: &[Job<'_>]) -> Result<()> {
    for (name, test) in [("train.txt", false), ("val.txt", true)] {
        let s: String = jobs.iter().filter(|j| j.test == test).map(|j| format!("{}\n", file_name(j))).collect();
        dir.write(name, s.as_bytes())?;
    }
    Ok(())
}
