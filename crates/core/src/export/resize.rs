//! How a frame is brought to the export size, and the pinhole intrinsics of the result.
//!
//! Rules (the same for every format):
//! - **Aspect**: `Fit::Crop` (default) cuts a centred window of the export aspect ratio out of the
//!   image, then scales it; `Fit::Stretch` scales the whole image, with different factors in x and y.
//! - **Images**: area averaging (each export pixel is the mean of the source area it covers, with
//!   fractional weights at its borders; TF's `resize_area`, which PlaneRecover's training uses).
//! - **Labels and depth**: nearest sample (never a mix of two planes or two depths): the source
//!   pixel that contains the export pixel's centre.
//! - **Distorted cameras** (any model beyond SIMPLE_PINHOLE/PINHOLE with non-zero distortion): the
//!   export image is the undistorted pinhole view; each export pixel is looked up through the
//!   source camera model, with k×k samples per pixel for images (k = ⌈scale⌉ ≤ 8).
//! - **Pixel convention**: inside planeforge, pixel (c, r) covers [c, c+1) × [r, r+1) and its centre
//!   is (c + 0.5, r + 0.5) (COLMAP's sparse convention). [`Intrinsics`] keep that convention;
//!   [`Intrinsics::integer_grid`] gives the shifted principal point for formats whose pixel (x, y)
//!   is the point (x, y) (PlaneRecover, PlaneRCNN: c' = c − 0.5).
use crate::error::{Error, Result};
use image::RgbImage;
use nalgebra::{Vector2, Vector3};
use planeforge_colmap::{Camera, CameraModel};

/// How the image is brought to the export aspect ratio.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Fit {
    /// Centred crop to the export aspect ratio, then a uniform scale.
    #[default]
    Crop,
    /// Scale x and y independently (the whole field of view is kept).
    Stretch,
}

impl std::str::FromStr for Fit {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Fit, String> {
        match s {
            "crop" => Ok(Fit::Crop),
            "stretch" => Ok(Fit::Stretch),
            _ => Err(format!("unknown fit {s:?}: expected crop or stretch")),
        }
    }
}

/// Export size, height × width (the order PlaneRecover and the CLI's `--size 192x320` use).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Size {
    pub height: u32,
    pub width: u32,
}

impl Size {
    pub fn new(height: u32, width: u32) -> Size {
        Size { height, width }
    }
    pub fn pixels(&self) -> usize {
        self.height as usize * self.width as usize
    }
}

impl std::fmt::Display for Size {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}x{}", self.height, self.width)
    }
}

impl std::str::FromStr for Size {
    type Err = String;
    /// `HxW`, e.g. `192x320`.
    fn from_str(s: &str) -> std::result::Result<Size, String> {
        let bad = || format!("size {s:?} is not HEIGHTxWIDTH (e.g. 192x320)");
        let (h, w) = s.split_once(['x', 'X']).ok_or_else(bad)?;
        let h: u32 = h.trim().parse().map_err(|_| bad())?;
        let w: u32 = w.trim().parse().map_err(|_| bad())?;
        if h == 0 || w == 0 || h > 16384 || w > 16384 {
            return Err(format!("size {s:?}: height and width must be 1..=16384"));
        }
        Ok(Size::new(h, w))
    }
}

/// Pinhole intrinsics, pixel centres at (c + 0.5, r + 0.5).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Intrinsics {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// Ray (x, y, 1) through the continuous pixel position (u, v).
    pub fn ray(&self, u: f64, v: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) / self.fx, (v - self.cy) / self.fy, 1.0)
    }
    /// Ray through the centre of pixel (c, r).
    pub fn pixel_ray(&self, c: usize, r: usize) -> Vector3<f64> {
        self.ray(c as f64 + 0.5, r as f64 + 0.5)
    }
    /// Continuous pixel position of a camera-frame point.
    pub fn project(&self, x: &Vector3<f64>) -> Vector2<f64> {
        Vector2::new(self.fx * x.x / x.z + self.cx, self.fy * x.y / x.z + self.cy)
    }
    /// (fx, fy, cx, cy) for a format whose pixel (x, y) sits at the point (x, y): principal point
    /// shifted by half a pixel.
    pub fn integer_grid(&self) -> (f64, f64, f64, f64) {
        (self.fx, self.fy, self.cx - 0.5, self.cy - 0.5)
    }
}

