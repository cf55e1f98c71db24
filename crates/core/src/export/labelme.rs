//! LabelMe export (spec/labelme.md §1): per frame `SS/<stem>.json` next to a copy of the image,
//! each plane's propagated mask as polygons along pixel edges (exact under the pixel-centre rule),
//! holes as shapes with `role: "hole"`, plus planeforge's keys (plane id, world plane, source).
//! With a size other than the image's, the image is resized by the export rules and saved as PNG.
use super::contour;
use super::outdir::OutDir;
use super::resize::{Fit, Size};
use super::sample::{self, Want};
use super::{ExportOptions, FrameOut, Job};
use crate::error::Result;
use crate::labels::raster::Mask;
use crate::labels::{LabelFile, Shape};
use image::GrayImage;
use serde_json::{json, Map, Value};

/// The LabelMe file of a label map. `image_path` is relative to the JSON file.
pub fn label_file(
    labels: &GrayImage,
    planes: &crate::records::FramePlanes,
    image_path: &str,
    key_frame: bool,
    extra: Map<String, Value>,
) -> LabelFile {
    let mut file = LabelFile::new(image_path, labels.width(), labels.height());
    file.extra = extra;
    let mut records: Vec<_> = planes.labels.iter().collect();
    records.sort_by_key(|l| (l.plane_id, l.label));
    for l in records {
        let m = mask_of(labels, l.label as u8);
        if m.count() == 0 {
            continue;
        }
        let polys = contour::polygons(&m);
        let class = l.class.clone().unwrap_or_else(|| "plane".to_string());
        let make = |points: Vec<[f64; 2]>, role: &str| {
            let mut extra = Map::new();
            extra.insert("rms_m".into(), json!(l.rms_m));
            extra.insert("inlier_ratio".into(), json!(l.inlier_ratio));
            extra.insert("review".into(), json!("pending"));
            Shape {
                label: class.clone(),
                points,
                group_id: Some(l.plane_id as i64),
                description: Some(String::new()),
                shape_type: "polygon".into(),
                flags: Map::new(),
                mask: None,
                plane_id: Some(l.plane_id),
                plane: Some([l.n_world[0], l.n_world[1], l.n_world[2], l.d_world]),
                plane_frame: Some("world".into()),
                role: Some(role.into()),
                source: Some(if key_frame { "key" } else { "propagated" }.into()),
                extra,
            }
        };
        for r in polys.regions {
            file.shapes.push(make(r, "region"));
        }
        for h in polys.holes {
            file.shapes.push(make(h, "hole"));
        }
    }
    file
}

pub fn mask_of(labels: &GrayImage, value: u8) -> Mask {
    Mask {
        width: labels.width() as usize,
        height: labels.height() as usize,
        data: labels.as_raw().iter().map(|&v| v == value).collect(),
    }
}

pub(crate) fn write_frame(dir: &OutDir, j: &Job<'_>, size: Option<Size>, opts: &ExportOptions) -> Result<FrameOut> {
    let p = j.project;
    let frame = &p.scene.frames[j.frame.index];
    let folder = j.folder();
    let cam = p.camera(j.frame);
    let (labels, planes, image_rel, camera) = match size {
        None => {
            let rel = frame.name.replace('\\', "/");
            dir.copy(&format!("{folder}/{rel}"), &p.image_path(j.frame)?)?;
            let camera =
                json!({"model": cam.model.name(), "width": cam.width, "height": cam.height, "params": cam.params});
            (p.labels(j.frame)?, j.frame.planes.clone(), rel, camera)
        }
        Some(size) => {
            let s = sample::sample_frame(p, j.frame, size, opts.fit, Want { image: true, depth: None })?;
            let rel = format!("{}.png", j.frame.stem);
            if let Some(img) = &s.image {
                dir.write(&format!("{folder}/{rel}"), &super::planerecover::rgb_png(img)?)?;
            }
            let camera = json!({"model": "PINHOLE", "width": size.width, "height": size.height,
                "params": [s.k.fx, s.k.fy, s.k.cx, s.k.cy]});
            (s.labels, s.planes, rel, camera)
        }
    };
    let pose = p.pose_metres(j.frame);
    let q = pose.qvec();
    let t = pose.translation;
    let mut extra = Map::new();
    extra.insert(
        "planeforge".into(),
        json!({
            "schema": 1,
            "frame": j.frame.index,
            "cam_from_world": [q[0], q[1], q[2], q[3], t.x, t.y, t.z],
            "camera": camera,
            "resized": size.map(|_| if opts.fit == Fit::Crop { "crop" } else { "stretch" }),
        }),
    );
    let key = j.frame.planes.quality.source_key_frames == [j.frame.stem.clone()];
    let file = label_file(&labels, &planes, &image_rel, key, extra);
    let n = planes.labels.len() as u64;
    let mut bytes = serde_json::to_vec_pretty(&file).map_err(|e| crate::Error::Invalid(e.to_string()))?;
    bytes.push(b'\n');
    dir.write(&format!("{folder}/{}.json", j.frame.stem), &bytes)?;
    Ok(FrameOut { planes: n, ..Default::default() })
}
