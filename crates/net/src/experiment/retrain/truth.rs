//! Street B's exact ground truth on the export's pixel grid, for each held-out frame.
use crate::data::Export;
use crate::error::{Error, Result};
use image::GrayImage;
use planeforge_core::atomic::read_json;
use planeforge_core::colmap::{DepthMap, Reconstruction};
use planeforge_core::eval::{LabelMap, Rays};
use planeforge_core::export::read_sources;
use planeforge_core::export::resize::{Fit, Resample, Size};
use planeforge_core::project::OutDir;
use planeforge_core::records::{FramePlanes, GtPlanes, LabelRecord};
use planeforge_core::sink::{FrameResult, Sink};
use planeforge_core::Plane;
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

/// Smallest ground-truth plane kept for scoring, as a fraction of the frame.
pub const MIN_GT_AREA: f64 = 0.01;

/// One test frame's ground truth at the export geometry.
pub struct GtFrame {
    pub labels: LabelMap,
    /// Camera-frame planes of the labels kept (n·X + d = 0, metres).
    pub planes: BTreeMap<u16, Plane>,
    /// Exact z-depth in metres.
    pub depth: Vec<f32>,
    /// Rays of PlaneRecover's integer pixel grid, the convention the network is trained in.
    pub rays: Arc<Rays>,
}

fn invalid(msg: String) -> Error {
    Error::Invalid(msg)
}

/// Reads `street/gt/` for the samples of `test` (their images named by the export's
/// `sources.csv`), resamples labels and depth like the export did, and writes the result as an
/// `out/`-style folder through `gt_out` (what `planeforge eval --gt` reads).
pub fn ground_truth(
    street: &Path,
    export_dir: &Path,
    test: &Export,
    gt_out: &OutDir,
) -> Result<BTreeMap<String, GtFrame>> {
    let names: BTreeMap<String, String> = read_sources(export_dir)?.into_iter().map(|r| (r.stem(), r.image)).collect();
    let gt = street.join("gt");
    let planes: GtPlanes = read_json(&gt.join("planes.json"))?;
    let world: BTreeMap<u16, Plane> = planes
        .planes
        .iter()
        .filter_map(|p| {
            let plane = Plane::new(nalgebra::Vector3::new(p.n[0], p.n[1], p.n[2]), p.d)?;
            Some((u16::try_from(p.id + 1).ok()?, plane))
        })
        .collect();
    let sparse = gt.join("sparse/0");
    let model = Reconstruction::read(&sparse).map_err(planeforge_core::Error::from)?;
    let by_name: BTreeMap<&str, &planeforge_core::colmap::Image> =
        model.images.values().map(|im| (im.name.as_str(), im)).collect();
    let sink = planeforge_core::out::OutWriter::new(gt_out.path())?;
    let (h, w) = (test.height, test.width);
    let mut out = BTreeMap::new();
    for (i, s) in test.samples.iter().enumerate() {
        let stem = s.stem();
        let name = names
            .get(&stem)
            .ok_or_else(|| invalid(format!("{}: {stem} is not listed", export_dir.join("sources.csv").display())))?;
        let image =
            by_name.get(name.as_str()).ok_or_else(|| invalid(format!("{name} is not in {}", sparse.display())))?;
        let camera = model
            .cameras
            .get(&image.camera_id)
            .ok_or_else(|| invalid(format!("{}: image {name} has no camera", sparse.display())))?;
        let resample = Resample::new(camera, Size::new(h as u32, w as u32), Fit::Crop)?;
        let k = test.load(i)?.k;
        let (fx, fy, cx, cy) = resample.k.integer_grid();
        let far = |a: f64, b: f32, tol: f64| (a - b as f64).abs() > tol;
        if far(fx, k[0], 1e-3 * fx) || far(fy, k[1], 1e-3 * fy) || far(cx, k[2], 1e-2) || far(cy, k[3], 1e-2) {
            return Err(invalid(format!(
                "{stem}: the export's intrinsics {k:?} differ from the ground-truth camera's ({fx}, {fy}, {cx}, {cy})"
            )));
        }
        let name_stem = Path::new(name).file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let seg_path = gt.join("segmentation").join(format!("{name_stem}.png"));
        let seg = planeforge_core::eval::load::read_label_png(&seg_path)?;
        let labels = LabelMap::new(w, h, resample.nearest(&seg.data, seg.width as u32, seg.height as u32, 0u16));
        let depth_dir = gt.join("depth");
        let depth_path = [depth_dir.join(format!("{name}.bin")), depth_dir.join(format!("{name_stem}.bin"))]
            .into_iter()
            .find(|p| p.is_file())
            .ok_or_else(|| invalid(format!("no ground-truth depth for {name} in {}", depth_dir.display())))?;
        let dm = DepthMap::read(&depth_path).map_err(planeforge_core::Error::from)?;
        let (dw, dh) = (dm.width() as u32, dm.height() as u32);
        let mut depth = resample.nearest(&dm.0.data[..(dw * dh) as usize], dw, dh, 0f32);
        let mut data = Vec::with_capacity(w * h);
        for r in 0..h {
            for c in 0..w {
                data.push(nalgebra::Vector3::new(
                    (c as f64 - k[2] as f64) / k[0] as f64,
                    (r as f64 - k[3] as f64) / k[1] as f64,
                    1.0,
                ));
            }
        }
        let rays = Arc::new(Rays { width: w, height: h, data });
        let cam_planes: BTreeMap<u16, Plane> =
            world.iter().map(|(&l, p)| (l, p.to_cam(&image.cam_from_world))).collect();
        // On planar pixels the exact depth is the plane's own at this grid point.
        for (q, &l) in labels.data.iter().enumerate() {
            if let Some(z) = cam_planes.get(&l).and_then(|p| p.ray_depth(&rays.data[q])) {
                depth[q] = z as f32;
            }
        }
        // The street's ground truth holds every window, door and kerb face (200+ planes per frame);
        // the network predicts 5. Planes under MIN_GT_AREA of the frame count as non-planar, which
        // keeps the ~7 planes a person would label (≈ 78 % of the pixels).
        let mut area: BTreeMap<u16, usize> = BTreeMap::new();
        for &l in &labels.data {
            *area.entry(l).or_default() += 1;
        }
        let min_area = (MIN_GT_AREA * (w * h) as f64).ceil() as usize;
        let keep = |l: u16| l != 0 && area.get(&l).copied().unwrap_or(0) >= min_area;
        let labels = LabelMap::new(w, h, labels.data.iter().map(|&l| if keep(l) { l } else { 0 }).collect());
        let present: BTreeMap<u16, Plane> = cam_planes.into_iter().filter(|(l, _)| keep(*l)).collect();
        sink.accept(&gt_frame_result(i, &stem, name, &labels, &present)?)?;
        out.insert(stem, GtFrame { labels, planes: present, depth, rays });
    }
    Ok(out)
}

