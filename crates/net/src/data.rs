//! Reading a PlaneRecover export (spec planerecover.md §1) the way PlaneRecover's loader does,
//! validating it completely before any training starts, and assembling augmented batches.
//!
//! Layout under the export root: `train_<n>.txt` / `tst_<n>.txt` with lines `SS FFFFFF\n`, and
//! per sample `SS/FFFFFF.jpg` (RGB), `SS/FFFFFF_depth.png` (uint16 cm, channel 0 is read),
//! `SS/FFFFFF_label.png` (8-bit grey, 0/1) and `SS/FFFFFF_cam.txt` (`fx,0.,cx,0.,fy,cy,0.,0.,1.`).
//! Every sample of one export must have one size, a multiple of 32 (192 × 320 in the original).
use crate::error::{Error, Result};
use crate::loss::Targets;
use crate::model::SIZE_MULTIPLE;
use burn::tensor::{Device, Tensor, TensorData};
use image::{ColorType, DynamicImage, ImageDecoder, ImageFormat, ImageReader};
use rand::Rng;
use rayon::prelude::*;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// One listed sample: `SS FFFFFF`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Sample {
    pub folder: String,
    pub frame: String,
}

impl Sample {
    /// `SS_FFFFFF`, the name PlaneRecover's test script writes predictions under.
    pub fn stem(&self) -> String {
        format!("{}_{}", self.folder, self.frame)
    }
    pub fn image_path(&self, root: &Path) -> PathBuf {
        root.join(&self.folder).join(format!("{}.jpg", self.frame))
    }
    pub fn depth_path(&self, root: &Path) -> PathBuf {
        root.join(&self.folder).join(format!("{}_depth.png", self.frame))
    }
    pub fn label_path(&self, root: &Path) -> PathBuf {
        root.join(&self.folder).join(format!("{}_label.png", self.frame))
    }
    pub fn cam_path(&self, root: &Path) -> PathBuf {
        root.join(&self.folder).join(format!("{}_cam.txt", self.frame))
    }
}

/// Which list of an export to read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Split {
    /// `train_<n>.txt`
    Train,
    /// `tst_<n>.txt`
    Test,
}

impl Split {
    fn prefix(self) -> &'static str {
        match self {
            Split::Train => "train_",
            Split::Test => "tst_",
        }
    }
}

/// Finds the one `train_<n>.txt` (or `tst_<n>.txt`) of an export.
pub fn find_list(root: &Path, split: Split) -> Result<PathBuf> {
    let entries = std::fs::read_dir(root).map_err(|e| Error::io(root, e))?;
    let mut found = Vec::new();
    for entry in entries {
        let entry = entry.map_err(|e| Error::io(root, e))?;
        let name = entry.file_name().to_string_lossy().into_owned();
        if let Some(rest) = name.strip_prefix(split.prefix()).and_then(|r| r.strip_suffix(".txt")) {
            if !rest.is_empty() && rest.chars().all(|c| c.is_ascii_digit()) {
                found.push(entry.path());
            }
        }
    }
    found.sort();
    match found.len() {
        1 => Ok(found.remove(0)),
        0 => Err(Error::format(root, format!("no {}<n>.txt list file in the export", split.prefix()))),
        _ => Err(Error::format(
            root,
            format!("several {}<n>.txt list files ({}); name one", split.prefix(), found.len()),
        )),
    }
}

