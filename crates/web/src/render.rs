//! PNG overlays for the browser: label maps in plane colours, depth and normal maps.
use image::{ImageEncoder, RgbaImage};
use planeforge_colmap::{DepthMap, NormalMap};

/// Colour of plane id k, the same table as the UI's.
pub fn colour(k: u32) -> [u8; 3] {
    const TABLE: [[u8; 3]; 10] = [
        [230, 25, 75],
        [60, 180, 75],
        [255, 225, 25],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
        [210, 245, 60],
        [250, 190, 212],
    ];
    TABLE[k as usize % TABLE.len()]
}

pub fn png(img: &RgbaImage) -> anyhow::Result<Vec<u8>> {
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out).write_image(
        img.as_raw(),
        img.width(),
        img.height(),
        image::ExtendedColorType::Rgba8,
    )?;
    Ok(out)
}

/// A label map (0 = none) as translucent colours; `ids[k]` is the plane id of label k.
pub fn labels_overlay(labels: &image::GrayImage, ids: &[u32]) -> RgbaImage {
    RgbaImage::from_fn(labels.width(), labels.height(), |x, y| {
        let k = labels.get_pixel(x, y).0[0] as usize;
        if k == 0 {
            image::Rgba([0, 0, 0, 0])
        } else {
            let id = ids.get(k).copied().unwrap_or(k as u32);
            let [r, g, b] = colour(id);
            image::Rgba([r, g, b, 140])
        }
    })
}

/// Depth as grey (near bright), scaled to the map's 2nd–98th percentile.
pub fn depth_overlay(depth: &DepthMap) -> RgbaImage {
    let (w, h) = (depth.width(), depth.height());
    let mut vals: Vec<f32> = (0..h)
        .flat_map(|r| (0..w).map(move |c| (r, c)))
        .map(|(r, c)| depth.0.get(r, c, 0))
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    vals.sort_by(|a, b| a.total_cmp(b));
    let (lo, hi) = if vals.is_empty() {
        (0.0, 1.0)
    } else {
        (vals[vals.len() / 50], vals[(vals.len() * 49 / 50).min(vals.len() - 1)].max(vals[vals.len() / 50] + 1e-6))
    };
    RgbaImage::from_fn(w as u32, h as u32, |x, y| {
        let v = depth.0.get(y as usize, x as usize, 0);
        if !(v.is_finite() && v > 0.0) {
            return image::Rgba([0, 0, 0, 0]);
        }
        let t = ((v - lo) / (hi - lo)).clamp(0.0, 1.0);
        let g = (255.0 * (1.0 - t)) as u8;
        image::Rgba([g, g, g, 200])
    })
}

/// Normals as RGB = (n + 1) / 2.
pub fn normals_overlay(normals: &NormalMap) -> RgbaImage {
    RgbaImage::from_fn(normals.width() as u32, normals.height() as u32, |x, y| {
        let n: Vec<f32> = (0..3).map(|k| normals.0.get(y as usize, x as usize, k)).collect();
        if n.iter().all(|v| *v == 0.0) || n.iter().any(|v| !v.is_finite()) {
            return image::Rgba([0, 0, 0, 0]);
        }
        let q = |v: f32| (((v + 1.0) * 0.5).clamp(0.0, 1.0) * 255.0) as u8;
        image::Rgba([q(n[0]), q(n[1]), q(n[2]), 200])
    })
}
