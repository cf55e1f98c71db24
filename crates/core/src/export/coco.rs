//! COCO instance annotations (spec/labelme.md §2): one `annotations.json` for all frames, one
//! annotation per plane per frame, category = plane class. Segmentation is compressed RLE
//! (exact, holes included) unless polygons are asked for, in which case planes without holes get
//! polygons along pixel edges and planes with holes keep RLE.
//!
//! RLE: the h × w mask flattened column-major, run lengths alternating 0s and 1s starting with 0s;
//! compressed as in pycocotools' `rleToString` (delta to the count two back from index 3 on,
//! 5-bit groups, least significant first, 0x20 = more follows, 48 added).
use super::contour;
use super::outdir::OutDir;
use super::resize::Size;
use super::sample::{self, Want};
use super::{ExportOptions, FrameOut, Job, Progress};
use crate::error::{Error, Result};
use crate::labels::raster::Mask;
use rayon::prelude::*;
use serde_json::{json, Value};
use std::collections::BTreeMap;

/// Column-major run lengths, starting with a (possibly empty) run of zeros.
pub fn rle_counts(mask: &Mask) -> Vec<u32> {
    let mut counts = Vec::new();
    let mut current = false;
    let mut run = 0u32;
    for c in 0..mask.width {
        for r in 0..mask.height {
            let v = mask.get(r, c);
            if v != current {
                counts.push(run);
                run = 0;
                current = v;
            }
            run += 1;
        }
    }
    counts.push(run);
    counts
}

/// pycocotools' compressed string of run lengths.
pub fn rle_string(counts: &[u32]) -> String {
    let mut s = String::new();
    for i in 0..counts.len() {
        let mut x = counts[i] as i64;
        if i > 2 {
            x -= counts[i - 2] as i64;
        }
        loop {
            let mut c = x & 0x1f;
            x >>= 5;
            let more = if c & 0x10 != 0 { x != -1 } else { x != 0 };
            if more {
                c |= 0x20;
            }
            s.push((c as u8 + 48) as char);
            if !more {
                break;
            }
        }
    }
    s
}

/// Inverse of [`rle_string`].
pub fn rle_decode_string(s: &str) -> std::result::Result<Vec<u32>, String> {
    let bytes = s.as_bytes();
    let mut counts: Vec<u32> = Vec::new();
    let mut p = 0;
    while p < bytes.len() {
        let mut x: i64 = 0;
        let mut k = 0;
        loop {
            let b = *bytes.get(p).ok_or_else(|| format!("RLE string ends inside a value at byte {p}"))?;
            if !(48..48 + 64).contains(&b) {
                return Err(format!("byte {p} ({b:#x}) is not an RLE character"));
            }
            let c = (b - 48) as i64;
            x |= (c & 0x1f) << (5 * k);
            let more = c & 0x20 != 0;
            p += 1;
            k += 1;
            if !more {
                if c & 0x10 != 0 {
                    x |= -1i64 << (5 * k);
                }
                break;
            }
            if k > 12 {
                return Err(format!("RLE value too long at byte {p}"));
            }
        }
        let i = counts.len();
        if i > 2 {
            x += counts[i - 2] as i64;
        }
        counts.push(u32::try_from(x).map_err(|_| format!("negative run length at value {i}"))?);
    }
    Ok(counts)
}

/// Decodes run lengths to a mask.
pub fn rle_to_mask(counts: &[u32], height: usize, width: usize) -> std::result::Result<Mask, String> {
    let total: u64 = counts.iter().map(|&c| c as u64).sum();
    if total != (height * width) as u64 {
        return Err(format!("runs sum to {total}, the mask has {} pixels", height * width));
    }
    let mut m = Mask::new(width, height);
    let mut i = 0usize;
    for (k, &c) in counts.iter().enumerate() {
        for _ in 0..c {
            if k % 2 == 1 {
                m.set(i % height, i / height, true);
            }
            i += 1;
        }
    }
    Ok(m)
}

/// [x, y, w, h] of the set pixels (zeros for an empty mask).
pub fn bbox(mask: &Mask) -> [u32; 4] {
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for r in 0..mask.height {
        for c in 0..mask.width {
            if mask.get(r, c) {
                x0 = x0.min(c);
                y0 = y0.min(r);
                x1 = x1.max(c + 1);
                y1 = y1.max(r + 1);
            }
        }
    }
    if x0 == usize::MAX {
        [0; 4]
    } else {
        [x0 as u32, y0 as u32, (x1 - x0) as u32, (y1 - y0) as u32]
    }
}

struct FrameAnns {
    file_name: String,
    width: u32,
    height: u32,
    /// (class, plane id, label record, segmentation, area, bbox)
    anns: Vec<(String, u32, Value, u64, [u32; 4])>,
}