/// Parses a list file with PlaneRecover's rules: one `SS FFFFFF` per line, a single space, LF
/// endings and a final newline (the original drops the last character of every frame id).
pub fn parse_list(path: &Path, text: &str) -> Result<Vec<Sample>> {
    if text.is_empty() {
        return Err(Error::format(path, "empty list"));
    }
    if !text.ends_with('\n') {
        return Err(Error::format(
            path,
            "the last line has no final newline (PlaneRecover would cut the last frame id)",
        ));
    }
    let mut samples = Vec::new();
    for (i, line) in text[..text.len() - 1].split('\n').enumerate() {
        let at = |msg: &str| Error::format(path, format!("line {}: {msg}: {line:?}", i + 1));
        if line.ends_with('\r') {
            return Err(at("CRLF line ending (expected LF)"));
        }
        let parts: Vec<&str> = line.split(' ').collect();
        if parts.len() != 2 || parts[0].is_empty() || parts[1].is_empty() {
            return Err(at("expected `<folder> <frame>` separated by exactly one space"));
        }
        let bad = |s: &str| s.contains(['/', '\\', '\t']) || s == "." || s == "..";
        if bad(parts[0]) || bad(parts[1]) {
            return Err(at("folder and frame must be plain names"));
        }
        samples.push(Sample { folder: parts[0].to_string(), frame: parts[1].to_string() });
    }
    Ok(samples)
}

/// Parses `_cam.txt`: one line of 9 comma-separated numbers, row-major K. Returns (fx, fy, cx, cy).
pub fn parse_cam(path: &Path, text: &str) -> Result<[f32; 4]> {
    let line = text.strip_suffix('\n').unwrap_or(text);
    if line.contains('\n') {
        return Err(Error::format(path, "more than one line (PlaneRecover reads one record of 9 numbers)"));
    }
    let fields: Vec<&str> = line.split(',').collect();
    if fields.len() != 9 {
        return Err(Error::format(path, format!("expected 9 comma-separated numbers, found {}", fields.len())));
    }
    let mut k = [0f64; 9];
    for (i, f) in fields.iter().enumerate() {
        k[i] = f
            .trim()
            .parse::<f64>()
            .map_err(|_| Error::format(path, format!("field {} ({f:?}) is not a number", i + 1)))?;
    }
    let zero = [1, 3, 6, 7];
    if zero.iter().any(|&i| k[i] != 0.0) || k[8] != 1.0 {
        return Err(Error::format(path, "expected K = fx,0,cx,0,fy,cy,0,0,1"));
    }
    if !(k[0] > 0.0 && k[4] > 0.0) || k.iter().any(|v| !v.is_finite()) {
        return Err(Error::format(path, "focal lengths must be positive and finite"));
    }
    Ok([k[0] as f32, k[4] as f32, k[2] as f32, k[5] as f32])
}

fn header(path: &Path) -> Result<(ImageFormat, u32, u32, ColorType)> {
    let reader = ImageReader::open(path).map_err(|e| Error::io(path, e))?;
    let reader = reader.with_guessed_format().map_err(|e| Error::io(path, e))?;
    let format = reader.format().ok_or_else(|| Error::format(path, "unknown image format"))?;
    let decoder = reader.into_decoder().map_err(|e| Error::image(path, e))?;
    let (w, h) = decoder.dimensions();
    Ok((format, w, h, decoder.color_type()))
}

/// A decoded sample at the export's size.
#[derive(Clone, Debug)]
pub struct SampleData {
    /// RGB, row-major, H·W·3.
    pub rgb: Vec<u8>,
    /// Metres, H·W (0 = no depth).
    pub depth: Vec<f32>,
    /// 0/1, H·W.
    pub label: Vec<u8>,
    /// (fx, fy, cx, cy)
    pub k: [f32; 4],
}

/// A validated export: the listed samples, all present with the right formats and one size.
#[derive(Debug)]
pub struct Export {
    pub root: PathBuf,
    pub list: PathBuf,
    pub samples: Vec<Sample>,
    pub height: usize,
    pub width: usize,
    cache: Mutex<HashMap<usize, SampleData>>,
    cache_budget: usize,
}

impl Export {
    /// Opens the export's `train_<n>.txt` or `tst_<n>.txt` and validates every sample.
    pub fn open(root: &Path, split: Split) -> Result<Export> {
        let list = find_list(root, split)?;
        Export::open_list(root, &list)
    }