/// The mapping from export pixels to one frame's source image.
#[derive(Clone, Debug)]
pub struct Resample {
    pub out: Size,
    pub src_width: u32,
    pub src_height: u32,
    /// Crop window in source pixels: x0, y0, width, height.
    pub window: [f64; 4],
    /// Intrinsics of the export image.
    pub k: Intrinsics,
    /// Source camera when it has distortion (lookups go through its model); None for pinhole.
    distorted: Option<Camera>,
}

/// True when the camera is a plain pinhole (no distortion parameter is non-zero).
pub fn is_pinhole(camera: &Camera) -> bool {
    let extra = if camera.model.has_single_focal() { 3 } else { 4 };
    matches!(
        camera.model,
        CameraModel::SimplePinhole
            | CameraModel::Pinhole
            | CameraModel::SimpleRadial
            | CameraModel::Radial
            | CameraModel::OpenCv
            | CameraModel::FullOpenCv
    ) && camera.params.iter().skip(extra).all(|&p| p == 0.0)
}

impl Resample {
    pub fn new(camera: &Camera, out: Size, fit: Fit) -> Result<Resample> {
        let (w, h) = (camera.width as f64, camera.height as f64);
        if camera.width == 0 || camera.height == 0 {
            return Err(Error::Invalid(format!("camera {} has an empty image size", camera.id)));
        }
        let (fx, fy, cx, cy) = camera.focal_principal()?;
        let window = match fit {
            Fit::Stretch => [0.0, 0.0, w, h],
            Fit::Crop => {
                let aspect = out.width as f64 / out.height as f64;
                if w / h > aspect {
                    let cw = (h * aspect).round().clamp(1.0, w);
                    [((w - cw) / 2.0).floor(), 0.0, cw, h]
                } else {
                    let ch = (w / aspect).round().clamp(1.0, h);
                    [0.0, ((h - ch) / 2.0).floor(), w, ch]
                }
            }
        };
        let sx = out.width as f64 / window[2];
        let sy = out.height as f64 / window[3];
        let k = Intrinsics { fx: fx * sx, fy: fy * sy, cx: (cx - window[0]) * sx, cy: (cy - window[1]) * sy };
        let distorted = (!is_pinhole(camera)).then(|| camera.clone());
        Ok(Resample { out, src_width: camera.width as u32, src_height: camera.height as u32, window, k, distorted })
    }

    /// Source-image position of the export position (u, v); None outside the camera's domain.
    pub fn to_source(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        match &self.distorted {
            None => Some((
                self.window[0] + u * self.window[2] / self.out.width as f64,
                self.window[1] + v * self.window[3] / self.out.height as f64,
            )),
            Some(cam) => {
                let p = cam.project(&self.k.ray(u, v)).ok()?;
                Some((p.x, p.y))
            }
        }
    }

    /// For each export pixel (row-major), the index of the source pixel of a `map_w`×`map_h` map
    /// (a map covering the whole image at another resolution) holding its centre; None outside.
    pub fn nearest_indices(&self, map_w: u32, map_h: u32) -> Vec<Option<u32>> {
        let (sx, sy) = (map_w as f64 / self.src_width as f64, map_h as f64 / self.src_height as f64);
        let mut out = Vec::with_capacity(self.out.pixels());
        for r in 0..self.out.height {
            for c in 0..self.out.width {
                let idx = self.to_source(c as f64 + 0.5, r as f64 + 0.5).and_then(|(x, y)| {
                    let (mx, my) = ((x * sx).floor(), (y * sy).floor());
                    // The crop window never reaches outside; clamp only rounding at the far border.
                    let (mx, my) = if self.distorted.is_none() {
                        (mx.clamp(0.0, map_w as f64 - 1.0), my.clamp(0.0, map_h as f64 - 1.0))
                    } else {
                        (mx, my)
                    };
                    (mx >= 0.0 && my >= 0.0 && mx < map_w as f64 && my < map_h as f64)
                        .then(|| my as u32 * map_w + mx as u32)
                });
                out.push(idx);
            }
        }
        out
    }

    /// Resamples any per-pixel map by nearest sampling; `fill` where the lookup falls outside.
    pub fn nearest<T: Copy>(&self, data: &[T], map_w: u32, map_h: u32, fill: T) -> Vec<T> {
        self.nearest_indices(map_w, map_h).into_iter().map(|i| i.map_or(fill, |i| data[i as usize])).collect()
    }

