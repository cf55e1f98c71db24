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
            image::Rgba([r, g, b, 255])
        }
    })
}

/// Colour map of depth overlays, near to far: red, orange, yellow, green, cyan, blue, indigo
/// (the UI draws its legend from the same stops).
pub const DEPTH_STOPS: [[u8; 3]; 7] =
    [[215, 40, 40], [245, 140, 40], [240, 225, 60], [80, 200, 90], [50, 190, 210], [50, 100, 220], [70, 40, 140]];

/// The colour of `t` in 0..1 along [`DEPTH_STOPS`] (linear between stops).
pub fn depth_colour(t: f32) -> [u8; 3] {
    let t = t.clamp(0.0, 1.0) * (DEPTH_STOPS.len() - 1) as f32;
    let k = (t.floor() as usize).min(DEPTH_STOPS.len() - 2);
    let f = t - k as f32;
    let (a, b) = (DEPTH_STOPS[k], DEPTH_STOPS[k + 1]);
    [0, 1, 2].map(|i| (a[i] as f32 + (b[i] as f32 - a[i] as f32) * f).round() as u8)
}

/// Depth in the colour map, scaled to the map's 2nd–98th percentile on a log scale (street depth
/// spans metres to a hundred metres); also that range, metres. Pixels without depth are clear.
pub fn depth_overlay(depth: &DepthMap) -> (RgbaImage, f32, f32) {
    let (w, h) = (depth.width(), depth.height());
    let mut vals: Vec<f32> = (0..h)
        .flat_map(|r| (0..w).map(move |c| (r, c)))
        .map(|(r, c)| depth.0.get(r, c, 0))
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    vals.sort_by(|a, b| a.total_cmp(b));
    let (lo, hi) = if vals.is_empty() {
        (1.0, 2.0)
    } else {
        let lo = vals[vals.len() / 50];
        (lo, vals[(vals.len() * 49 / 50).min(vals.len() - 1)].max(lo * 1.01))
    };
    let (llo, lhi) = (lo.ln(), hi.ln());
    let img = RgbaImage::from_fn(w as u32, h as u32, |x, y| {
        let v = depth.0.get(y as usize, x as usize, 0);
        if !(v.is_finite() && v > 0.0) {
            return image::Rgba([0, 0, 0, 0]);
        }
        let [r, g, b] = depth_colour((v.ln() - llo) / (lhi - llo));
        image::Rgba([r, g, b, 255])
    });
    (img, lo, hi)
}

/// Normals as RGB = (n + 1) / 2.
pub fn normals_overlay(normals: &NormalMap) -> RgbaImage {
    RgbaImage::from_fn(normals.width() as u32, normals.height() as u32, |x, y| {
        let n: Vec<f32> = (0..3).map(|k| normals.0.get(y as usize, x as usize, k)).collect();
        if n.iter().all(|v| *v == 0.0) || n.iter().any(|v| !v.is_finite()) {
            return image::Rgba([0, 0, 0, 0]);
        }
        let q = |v: f32| (((v + 1.0) * 0.5).clamp(0.0, 1.0) * 255.0) as u8;
        image::Rgba([q(n[0]), q(n[1]), q(n[2]), 255])
    })
}