    /// Opens an explicit list file and validates every sample: the four files exist, the image
    /// is an RGB JPEG, depth a 16-bit PNG, label an 8-bit grey PNG, all of one size (a multiple
    /// of 32), and the camera file parses. Every problem is reported with its sample.
    pub fn open_list(root: &Path, list: &Path) -> Result<Export> {
        let text = std::fs::read_to_string(list).map_err(|e| Error::io(list, e))?;
        let samples = parse_list(list, &text)?;
        let mut problems = Vec::new();
        let mut size: Option<(u32, u32, String)> = None;
        for s in &samples {
            if let Err(msg) = validate_sample(root, s, &mut size) {
                problems.push(format!("  sample `{} {}`: {msg}", s.folder, s.frame));
                if problems.len() >= 20 {
                    problems.push("  (stopped after 20 problems)".into());
                    break;
                }
            }
        }
        if !problems.is_empty() {
            return Err(Error::Export { root: root.to_path_buf(), problems });
        }
        let (w, h, _) = size.ok_or_else(|| Error::format(list, "the list names no samples"))?;
        if h as usize % SIZE_MULTIPLE != 0 || w as usize % SIZE_MULTIPLE != 0 {
            return Err(Error::format(
                list,
                format!("images are {w}×{h}; the network needs both sides to be multiples of {SIZE_MULTIPLE}"),
            ));
        }
        Ok(Export {
            root: root.to_path_buf(),
            list: list.to_path_buf(),
            samples,
            height: h as usize,
            width: w as usize,
            cache: Mutex::new(HashMap::new()),
            cache_budget: 1 << 30,
        })
    }

    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// Decodes sample `i` (cached while the decoded export fits in 1 GiB).
    pub fn load(&self, i: usize) -> Result<SampleData> {
        if let Ok(cache) = self.cache.lock() {
            if let Some(d) = cache.get(&i) {
                return Ok(d.clone());
            }
        }
        let s = &self.samples[i];
        let data = load_sample(&self.root, s, self.width, self.height)?;
        let bytes = data.rgb.len() + data.depth.len() * 4 + data.label.len();
        if let Ok(mut cache) = self.cache.lock() {
            if (cache.len() + 1) * bytes <= self.cache_budget {
                cache.insert(i, data.clone());
            }
        }
        Ok(data)
    }
}

fn validate_sample(root: &Path, s: &Sample, size: &mut Option<(u32, u32, String)>) -> Result<(), String> {
    let files = [s.image_path(root), s.depth_path(root), s.label_path(root), s.cam_path(root)];
    let missing: Vec<String> = files.iter().filter(|p| !p.is_file()).map(|p| p.display().to_string()).collect();
    if !missing.is_empty() {
        return Err(format!("missing {}", missing.join(", ")));
    }
    let (fmt, w, h, color) = header(&files[0]).map_err(|e| e.to_string())?;
    if fmt != ImageFormat::Jpeg || color != ColorType::Rgb8 {
        return Err(format!("{}: expected an RGB JPEG, found {fmt:?} {color:?}", files[0].display()));
    }
    match size {
        None => *size = Some((w, h, format!("{} {}", s.folder, s.frame))),
        Some((w0, h0, first)) if (*w0, *h0) != (w, h) => {
            return Err(format!(
                "{}: image is {w}×{h} but `{first}` is {w0}×{h0} (one size per export)",
                files[0].display()
            ));
        }
        _ => {}
    }
    let (fmt, dw, dh, color) = header(&files[1]).map_err(|e| e.to_string())?;
    if fmt != ImageFormat::Png || !matches!(color, ColorType::Rgb16 | ColorType::L16) {
        return Err(format!("{}: expected a 16-bit PNG (cm), found {fmt:?} {color:?}", files[1].display()));
    }
    if (dw, dh) != (w, h) {
        return Err(format!("{}: depth is {dw}×{dh}, image is {w}×{h}", files[1].display()));
    }
    let (fmt, lw, lh, color) = header(&files[2]).map_err(|e| e.to_string())?;
    if fmt != ImageFormat::Png || color != ColorType::L8 {
        return Err(format!("{}: expected an 8-bit grey PNG (0/1), found {fmt:?} {color:?}", files[2].display()));
    }
    if (lw, lh) != (w, h) {
        return Err(format!("{}: label is {lw}×{lh}, image is {w}×{h}", files[2].display()));
    }
    // Labels are small 8-bit maps: decode them now so a 0/255 export fails before training.
    let label = open_image(&files[2]).map_err(|e| e.to_string())?.into_luma8();
    check_label(&files[2], label.as_raw(), w as usize).map_err(|e| e.to_string())?;
    let cam = std::fs::read_to_string(&files[3]).map_err(|e| format!("{}: {e}", files[3].display()))?;
    parse_cam(&files[3], &cam).map_err(|e| e.to_string())?;
    Ok(())
}

