//! Assisted labelling, what the UI asks while a person labels a frame: click-to-fit with
//! positive and negative clicks, proposals that respect the labels already drawn, brush and
//! eraser strokes, and outlines of masks (fit answers, proposals, "fix") simplified into polygons
//! a person can edit.
//!
//! Planes are grown in the halved maps (see [`crate::coarse`]); their regions are then refined on
//! the full maps' grid against the frame's image (`detect::refine`), and outlined there.
use crate::project::Project;
use planeforge_colmap::MapKind;
use planeforge_core::detect::refine::{self, Click, ClickOutcome, ImageGrid, RefineSettings};
use planeforge_core::detect::{self, DetectSettings};
use planeforge_core::export::contour::{self, Outline, Polygons};
use planeforge_core::fit::fit_region;
use planeforge_core::labels::raster::{rasterise, LabelledPlane, Mask};
use planeforge_core::labels::LabelFile;
use planeforge_core::plane::Plane;
use planeforge_core::propagate::FrameMaps;
use planeforge_core::scene::MapType;
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Mutex};

/// Frames whose image grids are kept in memory.
const IMAGES_CACHED: usize = 3;

/// Width of strip thumbnails, pixels.
pub const THUMB_WIDTH: u32 = 160;

/// Caches of the assisted-labelling routes (the project's files do not change under them except
/// label files, which are keyed by their version).
#[derive(Default)]
pub struct Caches {
    images: Mutex<VecDeque<(usize, Arc<ImageGrid>)>>,
    thumbs: Mutex<HashMap<usize, Arc<Vec<u8>>>>,
    /// (frame, label file version) → that file's plane fits.
    fits: Mutex<HashMap<(usize, String), Arc<Vec<PlaneFit>>>>,
}

/// A plane fitted for a region, a click or a proposal.
#[derive(Serialize, Debug, Clone)]
pub struct FitAnswer {
    /// Camera-frame plane [nx, ny, nz, d] (metres).
    pub plane_cam: [f64; 4],
    /// World plane [nx, ny, nz, d] (metric world of the project).
    pub plane_world: [f64; 4],
    pub inlier_ratio: f64,
    pub rms_m: f64,
    /// Area of the region, image pixels.
    pub pixels: usize,
    /// False while the project's metric scale cannot be resolved (e.g. `camera_height` before a
    /// road is labelled): then planes and errors are in model units.
    pub metric: bool,
    /// Outline polygons in image pixel coordinates (click and proposal fits), simplified.
    pub polygons: Vec<Vec<[f64; 2]>>,
    /// Hole polygons of the outline (image pixels).
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub holes: Vec<Vec<[f64; 2]>>,
    /// The class the plane's normal suggests: `road` (ground-like) or `facade` (upright).
    pub suggested_class: &'static str,
    /// Proposals: the labelled plane this one continues (same plane, same kind of class).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub merge_into: Option<u32>,
    /// Click fits: what each positive and negative click did, in request order.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub clicks: Vec<ClickReport>,
}

#[derive(Serialize, Debug, Clone)]
pub struct ClickReport {
    pub positive: bool,
    /// Grown by depth from the click (its depth is on the plane).
    pub on_plane: bool,
    /// Its depth is off the plane: a positive click there adds nothing.
    pub off_plane: bool,
    /// Pixels (of the full maps) its flood through similar colour added or took away.
    pub pixels: usize,
}

/// One plane of a frame's labels as the UI sends it (image pixels).
#[derive(Deserialize, Debug, Clone)]
pub struct PlaneRegions {
    pub plane_id: u32,
    #[serde(default)]
    pub class: String,
    #[serde(default)]
    pub regions: Vec<Vec<[f64; 2]>>,
    #[serde(default)]
    pub holes: Vec<Vec<[f64; 2]>>,
}

/// Click-to-fit: the clicked pixel, extra clicks (image pixels), whether to refine at image edges.
#[derive(Deserialize, Debug, Clone)]
pub struct FitPrompt {
    pub seed: [f64; 2],
    #[serde(default)]
    pub positive: Vec<[f64; 2]>,
    #[serde(default)]
    pub negative: Vec<[f64; 2]>,
    #[serde(default = "yes")]
    pub refine: bool,
}

