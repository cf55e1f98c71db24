//! Grey-level images in [0, 1], their pyramids and bilinear sampling.
//!
//! Pixel convention: the sparse model's: pixel (c, r) covers [c, c+1) × [r, r+1), its centre is
//! (c + 0.5, r + 0.5).
use crate::error::{Error, Result};
use image::{imageops, ImageBuffer, Luma};
use std::path::Path;
use wide::f32x8;

#[derive(Clone, Debug, PartialEq)]
pub struct Gray {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl Gray {
    pub fn new(width: usize, height: usize, data: Vec<f32>) -> Gray {
        assert_eq!(data.len(), width * height);
        Gray { width, height, data }
    }

    /// Reads an image file as grey levels; it must be `width`×`height` (the camera's size).
    pub fn load(path: &Path, width: usize, height: usize) -> Result<Gray> {
        let img = image::open(path).map_err(|e| Error::Image {
            path: path.to_path_buf(),
            msg: match e {
                image::ImageError::IoError(io) => format!("cannot read the image: {io}"),
                other => format!("cannot decode the image: {other}"),
            },
        })?;
        let (w, h) = (img.width() as usize, img.height() as usize);
        if (w, h) != (width, height) {
            return Err(Error::Image {
                path: path.to_path_buf(),
                msg: format!("the image is {w}×{h} but its camera is {width}×{height}"),
            });
        }
        let luma = img.to_luma32f();
        Ok(Gray { width, height, data: luma.into_raw() })
    }

    /// Scaled to `width`×`height` with a triangle filter (area averaging when shrinking).
    pub fn resized(&self, width: usize, height: usize) -> Gray {
        if (width, height) == (self.width, self.height) {
            return self.clone();
        }
        let buf: ImageBuffer<Luma<f32>, Vec<f32>> =
            ImageBuffer::from_raw(self.width as u32, self.height as u32, self.data.clone())
                .expect("buffer holds width × height values");
        let out = imageops::resize(&buf, width as u32, height as u32, imageops::FilterType::Triangle);
        Gray { width, height, data: out.into_raw() }
    }

    #[inline]
    pub fn at(&self, col: usize, row: usize) -> f32 {
        self.data[row * self.width + col]
    }

    /// Value at integer pixel (col, row), the coordinates clamped into the image.
    #[inline]
    pub fn at_clamped(&self, col: isize, row: isize) -> f32 {
        let c = col.clamp(0, self.width as isize - 1) as usize;
        let r = row.clamp(0, self.height as isize - 1) as usize;
        self.data[r * self.width + c]
    }
}

/// Size of scale `s` of a pyramid over `width`×`height` (each scale halves, rounded).
pub fn scale_size(width: usize, height: usize, s: usize) -> (usize, usize) {
    let f = 0.5f64.powi(s as i32);
    (((width as f64 * f).round() as usize).max(2), ((height as f64 * f).round() as usize).max(2))
}

/// Bilinear sampling through pairs of horizontally adjacent values, so one lookup reads two of
/// the four values a sample needs.
#[derive(Clone, Debug)]
pub struct Sampler {
    pub width: usize,
    pub height: usize,
    pairs: Vec<[f32; 2]>,
}

impl Sampler {
    pub fn new(g: &Gray) -> Sampler {
        let (w, h) = (g.width, g.height);
        let mut pairs = Vec::with_capacity(w * h);
        for r in 0..h {
            let row = &g.data[r * w..(r + 1) * w];
            for c in 0..w {
                pairs.push([row[c], row[(c + 1).min(w - 1)]]);
            }
        }
        Sampler { width: w, height: h, pairs }
    }

    /// (value at the top-left and top-right, bottom-left and bottom-right) of the 2×2 block whose
    /// top-left pixel is (x0, y0), which must satisfy x0 ≤ w − 2 and y0 ≤ h − 2.
    #[inline(always)]
    pub fn block(&self, x0: usize, y0: usize) -> ([f32; 2], [f32; 2]) {
        let i = y0 * self.width + x0;
        (self.pairs[i], self.pairs[i + self.width])
    }

    /// The four values of the 2×2 cells whose top-left pixels have linear indices `i` (each at
    /// most (h − 2)·w + w − 2), as eight lanes each: top-left, top-right, bottom-left, bottom-right.
    /// Built straight from the loaded pairs, so no lane goes through memory one at a time.
    #[inline(always)]
    pub fn gather(&self, i: [i32; 8]) -> (f32x8, f32x8, f32x8, f32x8) {
        let w = self.width;
        let p = &self.pairs;
        let t = i.map(|k| p[k as usize]);
        let b = i.map(|k| p[k as usize + w]);
        (
            f32x8::new([t[0][0], t[1][0], t[2][0], t[3][0], t[4][0], t[5][0], t[6][0], t[7][0]]),
            f32x8::new([t[0][1], t[1][1], t[2][1], t[3][1], t[4][1], t[5][1], t[6][1], t[7][1]]),
            f32x8::new([b[0][0], b[1][0], b[2][0], b[3][0], b[4][0], b[5][0], b[6][0], b[7][0]]),
            f32x8::new([b[0][1], b[1][1], b[2][1], b[3][1], b[4][1], b[5][1], b[6][1], b[7][1]]),
        )
    }

    /// Bilinear value at continuous image coordinates (x, y), clamped to the pixel centres.
    #[inline]
    pub fn sample(&self, x: f32, y: f32) -> f32 {
        let (x0, y0, fx, fy) = self.cell(x, y);
        let (a, b) = self.block(x0, y0);
        let top = a[0] + fx * (a[1] - a[0]);
        let bottom = b[0] + fx * (b[1] - b[0]);
        top + fy * (bottom - top)
    }

    /// Top-left pixel of the bilinear cell of (x, y) and the fractions within it.
    #[inline(always)]
    pub fn cell(&self, x: f32, y: f32) -> (usize, usize, f32, f32) {
        let xs = (x - 0.5).clamp(0.0, (self.width - 1) as f32);
        let ys = (y - 0.5).clamp(0.0, (self.height - 1) as f32);
        let x0 = (xs as usize).min(self.width - 2);
        let y0 = (ys as usize).min(self.height - 2);
        (x0, y0, xs - x0 as f32, ys - y0 as f32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bilinear_sampling_follows_the_pixel_centre_convention() {
        let g = Gray::new(3, 2, vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
        let s = Sampler::new(&g);
        assert_eq!(s.sample(0.5, 0.5), 0.0);
        assert_eq!(s.sample(1.0, 0.5), 0.5);
        assert_eq!(s.sample(2.5, 1.5), 5.0);
        assert_eq!(s.sample(1.5, 1.0), 2.5);
        // Outside: clamped to the border centres.
        assert_eq!(s.sample(-3.0, 9.0), 3.0);
    }
}