fn open_image(path: &Path) -> Result<DynamicImage> {
    ImageReader::open(path)
        .map_err(|e| Error::io(path, e))?
        .with_guessed_format()
        .map_err(|e| Error::io(path, e))?
        .decode()
        .map_err(|e| Error::image(path, e))
}

/// PlaneRecover uses the label as a probability: every pixel must be 0 or 1.
fn check_label(path: &Path, label: &[u8], width: usize) -> Result<()> {
    match label.iter().position(|&v| v > 1) {
        None => Ok(()),
        Some(pos) => Err(Error::format(
            path,
            format!(
                "pixel (col {}, row {}) is {}; labels must be 0 (non-planar) or 1 (planar)",
                pos % width,
                pos / width,
                label[pos]
            ),
        )),
    }
}

/// Decodes one sample (already validated for presence and headers).
pub fn load_sample(root: &Path, s: &Sample, width: usize, height: usize) -> Result<SampleData> {
    let ip = s.image_path(root);
    let rgb = open_image(&ip)?.into_rgb8();
    if (rgb.width() as usize, rgb.height() as usize) != (width, height) {
        return Err(Error::format(&ip, format!("expected {width}×{height}")));
    }
    let dp = s.depth_path(root);
    let depth: Vec<f32> = match open_image(&dp)? {
        DynamicImage::ImageLuma16(d) => d.pixels().map(|p| p.0[0] as f32 / 100.0).collect(),
        DynamicImage::ImageRgb16(d) => d.pixels().map(|p| p.0[0] as f32 / 100.0).collect(),
        _ => return Err(Error::format(&dp, "expected a 16-bit PNG")),
    };
    if depth.len() != width * height {
        return Err(Error::format(&dp, format!("expected {width}×{height}")));
    }
    let lp = s.label_path(root);
    let label = match open_image(&lp)? {
        DynamicImage::ImageLuma8(l) => l.into_raw(),
        _ => return Err(Error::format(&lp, "expected an 8-bit grey PNG")),
    };
    if label.len() != width * height {
        return Err(Error::format(&lp, format!("expected {width}×{height}")));
    }
    check_label(&lp, &label, width)?;
    let cp = s.cam_path(root);
    let cam = std::fs::read_to_string(&cp).map_err(|e| Error::io(&cp, e))?;
    let k = parse_cam(&cp, &cam)?;
    Ok(SampleData { rgb: rgb.into_raw(), depth, label, k })
}

