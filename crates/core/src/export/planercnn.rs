//! PlaneRCNN's ScanNet layout (spec/labelme.md §3), one scene per sequence, `scene%04d_00`:
//! ```text
//! scans/<scene>/<scene>.txt                    fx_depth, fy_depth, mx_depth, my_depth, sizes, numDepthFrames
//! scans/<scene>/frames/color/<i>.jpg           export size (default 640×480)
//! scans/<scene>/frames/depth/<i>.png           uint16 millimetres, single channel, 0 = none
//! scans/<scene>/frames/pose/<i>.txt            4×4 camera-to-world, metres, 4 lines of 4 numbers
//! scans/<scene>/annotation/planes.npy          (P, 3) float64: n·d in the world frame (plane n·X = d, d ≥ 0)
//! scans/<scene>/annotation/plane_info.npy      pickled list: per plane [(plane index, nyu40 id, nyu40 id)]
//! scans/<scene>/annotation/segmentation/<i>.png  RGB: (index + 1)·100 as R·65536 + G·256 + B; black = non-planar
//! ScanNet/Tasks/Benchmark/scannetv1_{train,test}.txt   every scene
//! invalid_indices_{train,test}.txt             `x scene image` lines: the frames of the other split
//! scannetv2-labels.combined.tsv                the class rows PlaneRCNN's loader reads
//! ```
//! `i` counts the exported frames of the scene from 0 (the frame ids are in `sources.csv`).
//! Intrinsics use PlaneRCNN's integer pixel grid (principal point − 0.5). Plane index = position
//! of the global plane id among the scene's plane ids, sorted. PlaneRCNN's own loader skips each
//! scene's last frame, and its test split keeps only PlaneNet's validation scene names.
use super::outdir::OutDir;
use super::resize::{Intrinsics, Size};
use super::sample::{self, Want};
use super::{ExportOptions, FrameOut, Job, Progress};
use crate::error::{Error, Result};
use std::collections::{BTreeMap, BTreeSet};

/// NYU40 id of a plane class (wall = 1, floor = 2, door = 8, window = 9, ceiling = 22); classes
/// with no indoor counterpart count as wall so PlaneRCNN treats them as confident layout planes.
pub fn nyu40(class: Option<&str>) -> i32 {
    match class.unwrap_or("") {
        "road" | "sidewalk" | "kerb" | "curb" | "ramp" | "ground" | "floor" | "lane-marking" => 2,
        "door" => 8,
        "window" => 9,
        "roof" | "ceiling" => 22,
        _ => 1,
    }
}

pub fn scene_name(seq: usize) -> String {
    format!("scene{seq:04}_00")
}

/// The world plane as PlaneRCNN stores it: π = −d·n (n·X + d = 0 ⇔ π·X = ‖π‖²).
pub fn world_nd(n: [f64; 3], d: f64) -> [f64; 3] {
    [-d * n[0], -d * n[1], -d * n[2]]
}

/// Segmentation colour of plane index `idx` (None = non-planar, black).
pub fn seg_colour(idx: Option<u32>) -> [u8; 3] {
    match idx {
        None => [0, 0, 0],
        Some(i) => {
            let v = (i + 1) * 100;
            [(v >> 16) as u8, (v >> 8) as u8, v as u8]
        }
    }
}