fn yes() -> bool {
    true
}

/// A brush (or eraser) stroke: a polyline of image pixels painted with a round brush.
#[derive(Deserialize, Debug, Clone)]
pub struct Stroke {
    pub points: Vec<[f64; 2]>,
    pub radius: f64,
    #[serde(default)]
    pub erase: bool,
}

/// A saved plane's fit, as the plane list shows it.
#[derive(Serialize, Debug, Clone)]
pub struct PlaneFit {
    pub plane_id: u32,
    pub class: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fit: Option<FitAnswer>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// Painted polygons of one plane.
#[derive(Serialize, Debug, Clone)]
pub struct Painted {
    pub regions: Vec<Vec<[f64; 2]>>,
    pub holes: Vec<Vec<[f64; 2]>>,
    /// Area of the painted plane, image pixels.
    pub pixels: usize,
}

/// The class a camera-frame plane's normal suggests (the camera's y axis points down): ground-like
/// planes are road, the rest facade; a person corrects it.
pub fn suggested_class(plane_cam: &[f64; 4]) -> &'static str {
    if plane_cam[1].abs() > 0.8 {
        "road"
    } else {
        "facade"
    }
}

/// Classes that name the same kind of surface: a proposal joins a labelled plane only when its
/// suggested class is of the labelled plane's kind.
fn class_kind(class: &str) -> &str {
    match class {
        "road" | "sidewalk" | "kerb" | "ramp" | "ground" | "floor" | "parking" => "ground",
        "facade" | "wall" | "window" | "door" | "fence" => "upright",
        other => other,
    }
}

/// Polygon simplification for image pixels: `outline` with the tolerance and areas of
/// [`Outline::default`] given in image pixels, for a mask of `sx` × `sy` image pixels a pixel.
fn outline_in_image(mask: &Mask, sx: f64, sy: f64, base: Outline) -> Polygons {
    let per = (sx * sy).max(1e-9);
    let o = Outline {
        tolerance_px: base.tolerance_px / sx.max(sy).max(1e-9),
        min_area_px: ((base.min_area_px as f64 / per).ceil() as usize).max(1),
        ..base
    };
    let (p, _) = contour::outline(mask, &o);
    let scale = |ring: Vec<[f64; 2]>| ring.into_iter().map(|[x, y]| [round2(x * sx), round2(y * sy)]).collect();
    Polygons { regions: p.regions.into_iter().map(scale).collect(), holes: p.holes.into_iter().map(scale).collect() }
}

fn round2(v: f64) -> f64 {
    (v * 100.0).round() / 100.0
}

fn angle_deg(a: &Plane, b: &Plane) -> f64 {
    a.n.dot(&b.n).abs().min(1.0).acos().to_degrees()
}

impl Project {
    /// Plane growing and proposals as the project's fit settings configure them.
    pub fn detect_settings(&self) -> DetectSettings {
        DetectSettings {
            max_depth_m: self.settings().fit.max_depth_m,
            seed: self.settings().fit.seed,
            ..DetectSettings::default()
        }
    }