/// Per-axis weights of an area (box-filter) resize from `n` to `m` samples: for each output
/// index the source indices and the fraction of the output cell they cover.
fn area_weights(n: usize, m: usize) -> Vec<Vec<(usize, f32)>> {
    let scale = n as f64 / m as f64;
    (0..m)
        .map(|j| {
            let (a, b) = (j as f64 * scale, (j + 1) as f64 * scale);
            let mut w = Vec::new();
            let mut i = a.floor() as usize;
            while (i as f64) < b && i < n {
                let cover = (b.min(i as f64 + 1.0) - a.max(i as f64)) / scale;
                if cover > 1e-9 {
                    w.push((i, cover as f32));
                }
                i += 1;
            }
            w
        })
        .collect()
}

/// Area resize of a row-major H×W×C plane to NH×NW (what `tf.image.resize_area` does: every
/// output pixel is the mean of the source area it covers).
pub fn resize_area(src: &[f32], c: usize, h: usize, w: usize, nh: usize, nw: usize) -> Vec<f32> {
    let wx = area_weights(w, nw);
    let wy = area_weights(h, nh);
    let mut tmp = vec![0f32; h * nw * c];
    for y in 0..h {
        for (x, ws) in wx.iter().enumerate() {
            for ch in 0..c {
                tmp[(y * nw + x) * c + ch] = ws.iter().map(|&(i, f)| src[(y * w + i) * c + ch] * f).sum();
            }
        }
    }
    let mut out = vec![0f32; nh * nw * c];
    for (y, ws) in wy.iter().enumerate() {
        for x in 0..nw {
            for ch in 0..c {
                out[(y * nw + x) * c + ch] = ws.iter().map(|&(i, f)| tmp[(i * nw + x) * c + ch] * f).sum();
            }
        }
    }
    out
}

fn crop(src: &[f32], c: usize, w: usize, top: usize, left: usize, ch: usize, cw: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(ch * cw * c);
    for y in top..top + ch {
        out.extend_from_slice(&src[(y * w + left) * c..(y * w + left + cw) * c]);
    }
    out
}

/// A batch on the host, NCHW, ready to become tensors.
#[derive(Clone, Debug)]
pub struct Batch {
    pub b: usize,
    pub h: usize,
    pub w: usize,
    /// [B, 3, H, W] in [−1, 1].
    pub image: Vec<f32>,
    /// [B, 1, H, W] metres.
    pub depth: Vec<f32>,
    /// [B, 1, H, W] 0..1.
    pub label: Vec<f32>,
    pub intrinsics: Vec<[f32; 4]>,
}

impl Batch {
    pub fn image_tensor(&self, device: &Device) -> Tensor<4> {
        Tensor::from_data(TensorData::new(self.image.clone(), [self.b, 3, self.h, self.w]), device)
    }

    pub fn targets(&self, device: &Device) -> Targets {
        let shape = [self.b, 1, self.h, self.w];
        Targets {
            depth: Tensor::from_data(TensorData::new(self.depth.clone(), shape), device),
            label: Tensor::from_data(TensorData::new(self.label.clone(), shape), device),
            intrinsics: self.intrinsics.clone(),
        }
    }
}

/// Random scale + crop as PlaneRecover's loader: one (sx, sy) ~ U[1, max_scale] and one crop
/// offset per batch. None = no augmentation. `flip` (not in PlaneRecover) also mirrors half of
/// the batches left to right.
#[derive(Clone, Copy, Debug)]
pub struct Augment {
    pub max_scale: f64,
    pub flip: bool,
}

impl Default for Augment {
    fn default() -> Self {
        Augment { max_scale: 1.15, flip: false }
    }
}

/// Mirrors a row-major H×W×C image left to right.
fn mirror(v: &mut [f32], c: usize, w: usize) {
    for row in v.chunks_mut(w * c) {
        for x in 0..w / 2 {
            for ch in 0..c {
                row.swap(x * c + ch, (w - 1 - x) * c + ch);
            }
        }
    }
}