    /// The export image by area averaging (pinhole) or k×k supersampling (distorted).
    pub fn image(&self, src: &RgbImage) -> RgbImage {
        match self.distorted {
            None => area_resize(src, self.window, self.out),
            Some(_) => self.supersample(src),
        }
    }

    fn supersample(&self, src: &RgbImage) -> RgbImage {
        let scale = (self.window[2] / self.out.width as f64).max(self.window[3] / self.out.height as f64);
        let k = (scale.ceil() as u32).clamp(1, 8);
        let (w, h) = src.dimensions();
        let mut out = RgbImage::new(self.out.width, self.out.height);
        for r in 0..self.out.height {
            for c in 0..self.out.width {
                let mut sum = [0u32; 3];
                let mut n = 0u32;
                for j in 0..k {
                    for i in 0..k {
                        let u = c as f64 + (i as f64 + 0.5) / k as f64;
                        let v = r as f64 + (j as f64 + 0.5) / k as f64;
                        if let Some((x, y)) = self.to_source(u, v) {
                            if x >= 0.0 && y >= 0.0 && x < w as f64 && y < h as f64 {
                                let p = src.get_pixel(x as u32, y as u32).0;
                                for ch in 0..3 {
                                    sum[ch] += p[ch] as u32;
                                }
                                n += 1;
                            }
                        }
                    }
                }
                if n > 0 {
                    let px = [0, 1, 2].map(|ch| ((sum[ch] + n / 2) / n) as u8);
                    out.put_pixel(c, r, image::Rgb(px));
                }
            }
        }
        out
    }
}

/// Per-output-sample list of (source index, weight) for a 1-D area resample of the source span
/// [start, start + len) into `n` cells.
fn area_weights(start: f64, len: f64, n: u32, src_len: u32) -> Vec<Vec<(u32, f32)>> {
    let step = len / n as f64;
    (0..n)
        .map(|i| {
            let a = start + i as f64 * step;
            let b = a + step;
            let first = a.floor().max(0.0) as u32;
            let last = (b.ceil() as u32).min(src_len);
            let mut ws: Vec<(u32, f32)> = (first..last)
                .filter_map(|s| {
                    let overlap = (b.min(s as f64 + 1.0) - a.max(s as f64)).max(0.0);
                    (overlap > 1e-12).then_some((s, (overlap / step) as f32))
                })
                .collect();
            let total: f32 = ws.iter().map(|w| w.1).sum();
            if total > 0.0 {
                for w in &mut ws {
                    w.1 /= total;
                }
            }
            ws
        })
        .collect()
}