    /// The frame's image on the grid of its full maps.
    pub fn image_grid(&self, index: usize, maps: &FrameMaps) -> anyhow::Result<Arc<ImageGrid>> {
        if let Ok(c) = self.assist.images.lock() {
            if let Some((_, g)) = c.iter().find(|(i, g)| *i == index && g.width == maps.width()) {
                return Ok(g.clone());
            }
        }
        let path = self.image_path(index)?;
        let img = image::open(&path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?.to_rgb8();
        let grid = Arc::new(ImageGrid::new(&img, maps.width(), maps.height()));
        if let Ok(mut c) = self.assist.images.lock() {
            c.retain(|(i, _)| *i != index);
            c.push_front((index, grid.clone()));
            c.truncate(IMAGES_CACHED);
        }
        Ok(grid)
    }

    /// Reads what click-to-fit on this frame needs (maps, halved maps, image grid), so the first
    /// click does not wait for it.
    pub fn warm(&self, index: usize) {
        if let (Ok(Some(full)), Ok(Some(_))) = (self.maps(index), self.proposal_maps(index)) {
            let _ = self.image_grid(index, &full);
        }
    }

    /// The answer for a plane with its region `mask` on `maps`; `stats` is the mask the fit
    /// statistics are computed on (with `stats_maps`), `outline` whether to send polygons.
    fn answer(
        &self,
        index: usize,
        plane_cam: &Plane,
        mask: &Mask,
        mask_maps: &FrameMaps,
        stats: (&Mask, &FrameMaps),
        outline: bool,
    ) -> FitAnswer {
        let f = &self.scene().frames[index];
        let metric = self.metric();
        let pose = metric.clone().unwrap_or_else(|| self.labelling_metric()).pose(&f.cam_from_world);
        let world = plane_cam.to_world(&pose);
        let (sm, smaps) = stats;
        let fit = fit_region(sm, &smaps.depth, smaps.normals.as_ref(), &smaps.camera, 1.0, &self.settings().fit).ok();
        let (sx, sy) =
            (f.camera.width as f64 / mask_maps.width() as f64, f.camera.height as f64 / mask_maps.height() as f64);
        let polys = if outline { outline_in_image(mask, sx, sy, Outline::default()) } else { Polygons::default() };
        let cam = plane_cam.to_array();
        FitAnswer {
            plane_cam: cam,
            plane_world: world.to_array(),
            inlier_ratio: fit.as_ref().map_or(0.0, |s| s.inlier_ratio),
            rms_m: fit.as_ref().map_or(0.0, |s| s.rms),
            pixels: (mask.count() as f64 * sx * sy).round() as usize,
            metric: metric.is_some(),
            polygons: polys.regions,
            holes: polys.holes,
            suggested_class: suggested_class(&cam),
            merge_into: None,
            clicks: Vec::new(),
        }
    }

    /// Click-to-fit: the plane grown from the image pixel (x, y).
    pub fn fit_seed(&self, index: usize, x: f64, y: f64) -> anyhow::Result<Option<FitAnswer>> {
        self.fit_prompted(index, &FitPrompt { seed: [x, y], positive: Vec::new(), negative: Vec::new(), refine: true })
    }

    /// Click-to-fit with extra clicks: the plane grown from the seed pixel, grown further from
    /// positive clicks on it, refined at image edges, with the parts negative clicks name taken
    /// away.
    pub fn fit_prompted(&self, index: usize, prompt: &FitPrompt) -> anyhow::Result<Option<FitAnswer>> {
        let Some(coarse) = self.proposal_maps(index)? else { anyhow::bail!("the frame has no depth map") };
        let f = &self.scene().frames[index];
        let (iw, ih) = (f.camera.width as f64, f.camera.height as f64);
        let to_grid = |p: [f64; 2], w: usize, h: usize| -> Option<(usize, usize)> {
            let c = (p[0] / iw * w as f64).floor();
            let r = (p[1] / ih * h as f64).floor();
            (c >= 0.0 && r >= 0.0 && c < w as f64 && r < h as f64).then_some((c as usize, r as usize))
        };
        let Some(seed) = to_grid(prompt.seed, coarse.width(), coarse.height()) else { return Ok(None) };
        // Positive clicks outside the image are dropped; the rest keep their order.
        let pos: Vec<(usize, usize)> =
            prompt.positive.iter().filter_map(|&p| to_grid(p, coarse.width(), coarse.height())).collect();
        let ds = self.detect_settings();
        let Some(grown) =
            detect::grow_prompted(&coarse.depth, coarse.normals.as_ref(), &coarse.camera, seed, &pos, None, &ds)
        else {
            return Ok(None);
        };
        if !prompt.refine {
            return Ok(Some(self.answer(index, &grown.plane, &grown.mask, &coarse, (&grown.mask, &coarse), true)));
        }
        let Some(full) = self.maps(index)? else { anyhow::bail!("the frame has no depth map") };
        let grid = self.image_grid(index, &full)?;
        let (fw, fh) = (full.width(), full.height());
        let mut clicks = Vec::new();
        let mut reports = Vec::new();
        let mut k = 0;
        for &p in &prompt.positive {
            let Some((c, r)) = to_grid(p, fw, fh) else { continue };
            if to_grid(p, coarse.width(), coarse.height()).is_none() {
                continue;
            }
            let on = grown.on_plane.get(k).copied().unwrap_or(false);
            clicks.push(Click { col: c, row: r, positive: true, grown: on });
            reports.push(ClickReport { positive: true, on_plane: on, off_plane: false, pixels: 0 });
            k += 1;
        }
        for &p in &prompt.negative {
            let Some((c, r)) = to_grid(p, fw, fh) else { continue };
            clicks.push(Click { col: c, row: r, positive: false, grown: false });
            reports.push(ClickReport { positive: false, on_plane: false, off_plane: false, pixels: 0 });
        }
        let refined = refine::refine(
            &grown.mask,
            &grown.plane,
            &full.depth,
            &full.camera,
            &grid,
            &clicks,
            None,
            &ds,
            &RefineSettings::default(),
        );
        for (rep, out) in reports.iter_mut().zip(&refined.clicks) {
            let ClickOutcome { pixels, off_plane } = *out;
            rep.pixels = pixels;
            rep.off_plane = off_plane;
        }
        if refined.mask.count() == 0 {
            return Ok(None);
        }
        let mut a = self.answer(index, &grown.plane, &refined.mask, &full, (&grown.mask, &coarse), true);
        a.clicks = reports;
        Ok(Some(a))
    }

    /// The plane of polygons (image pixels) minus holes.
    pub fn fit_polygons(
        &self,
        index: usize,
        regions: Vec<Vec<[f64; 2]>>,
        holes: Vec<Vec<[f64; 2]>>,
    ) -> anyhow::Result<Result<FitAnswer, String>> {
        let Some(maps) = self.maps(index)? else { anyhow::bail!("the frame has no depth map") };
        let f = &self.scene().frames[index];
        let lp = LabelledPlane { plane_id: 0, class: String::new(), regions, holes };
        let mask = rasterise(&lp, f.camera.width as u32, f.camera.height as u32, maps.width(), maps.height());
        match fit_region(&mask, &maps.depth, maps.normals.as_ref(), &maps.camera, 1.0, &self.settings().fit) {
            Ok(fit) => Ok(Ok(self.answer(index, &fit.plane_cam, &mask, &maps, (&mask, &maps), false))),
            Err(e) => Ok(Err(e.to_string())),
        }
    }

    /// The dominant planes of a frame, largest first.
    pub fn propose(&self, index: usize, max_planes: usize) -> anyhow::Result<Vec<FitAnswer>> {
        self.propose_with(index, max_planes, &[], true)
    }

    /// The dominant planes among the pixels `labelled` does not cover, largest first, refined at
    /// image edges (unless `refine` is false) without taking labelled pixels; a proposal on the
    /// plane of a labelled plane whose class is of the kind the proposal suggests says so in
    /// `merge_into`.
    pub fn propose_with(
        &self,
        index: usize,
        max_planes: usize,
        labelled: &[PlaneRegions],
        refine: bool,
    ) -> anyhow::Result<Vec<FitAnswer>> {
        let Some(coarse) = self.proposal_maps(index)? else { anyhow::bail!("the frame has no depth map") };
        let f = &self.scene().frames[index];
        let (iw, ih) = (f.camera.width as u32, f.camera.height as u32);
        let ds = self.detect_settings();
        let raster = |p: &PlaneRegions, w: usize, h: usize| {
            let lp = LabelledPlane {
                plane_id: p.plane_id,
                class: p.class.clone(),
                regions: p.regions.clone(),
                holes: p.holes.clone(),
            };
            rasterise(&lp, iw, ih, w, h)
        };
        let union = |w: usize, h: usize| {
            let mut m = Mask::new(w, h);
            for p in labelled {
                for (a, b) in m.data.iter_mut().zip(raster(p, w, h).data) {
                    *a |= b;
                }
            }
            m
        };
        let taken = union(coarse.width(), coarse.height());
        // The labelled planes' own planes, fitted in the halved maps.
        let own: Vec<(u32, String, Plane)> = labelled
            .iter()
            .filter_map(|p| {
                let m = raster(p, coarse.width(), coarse.height());
                let fit =
                    fit_region(&m, &coarse.depth, coarse.normals.as_ref(), &coarse.camera, 1.0, &self.settings().fit)
                        .ok()?;
                Some((p.plane_id, p.class.clone(), fit.plane_cam))
            })
            .collect();
        let found = detect::propose_planes_excluding(
            &coarse.depth,
            coarse.normals.as_ref(),
            &coarse.camera,
            max_planes,
            Some(&taken),
            &ds,
        );
        let full = if refine { self.maps(index)? } else { None };
        let grid = match &full {
            Some(m) => Some(self.image_grid(index, m)?),
            None => None,
        };
        let mut claimed = full.as_ref().map(|m| union(m.width(), m.height()));
        let min_pixels = ds.min_pixels.max(3);
        let mut out = Vec::new();
        for (plane, mask) in &found {
            let mut a = match (&full, &grid, claimed.as_mut()) {
                (Some(full), Some(grid), Some(claimed)) => {
                    let r = refine::refine(
                        mask,
                        plane,
                        &full.depth,
                        &full.camera,
                        grid,
                        &[],
                        Some(claimed),
                        &ds,
                        &RefineSettings::default(),
                    );
                    let scale = (full.width() * full.height()) as f64 / (coarse.width() * coarse.height()) as f64;
                    if (r.mask.count() as f64) < min_pixels as f64 * scale {
                        continue;
                    }
                    for (c, &m) in claimed.data.iter_mut().zip(&r.mask.data) {
                        *c |= m;
                    }
                    self.answer(index, plane, &r.mask, full, (mask, &coarse), true)
                }
                _ => self.answer(index, plane, mask, &coarse, (mask, &coarse), true),
            };
            let kind = class_kind(a.suggested_class);
            a.merge_into = own
                .iter()
                .filter(|(_, class, _)| class_kind(class) == kind)
                .filter(|(_, _, p)| angle_deg(p, plane) <= 10.0)
                .filter_map(|(id, _, p)| {
                    detect::plane_agreement(&coarse.depth, &coarse.camera, mask, p, &ds).map(|g| (*id, g))
                })
                .filter(|(_, g)| *g <= 1.5)
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(id, _)| id);
            out.push(a);
        }
        Ok(out)
    }