pub(crate) fn export(
    dir: &OutDir,
    jobs: &[Job<'_>],
    opts: &ExportOptions,
    size: Size,
    progress: &dyn Progress,
) -> Result<Vec<FrameOut>> {
    // Plane index per sequence: sorted global ids seen in the propagated records.
    let mut ids: BTreeMap<usize, BTreeMap<u32, ([f64; 3], f64, Option<String>, u64)>> = BTreeMap::new();
    for j in jobs {
        let seq = ids.entry(j.seq).or_default();
        for l in &j.frame.planes.labels {
            let e = seq.entry(l.plane_id).or_insert((l.n_world, l.d_world, l.class.clone(), 0));
            // The world plane of the frame that sees most of it.
            if l.pixels > e.3 {
                *e = (l.n_world, l.d_world, l.class.clone(), l.pixels);
            }
        }
    }
    let index: BTreeMap<usize, BTreeMap<u32, u32>> =
        ids.iter().map(|(s, m)| (*s, m.keys().enumerate().map(|(i, id)| (*id, i as u32)).collect())).collect();
    let outs = super::run(jobs, progress, |j| {
        let s =
            sample::sample_frame(j.project, j.frame, size, opts.fit, Want { image: true, depth: Some(opts.depth) })?;
        let scene = scene_name(j.seq);
        let i = j.ordinal;
        let img = s.image.as_ref().ok_or_else(|| Error::Invalid("image not resampled".into()))?;
        dir.write(&format!("scans/{scene}/frames/color/{i}.jpg"), &super::planerecover::jpeg(img, opts.jpeg_quality)?)?;
        let depth = s.depth.as_deref().unwrap_or(&[]);
        let mut stats = super::planerecover::DepthStats::default();
        let mm: Vec<u16> = depth
            .iter()
            .map(|&z| {
                if !(z.is_finite() && z > 0.0) {
                    stats.invalid += 1;
                    return 0;
                }
                stats.valid += 1;
                let v = (z as f64 * 1000.0).round();
                if v > 65535.0 {
                    stats.clipped_far += 1;
                    65535
                } else {
                    v.max(1.0) as u16
                }
            })
            .collect();
        let gray16 = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(size.width, size.height, mm)
            .ok_or_else(|| Error::Invalid("depth buffer size".into()))?;
        let mut png = Vec::new();
        gray16
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| Error::Image { path: "<png encoder>".into(), source: e })?;
        dir.write(&format!("scans/{scene}/frames/depth/{i}.png"), &png)?;
        let world_from_cam = s.cam_from_world.inverse();
        let m = world_from_cam.rotation_matrix();
        let t = world_from_cam.translation;
        let mut pose = String::new();
        for r in 0..3 {
            pose.push_str(&format!("{:.9} {:.9} {:.9} {:.9}\n", m[(r, 0)], m[(r, 1)], m[(r, 2)], t[r]));
        }
        pose.push_str("0 0 0 1\n");
        dir.write(&format!("scans/{scene}/frames/pose/{i}.txt"), pose.as_bytes())?;
        let idx = &index[&j.seq];
        let mut by_label: [Option<u32>; 256] = [None; 256];
        for l in &s.planes.labels {
            by_label[l.label as usize] = idx.get(&l.plane_id).copied();
        }
        let rgb: Vec<u8> = s.labels.as_raw().iter().flat_map(|&v| seg_colour(by_label[v as usize])).collect();
        let seg =
            image::RgbImage::from_raw(size.width, size.height, rgb).ok_or_else(|| Error::Invalid("seg size".into()))?;
        dir.write(&format!("scans/{scene}/annotation/segmentation/{i}.png"), &super::planerecover::rgb_png(&seg)?)?;
        Ok(FrameOut {
            depth: stats,
            no_depth: s.no_depth_map,
            planes: s.planes.labels.len() as u64,
            camera: Some((scene, size, s.k)),
            ..Default::default()
        })
    })?;
    // Per-scene files.
    let scenes: BTreeSet<usize> = jobs.iter().map(|j| j.seq).collect();
    for &seq in &scenes {
        let scene = scene_name(seq);
        let ks: Vec<&Intrinsics> = jobs
            .iter()
            .zip(&outs)
            .filter(|(j, _)| j.seq == seq)
            .filter_map(|(_, o)| o.camera.as_ref().map(|c| &c.2))
            .collect();
        let k = ks[0];
        if ks
            .iter()
            .any(|o| (o.fx - k.fx).abs() + (o.fy - k.fy).abs() + (o.cx - k.cx).abs() + (o.cy - k.cy).abs() > 1e-6)
        {
            return Err(Error::Invalid(format!(
                "sequence {seq:02}: frames have different intrinsics; PlaneRCNN's layout has one camera per scene"
            )));
        }
        let (fx, fy, cx, cy) = k.integer_grid();
        let n = jobs.iter().filter(|j| j.seq == seq).count();
        let meta = format!(
            "colorHeight = {h}\ncolorWidth = {w}\ndepthHeight = {h}\ndepthWidth = {w}\n\
             fx_color = {fx:.6}\nfx_depth = {fx:.6}\nfy_color = {fy:.6}\nfy_depth = {fy:.6}\n\
             mx_color = {cx:.6}\nmx_depth = {cx:.6}\nmy_color = {cy:.6}\nmy_depth = {cy:.6}\n\
             numColorFrames = {n}\nnumDepthFrames = {n}\n",
            h = size.height,
            w = size.width
        );
        dir.write(&format!("scans/{scene}/{scene}.txt"), meta.as_bytes())?;
        let planes = &ids[&seq];
        let flat: Vec<f64> = planes.values().flat_map(|(n, d, _, _)| world_nd(*n, *d)).collect();
        dir.write(
            &format!("scans/{scene}/annotation/planes.npy"),
            &super::npy::Array::f64(&[planes.len(), 3], &flat).to_npy(),
        )?;
        let info: Vec<Vec<Vec<i32>>> = planes
            .values()
            .enumerate()
            .map(|(i, (_, _, class, _))| {
                let c = nyu40(class.as_deref());
                vec![vec![i as i32, c, c]]
            })
            .collect();
        dir.write(&format!("scans/{scene}/annotation/plane_info.npy"), &super::npy::pickled_tuple_lists(&info))?;
    }
    let list: String = scenes.iter().map(|&s| format!("{}\n", scene_name(s))).collect();
    dir.write("ScanNet/Tasks/Benchmark/scannetv1_train.txt", list.as_bytes())?;
    dir.write("ScanNet/Tasks/Benchmark/scannetv1_test.txt", list.as_bytes())?;
    let scene_pos: BTreeMap<usize, usize> = scenes.iter().enumerate().map(|(i, s)| (*s, i)).collect();
    for (name, test) in [("train", true), ("test", false)] {
        let s: String = jobs
            .iter()
            .filter(|j| j.test == test)
            .map(|j| format!("x {} {}\n", scene_pos[&j.seq], j.ordinal))
            .collect();
        dir.write(&format!("invalid_indices_{name}.txt"), s.as_bytes())?;
    }
    let tsv = "id\traw_category\tcategory\tcount\tnyu40id\teigen13id\tnyuClass\tnyu40class\n\
               1\twall\twall\t1\t1\t12\twall\twall\n\
               2\tfloor\tfloor\t1\t2\t5\tfloor\tfloor\n\
               3\tdoor\tdoor\t1\t8\t12\tdoor\tdoor\n\
               4\twindow\twindow\t1\t9\t13\twindow\twindow\n\
               5\tceiling\tceiling\t1\t22\t3\tceiling\tceiling\n";
    dir.write("scannetv2-labels.combined.tsv", tsv.as_bytes())?;
    Ok(outs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conventions() {
        // Ground plane y = 1.5 below a y-down camera: n = (0, −1, 0), d = 1.5 ⇒ π = (0, 1.5, 0)·… sign:
        // n·X + d = 0 with X = (0, 1.5, 0): −1.5 + 1.5 = 0. π = −d·n = (0, 1.5, 0), π·X = 2.25 = ‖π‖².
        let p = world_nd([0.0, -1.0, 0.0], 1.5);
        assert_eq!(p, [0.0, 1.5, 0.0]);
        let c = seg_colour(Some(1000));
        assert_eq!(((c[0] as u32 * 65536 + c[1] as u32 * 256 + c[2] as u32) / 100) as i64 - 1, 1000);
        assert_eq!(seg_colour(None), [0, 0, 0]);
    }
}