/// Assembles a batch from decoded samples. With `augment`, every sample is area-resized to
/// (⌊H·sy⌋, ⌊W·sx⌋) and cropped back to H × W at one random offset, the intrinsics following
/// (fx·sx', fy·sy', cx·sx' − left, cy·sy' − top) with sx' = ⌊W·sx⌋/W the scale actually applied.
pub fn make_batch(data: &[SampleData], h: usize, w: usize, augment: Option<Augment>, rng: &mut impl Rng) -> Batch {
    let b = data.len();
    let plan = augment.map(|a| {
        let sx = rng.random_range(1.0..=a.max_scale.max(1.0));
        let sy = rng.random_range(1.0..=a.max_scale.max(1.0));
        let nw = ((w as f64 * sx).floor() as usize).max(w);
        let nh = ((h as f64 * sy).floor() as usize).max(h);
        let left = rng.random_range(0..=nw - w);
        let top = rng.random_range(0..=nh - h);
        // Drawn last and only when asked, so runs without flips keep their random stream.
        let flip = a.flip && rng.random_bool(0.5);
        (nh, nw, top, left, flip)
    });
    let mut batch = Batch {
        b,
        h,
        w,
        image: Vec::with_capacity(b * 3 * h * w),
        depth: Vec::with_capacity(b * h * w),
        label: Vec::with_capacity(b * h * w),
        intrinsics: Vec::with_capacity(b),
    };
    // Samples are resized and cropped on the rayon pool; the randomness was drawn above, so the
    // batch does not depend on the thread count.
    let prepared: Vec<(Vec<f32>, Vec<f32>, Vec<f32>, [f32; 4])> = data
        .par_iter()
        .map(|d| {
            let rgb: Vec<f32> = d.rgb.iter().map(|&v| v as f32).collect();
            let label: Vec<f32> = d.label.iter().map(|&v| v as f32).collect();
            match plan {
                None => (rgb, d.depth.clone(), label, d.k),
                Some((nh, nw, top, left, flip)) => {
                    let rgb = crop(&resize_area(&rgb, 3, h, w, nh, nw), 3, nw, top, left, h, w);
                    let depth = crop(&resize_area(&d.depth, 1, h, w, nh, nw), 1, nw, top, left, h, w);
                    let label = crop(&resize_area(&label, 1, h, w, nh, nw), 1, nw, top, left, h, w);
                    let (sx, sy) = (nw as f32 / w as f32, nh as f32 / h as f32);
                    let mut k = [d.k[0] * sx, d.k[1] * sy, d.k[2] * sx - left as f32, d.k[3] * sy - top as f32];
                    // The original casts the resized image back to uint8 before normalising.
                    let mut rgb: Vec<f32> = rgb.into_iter().map(|v| v.round().clamp(0.0, 255.0)).collect();
                    let (mut depth, mut label) = (depth, label);
                    if flip {
                        mirror(&mut rgb, 3, w);
                        mirror(&mut depth, 1, w);
                        mirror(&mut label, 1, w);
                        // Column x becomes W−1−x on PlaneRecover's integer grid.
                        k[2] = (w - 1) as f32 - k[2];
                    }
                    (rgb, depth, label, k)
                }
            }
        })
        .collect();
    for (rgb, depth, label, k) in prepared {
        for ch in 0..3 {
            batch.image.extend(rgb.iter().skip(ch).step_by(3).map(|&v| v / 255.0 * 2.0 - 1.0));
        }
        batch.depth.extend(depth);
        batch.label.extend(label);
        batch.intrinsics.push(k);
    }
    batch
}

/// An RGB image (H·W·3, u8) as a [1, 3, H, W] network input in [−1, 1].
pub fn image_input(rgb: &[u8], h: usize, w: usize, device: &Device) -> Tensor<4> {
    let mut v = Vec::with_capacity(3 * h * w);
    for ch in 0..3 {
        v.extend(rgb.iter().skip(ch).step_by(3).map(|&x| x as f32 / 255.0 * 2.0 - 1.0));
    }
    Tensor::from_data(TensorData::new(v, [1, 3, h, w]), device)
}