    /// One plane's polygons (image pixels) with brush strokes painted in or erased, outlined
    /// again; the strokes apply in order.
    pub fn paint(
        &self,
        index: usize,
        regions: Vec<Vec<[f64; 2]>>,
        holes: Vec<Vec<[f64; 2]>>,
        strokes: &[Stroke],
    ) -> Painted {
        let f = &self.scene().frames[index];
        let (w, h) = (f.camera.width as usize, f.camera.height as usize);
        let lp = LabelledPlane { plane_id: 0, class: String::new(), regions, holes };
        let mut mask = rasterise(&lp, w as u32, h as u32, w, h);
        for s in strokes {
            paint_stroke(&mut mask, s);
        }
        let o = Outline { min_area_px: 4, max_regions: 64, min_share: 0.0, ..Outline::default() };
        let polys = outline_in_image(&mask, 1.0, 1.0, o);
        Painted { regions: polys.regions, holes: polys.holes, pixels: mask.count() }
    }

    /// The fits of a frame's saved planes, cached by the label file's version.
    pub fn plane_fits(&self, index: usize) -> Arc<Vec<PlaneFit>> {
        let Ok((Some(bytes), tag)) = self.read_labels(index) else { return Arc::new(Vec::new()) };
        if let Ok(c) = self.assist.fits.lock() {
            if let Some(v) = c.get(&(index, tag.clone())) {
                return v.clone();
            }
        }
        let Ok(file) = serde_json::from_slice::<LabelFile>(&bytes) else { return Arc::new(Vec::new()) };
        let list: Vec<PlaneFit> = planeforge_core::labels::raster::labelled_planes(&file)
            .into_iter()
            .map(|lp| {
                let (id, class) = (lp.plane_id, lp.class.clone());
                match self.fit_polygons(index, lp.regions, lp.holes) {
                    Ok(Ok(a)) => PlaneFit { plane_id: id, class, fit: Some(a), error: None },
                    Ok(Err(m)) => PlaneFit { plane_id: id, class, fit: None, error: Some(m) },
                    Err(e) => PlaneFit { plane_id: id, class, fit: None, error: Some(e.to_string()) },
                }
            })
            .collect();
        let list = Arc::new(list);
        if let Ok(mut c) = self.assist.fits.lock() {
            c.retain(|(i, _), _| *i != index);
            c.insert((index, tag), list.clone());
        }
        list
    }