/// The resampled ground truth of one frame as an `out/` record: labels renumbered 1..n.
fn gt_frame_result(
    index: usize,
    stem: &str,
    image: &str,
    labels: &LabelMap,
    planes: &BTreeMap<u16, Plane>,
) -> Result<FrameResult> {
    let remap: BTreeMap<u16, u8> = planes.keys().enumerate().map(|(i, &l)| (l, (i + 1).min(255) as u8)).collect();
    let raw: Vec<u8> = labels.data.iter().map(|l| remap.get(l).copied().unwrap_or(0)).collect();
    let img = GrayImage::from_raw(labels.width as u32, labels.height as u32, raw)
        .ok_or_else(|| invalid(format!("{stem}: label map size")))?;
    let records = planes
        .iter()
        .map(|(l, p)| LabelRecord {
            label: remap[l] as u32,
            plane_id: *l as u32 - 1,
            class: None,
            n_world: [p.n.x, p.n.y, p.n.z],
            d_world: p.d,
            n_cam: [p.n.x, p.n.y, p.n.z],
            d_cam: p.d,
            pixels: labels.data.iter().filter(|&&v| v == *l).count() as u64,
            inlier_ratio: 1.0,
            rms_m: 0.0,
        })
        .collect();
    let planes = FramePlanes {
        image: image.to_string(),
        width: labels.width as u32,
        height: labels.height as u32,
        labels: records,
        ..Default::default()
    };
    Ok(FrameResult { frame_index: index, stem: stem.to_string(), labels: img, planes })
}
