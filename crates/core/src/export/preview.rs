//! Pictures a person checks: per frame a side-by-side PNG (image | planes in their global-id
//! colours with boundaries | depth on a log colour scale, black = no depth), a contact sheet, and
//! `index.html` with the per-frame quality records as a table and an SVG plot over the sequence.
use super::colour::{depth_colour, depth_t, plane_colour};
use super::outdir::OutDir;
use super::project::{Propagated, PropagatedFrame};
use super::resize::{area_resize, Fit, Resample, Size};
use super::Progress;
use crate::error::{Error, Result};
use image::{GrayImage, Rgb, RgbImage};
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

#[derive(Clone, Debug, serde::Serialize)]
pub struct PreviewOptions {
    /// Width of each of the three panels, pixels.
    pub panel_width: u32,
    /// Depth colour scale (log), metres.
    pub depth_near: f64,
    pub depth_far: f64,
    pub sheet_columns: u32,
    /// At most this many frames on the contact sheet (spread over the sequence).
    pub sheet_frames: usize,
    /// Not part of the manifest: a re-run with it writes the same bytes.
    #[serde(skip)]
    pub overwrite: bool,
    /// Changes to the project's settings (`--set`), applied when it is opened.
    #[serde(skip)]
    pub overrides: crate::project::Overrides,
}