    /// The propagated planes of a frame as a label file of simplified outline polygons (for
    /// "fix"): per plane at most [`Outline::max_regions`] regions, specks dropped and pinholes
    /// filled, at 1 image pixel.
    pub fn propagated_labels(&self, index: usize) -> anyhow::Result<Option<LabelFile>> {
        let Some(q) = self.quality(index) else { return Ok(None) };
        let Some(path) = self.segmentation_path(index) else { return Ok(None) };
        let Ok(img) = image::open(path) else { return Ok(None) };
        let seg = img.to_luma8();
        let f = &self.scene().frames[index];
        let (sx, sy) = (f.camera.width as f64 / seg.width() as f64, f.camera.height as f64 / seg.height() as f64);
        let mut file = self.empty_labels(index);
        for l in &q.labels {
            let mut mask = Mask::new(seg.width() as usize, seg.height() as usize);
            for (x, y, v) in seg.enumerate_pixels() {
                if v.0[0] as u32 == l.label {
                    mask.set(y as usize, x as usize, true);
                }
            }
            let class = l.class.clone().unwrap_or_else(|| "plane".to_string());
            let polys = outline_in_image(&mask, sx, sy, Outline::default());
            for (pts, hole) in
                polys.regions.into_iter().map(|p| (p, false)).chain(polys.holes.into_iter().map(|p| (p, true)))
            {
                let mut shape = planeforge_core::labels::Shape::region(&class, l.plane_id, pts);
                if hole {
                    shape.role = Some("hole".to_string());
                }
                shape.source = Some("corrected".to_string());
                file.shapes.push(shape);
            }
        }
        Ok(Some(file))
    }

