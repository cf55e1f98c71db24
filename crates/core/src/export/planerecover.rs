//! PlaneRecover's training layout (spec/planerecover.md §1), byte for byte:
//! - `SS/FFFFFF.jpg`: RGB JPEG of exactly the export size;
//! - `SS/FFFFFF_depth.png`: 16-bit PNG, 3 identical channels, centimetres (0 = no depth);
//! - `SS/FFFFFF_label.png`: 8-bit grayscale PNG, 1 = planar, 0 = non-planar;
//! - `SS/FFFFFF_cam.txt`: `fx,0.,cx,0.,fy,cy,0.,0.,1.` (`%f`, no newline) in PlaneRecover's pixel
//!   grid, where pixel (x, y) is the point (x, y): the principal point is ours minus 0.5;
//! - `train_<n>.txt`, `tst_<n>.txt`: `SS FFFFFF\n` per sample, LF, every line ending in `\n`.
//!
//! Evaluation files (ours) for every test frame, in `eval/` laid out like `PROJECT/out`:
//! `eval/segmentation/SS_FFFFFF.png` (u8, 0 = non-planar, 1..M contiguous),
//! `eval/planes/SS_FFFFFF.json` (a `FramePlanes` at the evaluation size: camera and world planes in
//! metres, metric pose) and `eval/cameras.json` (stem → pinhole intrinsics of that size, pixel
//! centres at +0.5). `planeforge eval --gt DIR/eval` reads it.
use super::resize::Intrinsics;
use crate::error::{Error, Result};
use image::codecs::jpeg::JpegEncoder;
use image::codecs::png::PngEncoder;
use image::{ExtendedColorType, GrayImage, ImageEncoder, RgbImage};

/// Counts from converting metric depth to centimetres.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct DepthStats {
    /// Pixels with depth (> 0).
    pub valid: u64,
    /// Pixels without depth, written as 0.
    pub invalid: u64,
    /// Depth beyond 655.35 m, written as 65535.
    pub clipped_far: u64,
    /// Depth below 0.5 cm, written as 1 so that 0 keeps meaning "no depth".
    pub clipped_near: u64,
}

impl std::ops::AddAssign for DepthStats {
    fn add_assign(&mut self, o: DepthStats) {
        self.valid += o.valid;
        self.invalid += o.invalid;
        self.clipped_far += o.clipped_far;
        self.clipped_near += o.clipped_near;
    }
}

/// Metres → u16 centimetres with the counts above.
pub fn depth_to_cm(depth_m: &[f32]) -> (Vec<u16>, DepthStats) {
    let mut s = DepthStats::default();
    let cm = depth_m
        .iter()
        .map(|&z| {
            if !(z.is_finite() && z > 0.0) {
                s.invalid += 1;
                return 0;
            }
            s.valid += 1;
            let v = (z as f64 * 100.0).round();
            if v > 65535.0 {
                s.clipped_far += 1;
                65535
            } else if v < 1.0 {
                s.clipped_near += 1;
                1
            } else {
                v as u16
            }
        })
        .collect();
    (cm, s)
}

/// 16-bit RGB PNG with the value in all three channels.
pub fn depth_png(cm: &[u16], width: u32, height: u32) -> Result<Vec<u8>> {
    // The encoder takes 16-bit samples as native-endian bytes and writes them big-endian.
    let native: Vec<u8> = cm.iter().flat_map(|&v| std::iter::repeat_n(v.to_ne_bytes(), 3)).flatten().collect();
    encode_png(&native, width, height, ExtendedColorType::Rgb16)
}

pub fn gray_png(img: &GrayImage) -> Result<Vec<u8>> {
    encode_png(img.as_raw(), img.width(), img.height(), ExtendedColorType::L8)
}

pub fn rgb_png(img: &RgbImage) -> Result<Vec<u8>> {
    encode_png(img.as_raw(), img.width(), img.height(), ExtendedColorType::Rgb8)
}

fn encode_png(buf: &[u8], w: u32, h: u32, ty: ExtendedColorType) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    PngEncoder::new(&mut out)
        .write_image(buf, w, h, ty)
        .map_err(|e| Error::Image { path: "<png encoder>".into(), source: e })?;
    Ok(out)
}

pub fn jpeg(img: &RgbImage, quality: u8) -> Result<Vec<u8>> {
    let mut out = Vec::new();
    JpegEncoder::new_with_quality(&mut out, quality)
        .encode_image(img)
        .map_err(|e| Error::Image { path: "<jpeg encoder>".into(), source: e })?;
    Ok(out)
}

/// The binary label map: 1 wherever a plane label is set.
pub fn planar_mask(labels: &GrayImage) -> GrayImage {
    GrayImage::from_raw(labels.width(), labels.height(), labels.as_raw().iter().map(|&v| (v > 0) as u8).collect())
        .expect("same size")
}

/// `fx,0.,cx,0.,fy,cy,0.,0.,1.` as Python's `'%f,0.,%f,0.,%f,%f,0.,0.,1.'`, no newline.
pub fn cam_txt(k: &Intrinsics) -> String {
    let (fx, fy, cx, cy) = k.integer_grid();
    format!("{fx:.6},0.,{cx:.6},0.,{fy:.6},{cy:.6},0.,0.,1.")
}

/// A list file: `folder frame\n` per entry.
pub fn list_file(entries: &[(String, String)]) -> String {
    let mut s = String::new();
    for (folder, frame) in entries {
        s.push_str(folder);
        s.push(' ');
        s.push_str(frame);
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cam_txt_matches_the_synthia_example() {
        // Spec example at 192×320: fx 133.185088, cx 160, fy 134.587036, cy 96 in PlaneRecover's grid.
        let k = Intrinsics { fx: 133.185088, fy: 134.587036, cx: 160.5, cy: 96.5 };
        assert_eq!(cam_txt(&k), "133.185088,0.,160.000000,0.,134.587036,96.000000,0.,0.,1.");
    }

    #[test]
    fn depth_conversion_counts_and_clips() {
        let (cm, s) = depth_to_cm(&[0.0, -1.0, f32::NAN, 1.234, 700.0, 0.001, 655.35]);
        assert_eq!(cm, [0, 0, 0, 123, 65535, 1, 65535]);
        assert_eq!(s, DepthStats { valid: 4, invalid: 3, clipped_far: 1, clipped_near: 1 });
    }

    #[test]
    fn list_lines_end_in_newline() {
        let s = list_file(&[("00".into(), "000001".into()), ("01".into(), "000007".into())]);
        assert_eq!(s, "00 000001\n01 000007\n");
    }
}