/// Area resize of the source window [x0, x0+w) × [y0, y0+h) to `out` (separable box filter with
/// fractional border weights; equal to the mean over each output pixel's footprint).
pub fn area_resize(src: &RgbImage, window: [f64; 4], out: Size) -> RgbImage {
    let (sw, sh) = src.dimensions();
    let wx = area_weights(window[0], window[2], out.width, sw);
    let wy = area_weights(window[1], window[3], out.height, sh);
    // Horizontal pass on the rows the vertical pass needs.
    let row_lo = wy.iter().flat_map(|v| v.first()).map(|w| w.0).min().unwrap_or(0);
    let row_hi = wy.iter().flat_map(|v| v.last()).map(|w| w.0 + 1).max().unwrap_or(0);
    let ow = out.width as usize;
    let raw = src.as_raw();
    let mut tmp = vec![0f32; (row_hi - row_lo) as usize * ow * 3];
    for y in row_lo..row_hi {
        let row = &raw[(y as usize * sw as usize) * 3..(y as usize + 1) * sw as usize * 3];
        let dst = &mut tmp[(y - row_lo) as usize * ow * 3..(y - row_lo + 1) as usize * ow * 3];
        for (c, ws) in wx.iter().enumerate() {
            let mut acc = [0f32; 3];
            for &(s, w) in ws {
                let s = s as usize * 3;
                acc[0] += row[s] as f32 * w;
                acc[1] += row[s + 1] as f32 * w;
                acc[2] += row[s + 2] as f32 * w;
            }
            dst[c * 3..c * 3 + 3].copy_from_slice(&acc);
        }
    }
    let mut img = RgbImage::new(out.width, out.height);
    let buf: &mut [u8] = &mut img;
    for (r, ws) in wy.iter().enumerate() {
        for c in 0..ow {
            let mut acc = [0f32; 3];
            for &(s, w) in ws {
                let t = &tmp[((s - row_lo) as usize * ow + c) * 3..];
                acc[0] += t[0] * w;
                acc[1] += t[1] * w;
                acc[2] += t[2] * w;
            }
            let o = (r * ow + c) * 3;
            for ch in 0..3 {
                buf[o + ch] = acc[ch].round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    img
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pinhole(w: u64, h: u64, f: f64) -> Camera {
        Camera {
            id: 1,
            model: CameraModel::Pinhole,
            width: w,
            height: h,
            params: vec![f, f, w as f64 / 2.0, h as f64 / 2.0],
        }
    }

    #[test]
    fn area_resize_of_integer_factor_is_the_block_mean() {
        let src = RgbImage::from_fn(8, 4, |x, y| image::Rgb([(x * 10 + y) as u8, 7, (x * y) as u8]));
        let out = area_resize(&src, [0.0, 0.0, 8.0, 4.0], Size::new(2, 4));
        for r in 0..2u32 {
            for c in 0..4u32 {
                let mut s = [0f64; 3];
                for y in 2 * r..2 * r + 2 {
                    for x in 2 * c..2 * c + 2 {
                        for ch in 0..3 {
                            s[ch] += src.get_pixel(x, y).0[ch] as f64 / 4.0;
                        }
                    }
                }
                let got = out.get_pixel(c, r).0;
                for ch in 0..3 {
                    assert!((got[ch] as f64 - s[ch]).abs() <= 0.5, "({c},{r}) ch {ch}: {} vs {}", got[ch], s[ch]);
                }
            }
        }
    }

    #[test]
    fn fractional_area_resize_keeps_the_mean_of_a_ramp() {
        let src = RgbImage::from_fn(30, 10, |x, _| image::Rgb([(x * 8) as u8, 0, 0]));
        let out = area_resize(&src, [0.0, 0.0, 30.0, 10.0], Size::new(4, 8));
        // Output cell c covers source [3.75c, 3.75(c+1)): mean of 8x over it = 8·(3.75c + 1.875 − 0.5).
        for c in 0..8u32 {
            let a: f64 = 3.75 * c as f64;
            let b = a + 3.75;
            let mut num = 0.0;
            for s in a.floor() as u32..b.ceil() as u32 {
                let ov = (b.min(s as f64 + 1.0) - a.max(s as f64)).max(0.0);
                num += ov * (s * 8) as f64;
            }
            let want = num / 3.75;
            assert!((out.get_pixel(c, 0).0[0] as f64 - want).abs() <= 0.5);
        }
    }

    #[test]
    fn crop_keeps_square_pixels_and_maps_centres() {
        let cam = pinhole(1280, 720, 1000.0);
        let rs = Resample::new(&cam, Size::new(192, 320), Fit::Crop).unwrap();
        assert_eq!(rs.window, [40.0, 0.0, 1200.0, 720.0]);
        assert!((rs.k.fx - 1000.0 * 320.0 / 1200.0).abs() < 1e-9);
        assert!((rs.k.fx - rs.k.fy).abs() < 1e-9);
        assert!((rs.k.cx - 160.0).abs() < 1e-9 && (rs.k.cy - 96.0).abs() < 1e-9);
        // A point seen at source pixel centre (c0, r0) lands in the export pixel containing it.
        for (c0, r0) in [(40usize, 0usize), (1239, 719), (640, 360), (43, 3), (44, 4)] {
            let ray = Vector3::new((c0 as f64 + 0.5 - 640.0) / 1000.0, (r0 as f64 + 0.5 - 360.0) / 1000.0, 1.0);
            let p = rs.k.project(&(ray * 7.0));
            let expect = ((c0 as f64 - 40.0) / 3.75).floor();
            assert_eq!(p.x.floor(), expect, "column of source {c0}");
            assert_eq!(p.y.floor(), (r0 as f64 / 3.75).floor());
        }
        let idx = rs.nearest_indices(1280, 720);
        // Export pixel (0,0) centre → source (40 + 1.875, 1.875) → pixel (41, 1).
        assert_eq!(idx[0], Some(1280 + 41));
        let last = idx[idx.len() - 1].unwrap();
        assert_eq!((last % 1280, last / 1280), (40 + (319.5f64 * 3.75) as u32, (191.5f64 * 3.75) as u32));
    }

    #[test]
    fn size_parses_height_by_width() {
        assert_eq!("192x320".parse::<Size>().unwrap(), Size::new(192, 320));
        assert!("192".parse::<Size>().is_err());
        assert!("0x5".parse::<Size>().is_err());
    }
}