    /// A small JPEG of the frame for the strip and the scrubber, cached.
    pub fn thumbnail(&self, index: usize) -> anyhow::Result<Arc<Vec<u8>>> {
        if let Ok(c) = self.assist.thumbs.lock() {
            if let Some(t) = c.get(&index) {
                return Ok(t.clone());
            }
        }
        let path = self.image_path(index)?;
        let img = image::open(&path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let h = (img.height() as u64 * THUMB_WIDTH as u64 / img.width().max(1) as u64).max(1) as u32;
        let small = img.thumbnail_exact(THUMB_WIDTH, h).to_rgb8();
        let mut out = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 80).encode_image(&small)?;
        let out = Arc::new(out);
        if let Ok(mut c) = self.assist.thumbs.lock() {
            c.insert(index, out.clone());
        }
        Ok(out)
    }
}

/// A plane of the sequence with the world plane its first key frame fits it to.
#[derive(Serialize, Debug, Clone)]
pub struct SequencePlaneFit {
    #[serde(flatten)]
    pub plane: crate::project::SequencePlane,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub plane_world: Option<[f64; 4]>,
}

impl Project {
    /// [`Project::planes`] with each plane's world plane (from the first key frame that labels
    /// it), so a new polygon can be matched to one by its normal.
    pub fn planes_with_fits(&self) -> Vec<SequencePlaneFit> {
        self.planes()
            .into_iter()
            .map(|plane| {
                let plane_world = plane.frames.first().and_then(|stem| self.find(stem)).and_then(|i| {
                    self.plane_fits(i)
                        .iter()
                        .find(|f| f.plane_id == plane.plane_id)
                        .and_then(|f| f.fit.as_ref())
                        .map(|a| a.plane_world)
                });
                SequencePlaneFit { plane, plane_world }
            })
            .collect()
    }

