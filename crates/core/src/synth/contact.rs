//! A contact sheet of a written street: per chosen frame the image, the ground-truth planes
//! (one colour per plane id, non-planar black), the exact depth and COLMAP-like geometric depth
//! (holes black), read back from the files so the sheet shows what is on disk.
use super::hash::mix;
use super::write::{image_name, Layout};
use crate::error::{Error, Result};
use image::{imageops, Rgb, RgbImage};
use planeforge_colmap::DenseMap;
use std::path::Path;

fn read_rgb(path: &Path) -> Result<RgbImage> {
    Ok(image::open(path).map_err(|source| Error::Image { path: path.to_path_buf(), source })?.to_rgb8())
}

/// Depth colour: log scale from 1 m (warm) to 120 m (cold); `scale` turns map units into metres.
fn depth_colour(z: f32, scale: f64) -> Rgb<u8> {
    if !(z > 0.0) {
        return Rgb([0, 0, 0]);
    }
    let m = z as f64 * scale;
    let t = ((m.max(1.0).ln()) / 120f64.ln()).clamp(0.0, 1.0);
    // A short blue–cyan–yellow–red ramp, reversed so near is warm.
    let stops = [[180.0, 20.0, 20.0], [250.0, 200.0, 40.0], [60.0, 200.0, 200.0], [30.0, 40.0, 150.0]];
    let x = t * 3.0;
    let i = (x.floor() as usize).min(2);
    let f = x - i as f64;
    let c: Vec<u8> = (0..3).map(|k| (stops[i][k] + (stops[i + 1][k] - stops[i][k]) * f) as u8).collect();
    Rgb([c[0], c[1], c[2]])
}

/// A saturated colour of hue `h` ∈ [0, 1) and value `v`.
fn hue(h: f64, v: f64) -> Rgb<u8> {
    let x = h * 6.0;
    let f = x - x.floor();
    let (r, g, b) = match x as u32 {
        0 => (1.0, f, 0.0),
        1 => (1.0 - f, 1.0, 0.0),
        2 => (0.0, 1.0, f),
        3 => (0.0, 1.0 - f, 1.0),
        4 => (f, 0.0, 1.0),
        _ => (1.0, 0.0, 1.0 - f),
    };
    let c = |x: f64| (255.0 * v * (0.25 + 0.75 * x)) as u8;
    Rgb([c(r), c(g), c(b)])
}

fn depth_image(map: &DenseMap, scale: f64) -> RgbImage {
    RgbImage::from_fn(map.width as u32, map.height as u32, |c, r| {
        depth_colour(map.get(r as usize, c as usize, 0), scale)
    })
}

/// Builds the sheet for `frames` of the street in `root`, each panel `panel_width` wide.
pub fn sheet(root: &Path, frames: &[usize], panel_width: u32) -> Result<RgbImage> {
    let lay = Layout::new(root);
    let scale: crate::records::ScaleRecord = crate::atomic::read_json(&lay.gt().join("scale.json"))?;
    let mut rows = Vec::new();
    for &i in frames {
        let name = image_name(i);
        let stem = name.trim_end_matches(".png").to_string();
        let img = read_rgb(&lay.images().join(&name))?;
        let seg_path = lay.gt_segmentation(&stem);
        let seg = image::open(&seg_path).map_err(|source| Error::Image { path: seg_path.clone(), source })?.to_luma16();
        let seg_rgb = RgbImage::from_fn(seg.width(), seg.height(), |c, r| {
            let v = seg.get_pixel(c, r).0[0];
            if v == 0 {
                Rgb([0, 0, 0])
            } else {
                let h = mix(v as u64);
                hue((h & 0xffff) as f64 / 65536.0, 0.55 + 0.45 * ((h >> 16) & 0xff) as f64 / 255.0)
            }
        });
        let gt = DenseMap::read(&lay.gt_depth(&name))?;
        let geo = DenseMap::read(&lay.depth_map(&name, "geometric"))?;
        let panels = [img, seg_rgb, depth_image(&gt, 1.0), depth_image(&geo, scale.metres_per_unit)];
        rows.push(panels);
    }
    let (w0, h0) = rows.first().map(|p| (p[0].width(), p[0].height())).unwrap_or((1, 1));
    let ph = (panel_width as f64 * h0 as f64 / w0 as f64).round() as u32;
    let gap = 4;
    let mut out = RgbImage::from_pixel(4 * panel_width + 3 * gap, rows.len() as u32 * (ph + gap), Rgb([255, 255, 255]));
    for (ri, panels) in rows.iter().enumerate() {
        for (ci, p) in panels.iter().enumerate() {
            let filter = if ci == 0 { imageops::FilterType::Triangle } else { imageops::FilterType::Nearest };
            let small = imageops::resize(p, panel_width, ph, filter);
            imageops::overlay(
                &mut out,
                &small,
                (ci as u32 * (panel_width + gap)) as i64,
                (ri as u32 * (ph + gap)) as i64,
            );
        }
    }
    Ok(out)
}
