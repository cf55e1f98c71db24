//! The `out/` writer: a [`Sink`] that writes, per frame, `out/segmentation/<stem>.png` (8-bit
//! grey, 0 = non-planar, k = the frame's label k) and `out/planes/<stem>.json`
//! ([`FramePlanes`](crate::records::FramePlanes)), each atomically (temp file, fsync, rename).
use crate::atomic::{write_atomic, write_json};
use crate::error::{Error, Result};
use crate::records::FramePlanes;
use crate::sink::{FrameResult, Sink};
use image::{GrayImage, ImageEncoder};
use std::path::{Path, PathBuf};

pub const SEGMENTATION_DIR: &str = "segmentation";
pub const PLANES_DIR: &str = "planes";

/// Writes frame results under one `out/` folder.
pub struct OutWriter {
    dir: PathBuf,
}

impl OutWriter {
    /// Creates `dir/segmentation` and `dir/planes`.
    pub fn new(dir: &Path) -> Result<OutWriter> {
        for sub in [SEGMENTATION_DIR, PLANES_DIR] {
            let p = dir.join(sub);
            std::fs::create_dir_all(&p).map_err(|e| Error::io(&p, e))?;
        }
        Ok(OutWriter { dir: dir.to_path_buf() })
    }

    pub fn segmentation_path(&self, stem: &str) -> PathBuf {
        self.dir.join(SEGMENTATION_DIR).join(format!("{stem}.png"))
    }

    pub fn planes_path(&self, stem: &str) -> PathBuf {
        self.dir.join(PLANES_DIR).join(format!("{stem}.json"))
    }
}

/// PNG bytes of an 8-bit label map.
pub fn encode_png(labels: &GrayImage) -> std::result::Result<Vec<u8>, image::ImageError> {
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes).write_image(
        labels.as_raw(),
        labels.width(),
        labels.height(),
        image::ExtendedColorType::L8,
    )?;
    Ok(bytes)
}

impl Sink for OutWriter {
    fn accept(&self, result: &FrameResult) -> Result<()> {
        let png = self.segmentation_path(&result.stem);
        let bytes = encode_png(&result.labels).map_err(|e| Error::Image { path: png.clone(), source: e })?;
        // The JSON goes last: a reader that finds it can rely on the PNG being complete.
        write_atomic(&png, &bytes)?;
        write_json(&self.planes_path(&result.stem), &result.planes)
    }
}

/// Reads one frame of an `out/` folder back (the label map and its records).
pub fn read_frame(dir: &Path, stem: &str) -> Result<(GrayImage, FramePlanes)> {
    let png = dir.join(SEGMENTATION_DIR).join(format!("{stem}.png"));
    let img = image::open(&png).map_err(|e| Error::Image { path: png.clone(), source: e })?;
    let labels = match img {
        image::DynamicImage::ImageLuma8(g) => g,
        other => {
            return Err(Error::format(&png, format!("expected an 8-bit grey PNG, found {:?}", other.color())));
        }
    };
    let planes: FramePlanes = crate::atomic::read_json(&dir.join(PLANES_DIR).join(format!("{stem}.json")))?;
    Ok((labels, planes))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::records::{LabelRecord, Quality};

    #[test]
    fn writes_and_reads_back_a_frame() {
        let dir = tempfile::tempdir().expect("tempdir");
        let w = OutWriter::new(&dir.path().join("out")).expect("writer");
        let mut labels = GrayImage::new(7, 5);
        labels.put_pixel(3, 2, image::Luma([1]));
        labels.put_pixel(6, 4, image::Luma([2]));
        let rec = |label: u32, id: u32| LabelRecord {
            label,
            plane_id: id,
            class: Some("road".into()),
            n_world: [0.0, 0.0, 1.0],
            d_world: 1.5,
            n_cam: [0.0, -1.0, 0.0],
            d_cam: 1.5,
            pixels: 1,
            inlier_ratio: 1.0,
            rms_m: 0.01,
        };
        let planes = FramePlanes {
            image: "000004.png".into(),
            width: 7,
            height: 5,
            cam_from_world: Some([1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            labels: vec![rec(1, 3), rec(2, 9)],
            quality: Quality { planar_fraction: 2.0 / 35.0, ..Quality::default() },
        };
        let result =
            FrameResult { frame_index: 4, stem: "000004".into(), labels: labels.clone(), planes: planes.clone() };
        w.accept(&result).expect("write");
        let (l2, p2) = read_frame(&dir.path().join("out"), "000004").expect("read");
        assert_eq!(l2, labels);
        assert_eq!(p2, planes);
        // No temporary files are left behind.
        let names: Vec<_> =
            std::fs::read_dir(dir.path().join("out/segmentation")).unwrap().map(|e| e.unwrap().file_name()).collect();
        assert_eq!(names.len(), 1);
    }
}