    /// Which maps the overlays can show: `depth` when frames have depth maps, `normals` =
    /// "map" (normal maps), "estimated" (from depth, as the settings say) or null. Judged on the
    /// first, middle and last frames.
    pub fn map_availability(&self) -> serde_json::Value {
        let n = self.scene().frames.len();
        let sample: Vec<usize> = if n == 0 { Vec::new() } else { vec![0, n / 2, n - 1] };
        let any = |t: MapType| {
            sample.iter().any(|&i| {
                [MapKind::Geometric, MapKind::Photometric].iter().any(|&k| self.scene().map_path(i, t, k).is_some())
            })
        };
        let depth = any(MapType::Depth);
        let normals = if any(MapType::Normal) {
            Some("map")
        } else if depth && self.settings().propagate.normals_from_depth {
            Some("estimated")
        } else {
            None
        };
        serde_json::json!({ "depth": depth, "normals": normals })
    }
}

/// Paints (or erases) a round brush along the stroke's polyline into `mask` (image pixels; a
/// pixel is painted when its centre is within the radius of the polyline).
fn paint_stroke(mask: &mut Mask, s: &Stroke) {
    let r = s.radius.clamp(0.5, 500.0);
    let pts: Vec<[f64; 2]> = s.points.iter().copied().filter(|p| p[0].is_finite() && p[1].is_finite()).collect();
    if pts.is_empty() {
        return;
    }
    let segs: Vec<([f64; 2], [f64; 2])> =
        if pts.len() == 1 { vec![(pts[0], pts[0])] } else { pts.windows(2).map(|w| (w[0], w[1])).collect() };
    let (w, h) = (mask.width as f64, mask.height as f64);
    for (a, b) in segs {
        let x0 = (a[0].min(b[0]) - r).floor().max(0.0) as usize;
        let x1 = ((a[0].max(b[0]) + r).ceil().min(w)).max(0.0) as usize;
        let y0 = (a[1].min(b[1]) - r).floor().max(0.0) as usize;
        let y1 = ((a[1].max(b[1]) + r).ceil().min(h)).max(0.0) as usize;
        let (vx, vy) = (b[0] - a[0], b[1] - a[1]);
        let l2 = vx * vx + vy * vy;
        for y in y0..y1 {
            for x in x0..x1 {
                let (px, py) = (x as f64 + 0.5, y as f64 + 0.5);
                let t = if l2 == 0.0 { 0.0 } else { (((px - a[0]) * vx + (py - a[1]) * vy) / l2).clamp(0.0, 1.0) };
                let d2 = (px - a[0] - t * vx).powi(2) + (py - a[1] - t * vy).powi(2);
                if d2 <= r * r {
                    mask.set(y, x, !s.erase);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strokes_paint_and_erase_discs_along_the_line() {
        let mut m = Mask::new(40, 20);
        paint_stroke(&mut m, &Stroke { points: vec![[5.0, 10.0], [35.0, 10.0]], radius: 3.0, erase: false });
        assert!(m.get(10, 5) && m.get(10, 35) && m.get(12, 20) && !m.get(14, 20) && !m.get(10, 39));
        let before = m.count();
        paint_stroke(&mut m, &Stroke { points: vec![[20.0, 10.0]], radius: 2.0, erase: true });
        assert!(!m.get(10, 20) && m.get(10, 24));
        assert!(before - m.count() >= 12);
    }

    #[test]
    fn kinds_of_class() {
        assert_eq!(class_kind("sidewalk"), class_kind("road"));
        assert_eq!(class_kind("wall"), class_kind("facade"));
        assert_ne!(class_kind("roof"), class_kind("road"));
        assert_eq!(suggested_class(&[0.0, -0.99, 0.1, 1.5]), "road");
        assert_eq!(suggested_class(&[-0.98, 0.0, 0.2, 4.0]), "facade");
    }
}