pub(crate) fn export(
    dir: &OutDir,
    jobs: &[Job<'_>],
    size: Option<Size>,
    opts: &ExportOptions,
    progress: &dyn Progress,
) -> Result<Vec<FrameOut>> {
    let frames: Vec<FrameAnns> = jobs
        .par_iter()
        .map(|j| {
            let r = frame_annotations(dir, j, size, opts);
            progress.advance(1);
            r
        })
        .collect::<Result<_>>()?;
    let classes: std::collections::BTreeSet<&str> =
        frames.iter().flat_map(|f| f.anns.iter().map(|a| a.0.as_str())).collect();
    let cat_id: BTreeMap<&str, usize> = classes.iter().enumerate().map(|(i, c)| (*c, i + 1)).collect();
    let mut images = Vec::new();
    let mut annotations = Vec::new();
    let mut outs = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        let image_id = i + 1;
        images.push(json!({"id": image_id, "file_name": f.file_name, "width": f.width, "height": f.height}));
        for (class, plane_id, seg, area, bb) in &f.anns {
            annotations.push(json!({
                "id": annotations.len() + 1,
                "image_id": image_id,
                "category_id": cat_id[class.as_str()],
                "segmentation": seg,
                "area": area,
                "bbox": bb,
                "iscrowd": 0,
                "plane_id": plane_id,
            }));
        }
        outs.push(FrameOut { planes: f.anns.len() as u64, ..Default::default() });
    }
    let categories: Vec<Value> =
        cat_id.iter().map(|(name, id)| json!({"id": id, "name": name, "supercategory": "plane"})).collect();
    let doc = json!({
        "info": {"description": "planeforge plane instances", "version": "1"},
        "images": images,
        "annotations": annotations,
        "categories": categories,
    });
    let bytes = serde_json::to_vec(&doc).map_err(|e| Error::Invalid(e.to_string()))?;
    dir.write("annotations.json", &bytes)?;
    Ok(outs)
}

fn frame_annotations(dir: &OutDir, j: &Job<'_>, size: Option<Size>, opts: &ExportOptions) -> Result<FrameAnns> {
    let p = j.project;
    let folder = j.folder();
    let (labels, planes, file_name) = match size {
        None => {
            let rel = format!("{folder}/{}", p.scene.frames[j.frame.index].name.replace('\\', "/"));
            dir.copy(&rel, &p.image_path(j.frame)?)?;
            (p.labels(j.frame)?, j.frame.planes.clone(), rel)
        }
        Some(size) => {
            let s = sample::sample_frame(p, j.frame, size, opts.fit, Want { image: true, depth: None })?;
            let rel = format!("{folder}/{}.png", j.frame.stem);
            if let Some(img) = &s.image {
                dir.write(&rel, &super::planerecover::rgb_png(img)?)?;
            }
            (s.labels, s.planes, rel)
        }
    };
    let mut recs: Vec<_> = planes.labels.iter().collect();
    recs.sort_by_key(|l| (l.plane_id, l.label));
    let mut anns = Vec::new();
    for l in recs {
        let m = super::labelme::mask_of(&labels, l.label as u8);
        let area = m.count() as u64;
        if area == 0 {
            continue;
        }
        let polys = if opts.coco_polygons { Some(contour::polygons(&m)) } else { None };
        let seg = match polys {
            Some(p) if p.holes.is_empty() => {
                Value::Array(p.regions.iter().map(|r| json!(r.iter().flatten().collect::<Vec<_>>())).collect())
            }
            _ => json!({"size": [m.height, m.width], "counts": rle_string(&rle_counts(&m))}),
        };
        anns.push((l.class.clone().unwrap_or_else(|| "plane".into()), l.plane_id, seg, area, bbox(&m)));
    }
    Ok(FrameAnns { file_name, width: labels.width(), height: labels.height(), anns })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spec_example() {
        let mut m = Mask::new(5, 4);
        for r in 1..=2 {
            for c in 1..=3 {
                m.set(r, c, true);
            }
        }
        let counts = rle_counts(&m);
        assert_eq!(counts, [5, 2, 2, 2, 2, 2, 5]);
        assert_eq!(rle_string(&counts), "5220003");
        assert_eq!(m.count(), 6);
        assert_eq!(bbox(&m), [1, 1, 3, 2]);
        assert_eq!(rle_decode_string("5220003").unwrap(), counts);
        assert_eq!(rle_to_mask(&counts, 4, 5).unwrap(), m);
    }

    #[test]
    fn big_and_negative_deltas_round_trip() {
        for counts in [vec![0, 1000, 3, 100000, 2, 7, 1_000_000], vec![70, 1, 1, 50, 0]] {
            let s = rle_string(&counts);
            assert!(s.bytes().all(|b| (48..112).contains(&b)));
            assert_eq!(rle_decode_string(&s).unwrap(), counts);
        }
    }
}