impl Default for PreviewOptions {
    fn default() -> Self {
        PreviewOptions {
            panel_width: 400,
            depth_near: 1.0,
            depth_far: 80.0,
            sheet_columns: 4,
            sheet_frames: 24,
            overwrite: false,
            overrides: crate::project::Overrides::none(),
        }
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct PreviewReport {
    pub frames: usize,
    /// Frames without output (never propagated, or missing on disk).
    pub missing: usize,
    /// Frames out of every key frame's reach, or skipped by propagation.
    pub left_out: usize,
    pub flagged: usize,
    pub files: usize,
}

const GAP: u32 = 4;

/// The three panels of one frame.
pub fn side_by_side(p: &Propagated, f: &PropagatedFrame, opts: &PreviewOptions) -> Result<RgbImage> {
    let cam = p.camera(f);
    let pw = opts.panel_width.max(16);
    let ph = ((cam.height as f64 * pw as f64 / cam.width as f64).round() as u32).max(1);
    let size = Size::new(ph, pw);
    let rs = Resample::new(cam, size, Fit::Stretch)?;
    let img = p.image(f)?;
    let small = area_resize(&img, [0.0, 0.0, img.width() as f64, img.height() as f64], size);
    let labels_full = p.labels(f)?;
    let labels =
        GrayImage::from_raw(pw, ph, rs.nearest(labels_full.as_raw(), labels_full.width(), labels_full.height(), 0))
            .ok_or_else(|| Error::Invalid("label buffer".into()))?;
    let mut colour_of = [None; 256];
    for l in &f.planes.labels {
        colour_of[l.label as usize] = Some(plane_colour(l.plane_id));
    }
    let mut seg = RgbImage::new(pw, ph);
    for y in 0..ph {
        for x in 0..pw {
            let v = labels.get_pixel(x, y).0[0];
            let base = small.get_pixel(x, y).0;
            let edge = (x + 1 < pw && labels.get_pixel(x + 1, y).0[0] != v)
                || (y + 1 < ph && labels.get_pixel(x, y + 1).0[0] != v);
            let px = match colour_of[v as usize] {
                _ if edge => [20, 20, 20],
                Some(c) => [0, 1, 2].map(|i| (0.3 * base[i] as f64 + 0.7 * c[i] as f64) as u8),
                None => {
                    let g = (base[0] as u32 + base[1] as u32 + base[2] as u32) / 3;
                    [(g / 2 + 40) as u8; 3]
                }
            };
            seg.put_pixel(x, y, Rgb(px));
        }
    }
    let mut depth = RgbImage::new(pw, ph);
    if let Some(map) = p.depth_metres(f)? {
        let d = rs.nearest(&map.0.data, map.width() as u32, map.height() as u32, 0.0f32);
        for (i, z) in d.iter().enumerate() {
            if *z > 0.0 {
                let c = depth_colour(depth_t(*z as f64, opts.depth_near, opts.depth_far));
                depth.put_pixel(i as u32 % pw, i as u32 / pw, Rgb(c));
            }
        }
    }
    let mut out = RgbImage::from_pixel(3 * pw + 2 * GAP, ph, Rgb([255, 255, 255]));
    for (k, panel) in [&small, &seg, &depth].into_iter().enumerate() {
        image::imageops::replace(&mut out, panel, (k as u32 * (pw + GAP)) as i64, 0);
    }
    Ok(out)
}

pub fn preview(project: &Path, out: &Path, opts: &PreviewOptions, progress: &dyn Progress) -> Result<PreviewReport> {
    let p = Propagated::open(project, &opts.overrides, true)?;
    let dir = OutDir::prepare(out, opts.overwrite)?;
    progress.start(p.frames.len() as u64, "preview");
    let sheet_pick: Vec<usize> = spread(p.frames.len(), opts.sheet_frames.max(1));
    let thumbs: Vec<Option<RgbImage>> = p
        .frames
        .par_iter()
        .enumerate()
        .map(|(i, f)| {
            let img = side_by_side(&p, f, opts)?;
            dir.write(&format!("frames/{}.png", f.stem), &super::planerecover::rgb_png(&img)?)?;
            progress.advance(1);
            Ok(sheet_pick.binary_search(&i).is_ok().then(|| {
                let s = Size::new((img.height() / 2).max(1), (img.width() / 2).max(1));
                area_resize(&img, [0.0, 0.0, img.width() as f64, img.height() as f64], s)
            }))
        })
        .collect::<Result<_>>()?;
    progress.finish();
    let thumbs: Vec<(usize, RgbImage)> =
        thumbs.into_iter().enumerate().filter_map(|(i, t)| t.map(|t| (i, t))).collect();
    if let Some((_, first)) = thumbs.first() {
        let cols = opts.sheet_columns.max(1);
        let rows = (thumbs.len() as u32).div_ceil(cols);
        let (tw, th) = (first.width(), first.height());
        let mut sheet = RgbImage::from_pixel(cols * (tw + GAP) + GAP, rows * (th + GAP) + GAP, Rgb([255, 255, 255]));
        for (k, (_, t)) in thumbs.iter().enumerate() {
            let (c, r) = (k as u32 % cols, k as u32 / cols);
            image::imageops::replace(&mut sheet, t, (GAP + c * (tw + GAP)) as i64, (GAP + r * (th + GAP)) as i64);
        }
        dir.write("contact_sheet.png", &super::planerecover::rgb_png(&sheet)?)?;
    }
    let sheet_stems: Vec<&str> = thumbs.iter().map(|(i, _)| p.frames[*i].stem.as_str()).collect();
    dir.write("index.html", report_html(&p, opts, &sheet_stems).as_bytes())?;
    let flagged = p.frames.iter().filter(|f| f.planes.quality.review).count();
    let files = dir.finish("preview", serde_json::json!({"options": opts, "frames": p.frames.len()}))? + 1;
    Ok(PreviewReport {
        frames: p.frames.len(),
        missing: p.missing.len(),
        left_out: p.out_of_reach.len() + p.skipped.len(),
        flagged,
        files,
    })
}

/// `k` indices spread evenly over 0..n.
fn spread(n: usize, k: usize) -> Vec<usize> {
    if n <= k {
        return (0..n).collect();
    }
    let mut v: Vec<usize> = (0..k).map(|i| i * (n - 1) / (k - 1).max(1)).collect();
    v.dedup();
    v
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

fn mean_coverage(q: &crate::records::Quality) -> Option<f64> {
    (!q.coverage.is_empty()).then(|| q.coverage.values().sum::<f64>() / q.coverage.len() as f64)
}

fn report_html(p: &Propagated, opts: &PreviewOptions, sheet: &[&str]) -> String {
    let mut h = String::new();
    let title = format!("planeforge preview: {}", p.dir.display());
    let flagged = p.frames.iter().filter(|f| f.planes.quality.review).count();
    let _ = write!(
        h,
        "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>{t}</title>\n<style>\
         body{{font-family:sans-serif;margin:1.5em;color:#222}} table{{border-collapse:collapse;font-size:13px}}\
         td,th{{border:1px solid #ccc;padding:3px 6px;text-align:right}} th{{background:#eee}} td.l{{text-align:left}}\
         tr.flag{{background:#fde2e2}} img{{max-width:100%}} .legend span{{margin-right:1.2em}}</style></head><body>\n\
         <h1>{t}</h1>\n<p>{n} propagated frames ({m} without output), {flagged} flagged for review, scale {s:.6} m per \
         model unit ({src}). Panels: image | planes (colour = global plane id) | depth, log scale {near}–{far} m, black = no depth.</p>\n",
        t = esc(&title),
        n = p.frames.len(),
        m = p.missing.len(),
        s = p.scale,
        src = esc(&p.scale_source),
        near = opts.depth_near,
        far = opts.depth_far,
    );
    h.push_str(&plot_svg(p));
    if !sheet.is_empty() {
        h.push_str("<h2>Contact sheet</h2>\n<p><img src=\"contact_sheet.png\" alt=\"contact sheet\"></p>\n");
    }
    h.push_str(
        "<h2>Frames</h2>\n<table><tr><th>frame</th><th>planes</th><th>planar</th><th>mean coverage</th>\
         <th>residual (m)</th><th>depth-consistent</th><th>key frames</th><th>key distance</th><th>review</th></tr>\n",
    );
    for f in &p.frames {
        let q = &f.planes.quality;
        let _ = writeln!(
            h,
            "<tr{cls}><td class=\"l\"><a href=\"frames/{s}.png\">{s}</a></td><td>{np}</td><td>{pf:.3}</td><td>{cov}</td>\
             <td>{res:.4}</td><td>{dc:.3}</td><td class=\"l\">{kf}</td><td>{kd}</td><td class=\"l\">{rv}</td></tr>",
            cls = if q.review { " class=\"flag\"" } else { "" },
            s = esc(&f.stem),
            np = f.planes.labels.len(),
            pf = q.planar_fraction,
            cov = mean_coverage(q).map_or("–".into(), |c| format!("{c:.3}")),
            res = q.mean_abs_residual_m,
            dc = q.depth_consistent_fraction,
            kf = esc(&q.source_key_frames.join(" ")),
            kd = q.key_distance,
            rv = if q.review { format!("yes: {}", esc(&q.review_reasons.join("; "))) } else { "no".into() },
        );
    }
    h.push_str("</table>\n</body></html>\n");
    h
}

/// Planar fraction, depth-consistent fraction and mean coverage (0–1, left axis), mean residual
/// (right axis), review flags as red marks, over the frame index.
fn plot_svg(p: &Propagated) -> String {
    let (w, h, l, r, t, b) = (900.0, 260.0, 50.0, 60.0, 20.0, 35.0);
    let xs: Vec<f64> = p.frames.iter().map(|f| f.index as f64).collect();
    let (x0, x1) = (xs.first().copied().unwrap_or(0.0), xs.last().copied().unwrap_or(1.0).max(xs[0] + 1.0));
    let res_max = p.frames.iter().map(|f| f.planes.quality.mean_abs_residual_m).fold(0.1, f64::max);
    let px = |x: f64| l + (x - x0) / (x1 - x0) * (w - l - r);
    let py = |v: f64| t + (1.0 - v.clamp(0.0, 1.0)) * (h - t - b);
    let mut s = format!("<h2>Quality over the sequence</h2>\n<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" font-size=\"11\">\n");
    let _ = writeln!(
        s,
        "<rect x=\"{l}\" y=\"{t}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#999\"/>",
        w - l - r,
        h - t - b
    );
    for k in 0..=4 {
        let v = k as f64 / 4.0;
        let _ = writeln!(
            s,
            "<line x1=\"{l}\" x2=\"{}\" y1=\"{y}\" y2=\"{y}\" stroke=\"#eee\"/><text x=\"{}\" y=\"{}\" text-anchor=\"end\">{v:.2}</text>\
             <text x=\"{}\" y=\"{}\">{:.3}</text>",
            w - r,
            l - 4.0,
            py(v) + 4.0,
            w - r + 4.0,
            py(v) + 4.0,
            v * res_max,
            y = py(v)
        );
    }
    let ticks = 8.min(p.frames.len().max(1));
    for k in 0..=ticks {
        let x = x0 + (x1 - x0) * k as f64 / ticks as f64;
        let _ = writeln!(s, "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">{}</text>", px(x), h - b + 14.0, x.round());
    }
    let _ =
        writeln!(s, "<text x=\"{}\" y=\"{}\" text-anchor=\"middle\">frame index</text>", (l + w - r) / 2.0, h - 4.0);
    let series: [(&str, &str, Box<dyn Fn(&PropagatedFrame) -> Option<f64>>); 4] = [
        ("planar fraction", "#1f77b4", Box::new(|f| Some(f.planes.quality.planar_fraction))),
        ("depth-consistent", "#2ca02c", Box::new(|f| Some(f.planes.quality.depth_consistent_fraction))),
        ("mean coverage", "#ff7f0e", Box::new(|f| mean_coverage(&f.planes.quality))),
        (
            "residual (right axis, m)",
            "#d62728",
            Box::new(move |f| Some(f.planes.quality.mean_abs_residual_m / res_max)),
        ),
    ];
    let mut legend = String::from("<p class=\"legend\">");
    for (name, colour, get) in &series {
        let pts: Vec<String> =
            p.frames.iter().filter_map(|f| get(f).map(|v| format!("{:.1},{:.1}", px(f.index as f64), py(v)))).collect();
        let dash = if name.starts_with("residual") { " stroke-dasharray=\"4 3\"" } else { "" };
        let _ = writeln!(
            s,
            "<polyline fill=\"none\" stroke=\"{colour}\" stroke-width=\"1.5\"{dash} points=\"{}\"/>",
            pts.join(" ")
        );
        let _ = write!(legend, "<span style=\"color:{colour}\">&#9644; {name}</span>");
    }
    for f in p.frames.iter().filter(|f| f.planes.quality.review) {
        let _ = writeln!(
            s,
            "<rect x=\"{:.1}\" y=\"{}\" width=\"3\" height=\"8\" fill=\"#d00\"><title>{} flagged</title></rect>",
            px(f.index as f64) - 1.5,
            t + 2.0,
            esc(&f.stem)
        );
    }
    legend.push_str("<span style=\"color:#d00\">&#9646; review flag</span></p>\n");
    s.push_str("</svg>\n");
    s.push_str(&legend);
    s
}
