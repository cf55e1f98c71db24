//! The workspace driver: which frames, with which sources, in which order; loading, the passes,
//! filtering and writing the maps as COLMAP writes them.
//!
//! The photometric pass runs coarse to fine per frame (only that frame and its sources are in
//! memory); the geometric pass then needs the sources' photometric maps, so it runs once every
//! frame's photometric maps are written. Frames whose maps exist are skipped unless overwriting.
use crate::error::{Error, Result};
use crate::filter::{keep_mask, support_counts, FilterParams};
use crate::image::{scale_size, Gray, Sampler};
use crate::ncc::Window;
use crate::normals;
use crate::options::Options;
use crate::patchmatch::{compute_costs, fill_random, iterate, random_state, Problem, Regions, State, MAX_VIEWS};
use crate::prior::{self, Support};
use crate::rng::Stream;
use crate::select::{select_sources, Source};
use crate::upsample::upsample;
use crate::view::{Intrinsics, SourceView};
use planeforge_colmap::{Camera, CameraModel, DenseMap, DepthMap, MapKind, NormalMap, Reconstruction, Workspace};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pass {
    Photometric,
    Geometric,
}

impl Pass {
    pub fn kind(self) -> MapKind {
        match self {
            Pass::Photometric => MapKind::Photometric,
            Pass::Geometric => MapKind::Geometric,
        }
    }
    pub fn as_str(self) -> &'static str {
        self.kind().as_str()
    }
}

/// What the driver tells its caller as it goes (progress bars, warnings).
#[derive(Debug)]
pub enum Event<'a> {
    PassStart { pass: Pass, frames: usize },
    FrameDone { pass: Pass, name: &'a str, skipped: bool },
    Warning(&'a str),
}

/// Time spent in one stage of a frame (load, a scale, the prior, filtering and writing).
#[derive(Clone, Debug)]
pub struct Stage {
    pub name: String,
    pub seconds: f64,
}

#[derive(Clone, Debug)]
pub struct FrameReport {
    pub name: String,
    pub pass: Pass,
    pub sources: usize,
    pub width: usize,
    pub height: usize,
    pub seconds: f64,
    pub stages: Vec<Stage>,
    /// Share of the map's pixels that kept a depth.
    pub kept: f64,
}

#[derive(Clone, Debug, Default)]
pub struct Report {
    pub frames: Vec<FrameReport>,
    /// Frame passes skipped because their maps existed.
    pub skipped: usize,
    pub warnings: Vec<String>,
    pub stereo_dir: PathBuf,
}

/// Which frames to compute.
#[derive(Clone, Debug, Default)]
pub struct Request {
    /// Comma-separated stems or image names and ranges `A..B` in sequence order; None: all.
    pub frames: Option<String>,
    pub overwrite: bool,
}

/// A registered image in sequence order.
#[derive(Clone, Debug)]
pub struct Frame {
    pub image_id: u32,
    pub name: String,
    pub stem: String,
}

/// Natural order: digit runs compare as numbers ("9.jpg" before "10.jpg").
fn natural_key(s: &str) -> Vec<(u8, u64, String)> {
    let mut out = Vec::new();
    let mut rest = s;
    while !rest.is_empty() {
        let digits = rest.bytes().take_while(|b| b.is_ascii_digit()).count();
        if digits > 0 {
            let (d, r) = rest.split_at(digits);
            out.push((0, d.parse::<u64>().unwrap_or(u64::MAX), d.to_string()));
            rest = r;
        } else {
            let n = rest.char_indices().find(|(_, c)| c.is_ascii_digit()).map_or(rest.len(), |(i, _)| i);
            let (t, r) = rest.split_at(n);
            out.push((1, 0, t.to_string()));
            rest = r;
        }
    }
    out
}

fn stem_of(name: &str) -> String {
    let file = name.rsplit('/').next().unwrap_or(name);
    match file.rfind('.') {
        Some(i) if i > 0 => file[..i].to_string(),
        _ => file.to_string(),
    }
}

/// Registered images in natural name order.
pub fn frames_in_order(model: &Reconstruction) -> Vec<Frame> {
    let mut v: Vec<Frame> = model
        .images
        .values()
        .map(|im| Frame { image_id: im.id, name: im.name.clone(), stem: stem_of(&im.name) })
        .collect();
    v.sort_by_cached_key(|f| natural_key(&f.name));
    v
}

/// `A..B` ranges and single stems or names → indices into `frames`.
pub fn parse_frames(list: &str, frames: &[Frame]) -> Result<Vec<usize>> {
    let find = |s: &str| -> Result<usize> {
        let s = s.trim();
        frames
            .iter()
            .position(|f| f.stem == s || f.name == s)
            .ok_or_else(|| Error::Invalid(format!("--frames: no registered image is named {s:?}")))
    };
    let mut out = Vec::new();
    for item in list.split(',').map(str::trim).filter(|s| !s.is_empty()) {
        match item.split_once("..") {
            Some((a, b)) => {
                let (a, b) = (find(a)?, find(b)?);
                out.extend(a.min(b)..=a.max(b));
            }
            None => out.push(find(item)?),
        }
    }
    out.sort_unstable();
    out.dedup();
    if out.is_empty() {
        return Err(Error::Invalid(format!("--frames {list:?} names no frame")));
    }
    Ok(out)
}

/// The map size for a camera under `max_image_size` (COLMAP's rule: scale the longer side).
pub fn map_size(cam: &Camera, max_image_size: Option<u32>) -> (usize, usize) {
    let (w, h) = (cam.width as usize, cam.height as usize);
    match max_image_size {
        Some(m) if w.max(h) > m as usize => {
            let s = m as f64 / w.max(h) as f64;
            (((w as f64 * s).round() as usize).max(1), ((h as f64 * s).round() as usize).max(1))
        }
        _ => (w, h),
    }
}

fn intrinsics(cam: &Camera) -> Result<Intrinsics> {
    if !matches!(cam.model, CameraModel::Pinhole | CameraModel::SimplePinhole) {
        return Err(Error::Invalid(format!(
            "camera {} is {}: multi-view stereo needs undistorted PINHOLE or SIMPLE_PINHOLE cameras; run COLMAP's \
             image_undistorter first (planeforge sfm does) and pass its output folder",
            cam.id, cam.model
        )));
    }
    let (fx, fy, cx, cy) = cam.focal_principal()?;
    if !(fx > 0.0 && fy > 0.0 && fx.is_finite() && fy.is_finite() && cx.is_finite() && cy.is_finite()) {
        return Err(Error::Invalid(format!("camera {}: focal lengths must be positive and finite", cam.id)));
    }
    if cam.width < 8 || cam.height < 8 {
        return Err(Error::Invalid(format!("camera {}: {}×{} is too small", cam.id, cam.width, cam.height)));
    }
    Ok(Intrinsics { fx: fx as f32, fy: fy as f32, cx: cx as f32, cy: cy as f32 })
}

/// An opened workspace, ready to compute maps.
pub struct Stereo {
    pub ws: Workspace,
    pub model: Reconstruction,
    pub frames: Vec<Frame>,
    pub sources: BTreeMap<u32, Vec<Source>>,
    pub opts: Options,
    pub stereo_dir: PathBuf,
}

/// One image loaded at map size.
struct Loaded {
    gray: Gray,
    k: Intrinsics,
}

impl Stereo {
    pub fn open(root: &Path, opts: &Options) -> Result<Stereo> {
        opts.validate().map_err(Error::Invalid)?;
        let ws = Workspace::discover(root, None)?;
        let model = Reconstruction::read(&ws.sparse_dir)?;
        for cam in model.cameras.values() {
            intrinsics(cam)?;
        }
        if model.images.is_empty() {
            return Err(Error::Invalid(format!("{}: the model has no registered images", ws.sparse_dir.display())));
        }
        let frames = frames_in_order(&model);
        // Every candidate, ranked: the geometric pass takes the best that have photometric maps.
        let sources = select_sources(&model, usize::MAX);
        let stereo_dir = ws.root.join("stereo");
        Ok(Stereo { ws, model, frames, sources, opts: opts.clone(), stereo_dir })
    }

    pub fn map_path(&self, name: &str, kind: MapKind, normal: bool) -> PathBuf {
        let dir = if normal { "normal_maps" } else { "depth_maps" };
        self.stereo_dir.join(dir).join(format!("{name}.{}.bin", kind.as_str()))
    }

    fn has_maps(&self, name: &str, kind: MapKind) -> bool {
        self.map_path(name, kind, false).is_file() && self.map_path(name, kind, true).is_file()
    }

    fn load(&self, image_id: u32) -> Result<Loaded> {
        let im = &self.model.images[&image_id];
        let cam = &self.model.cameras[&im.camera_id];
        let path = self.ws.images_dir.join(&im.name);
        if !path.is_file() {
            return Err(Error::Image { path, msg: format!("image {} of the model is missing", im.name) });
        }
        let full = Gray::load(&path, cam.width as usize, cam.height as usize)?;
        let (w, h) = map_size(cam, self.opts.max_image_size);
        let k = intrinsics(cam)?.scaled((cam.width as usize, cam.height as usize), (w, h));
        Ok(Loaded { gray: full.resized(w, h), k })
    }

    /// Sparse points seen by `image_id`, in its camera frame at map scale, inside the map.
    fn sparse_support(&self, image_id: u32, k: &Intrinsics, w: usize, h: usize) -> Vec<Support> {
        let im = &self.model.images[&image_id];
        let mut out = Vec::new();
        for p2 in &im.points2d {
            let Some(p) = p2.point3d_id.and_then(|id| self.model.points3d.get(&id)) else { continue };
            let x = im.cam_from_world.transform(&nalgebra::Point3::from(p.xyz));
            let x = [x.x as f32, x.y as f32, x.z as f32];
            if let Some([u, v]) = k.project(x) {
                if u >= 0.0 && v >= 0.0 && u < w as f32 && v < h as f32 {
                    out.push(Support { x: u, y: v, point: x });
                }
            }
        }
        out
    }

    /// Depth range from the sparse points the image sees (wide margins: the points are few).
    fn depth_range(&self, image_id: u32) -> (f32, f32) {
        let im = &self.model.images[&image_id];
        let mut z: Vec<f64> = im
            .points2d
            .iter()
            .filter_map(|p2| p2.point3d_id.and_then(|id| self.model.points3d.get(&id)))
            .map(|p| im.cam_from_world.transform(&nalgebra::Point3::from(p.xyz)).z)
            .filter(|z| *z > 0.0 && z.is_finite())
            .collect();
        if z.len() < 10 {
            z = self
                .model
                .points3d
                .values()
                .map(|p| im.cam_from_world.transform(&nalgebra::Point3::from(p.xyz)).z)
                .filter(|z| *z > 0.0 && z.is_finite())
                .collect();
        }
        if z.is_empty() {
            return (0.1, 1000.0);
        }
        z.sort_by(f64::total_cmp);
        let q = |f: f64| z[((z.len() - 1) as f64 * f).round() as usize];
        let lo = (0.5 * q(0.01)).max(1e-3 * q(0.5));
        let hi = (2.0 * q(0.99)).max(2.0 * lo);
        (lo as f32, hi as f32)
    }

    fn problem<'a>(
        &self,
        image: &'a Gray,
        k: Intrinsics,
        views: &'a [SourceView<'a>],
        win: &'a Window,
        range: (f32, f32),
        stream: Stream,
        geometric: bool,
    ) -> Problem<'a> {
        let o = &self.opts;
        Problem {
            image,
            k,
            views,
            win,
            dmin: range.0,
            dmax: range.1,
            cos_min_angle: o.min_triangulation_angle_deg.to_radians().cos(),
            geom_reg: if geometric { o.geom_regularizer } else { 0.0 },
            geom_max: o.geom_max_error_px,
            prior: None,
            stream,
        }
    }

    fn filter_params(&self, geometric: bool) -> FilterParams {
        let o = &self.opts;
        FilterParams {
            min_ncc: o.filter_min_ncc,
            cos_min_angle: o.filter_min_triangulation_angle_deg.to_radians().cos(),
            max_geo_err: geometric.then_some(o.filter_geom_max_error_px),
            min_consistent: o.filter_min_consistent,
            min_region: o.filter_min_region_px,
        }
    }

    fn window(&self) -> Window {
        let o = &self.opts;
        Window::new(o.window_radius, o.window_step, o.sigma_spatial, o.sigma_color)
    }

    /// Prior iterations at the finest scale, from the confident pixels and the sparse points.
    fn with_prior(&self, pb: &Problem, st: &mut State, image_id: u32, regions: &Regions, first_iter: usize) {
        let mut support = prior::confident(st, &pb.k);
        support.extend(self.sparse_support(image_id, &pb.k, st.width, st.height));
        if support.len() < 3 {
            return;
        }
        let pr = prior::build(st.width, st.height, &pb.k, &support);
        let pbp = Problem { prior: Some(&pr), ..*pb };
        for it in 0..self.opts.prior_iterations {
            iterate(&pbp, st, regions, first_iter + it);
        }
    }

    fn write_maps(&self, name: &str, kind: MapKind, st: &State, keep: &[bool]) -> Result<()> {
        let n = st.width * st.height;
        let depth: Vec<f32> = (0..n).map(|i| if keep[i] { st.depth[i] } else { 0.0 }).collect();
        let mut normal = vec![0f32; 3 * n];
        for i in (0..n).filter(|&i| keep[i]) {
            for c in 0..3 {
                normal[c * n + i] = st.normal[i][c];
            }
        }
        for dir in ["depth_maps", "normal_maps"] {
            let d = self.stereo_dir.join(dir);
            std::fs::create_dir_all(&d).map_err(|e| Error::Io { path: d.clone(), source: e })?;
        }
        // The normal map first: a depth map on disk means the frame is complete.
        DenseMap { width: st.width, height: st.height, channels: 3, data: normal }
            .write(&self.map_path(name, kind, true))?;
        DepthMap::new(st.width, st.height, depth).0.write(&self.map_path(name, kind, false))?;
        Ok(())
    }

    /// Photometric maps of one frame, coarse to fine.
    pub fn photometric(&self, frame: &Frame) -> Result<FrameReport> {
        let start = Instant::now();
        let mut stages = Vec::new();
        let mut lap = Instant::now();
        let mut stage = |name: String, lap: &mut Instant| {
            stages.push(Stage { name, seconds: lap.elapsed().as_secs_f64() });
            *lap = Instant::now();
        };
        let srcs = &self.sources[&frame.image_id][..self.sources[&frame.image_id].len().min(self.opts.sources)];
        let reference = self.load(frame.image_id)?;
        let sources: Vec<(u32, Loaded)> =
            srcs.iter().map(|s| Ok((s.image_id, self.load(s.image_id)?))).collect::<Result<_>>()?;
        stage("load".into(), &mut lap);
        let (w0, h0) = (reference.gray.width, reference.gray.height);
        let win = self.window();
        let regions = Regions::new();
        let range = self.depth_range(frame.image_id);
        let im = &self.model.images[&frame.image_id];
        let mut prev: Option<(State, Intrinsics, Gray)> = None;
        let iters = self.opts.iterations;
        for s in (0..self.opts.scales).rev() {
            let (w, h) = scale_size(w0, h0, s);
            let img = reference.gray.resized(w, h);
            let k = reference.k.scaled((w0, h0), (w, h));
            let samplers: Vec<(Sampler, Intrinsics)> = sources
                .iter()
                .map(|(_, l)| {
                    let (sw, sh) = scale_size(l.gray.width, l.gray.height, s);
                    (Sampler::new(&l.gray.resized(sw, sh)), l.k.scaled((l.gray.width, l.gray.height), (sw, sh)))
                })
                .collect();
            let views: Vec<SourceView> = sources
                .iter()
                .zip(&samplers)
                .map(|((id, _), (smp, ks))| {
                    SourceView::new(&im.cam_from_world, &self.model.images[id].cam_from_world, *ks, smp, None)
                })
                .collect();
            let stream = Stream::new(self.opts.seed, &[frame.image_id as u64, 0, s as u64]);
            let pb = self.problem(&img, k, &views, &win, range, stream, false);
            let mut st = match prev.take() {
                None => random_state(&pb, w, h),
                Some((c, kc, imgc)) => upsample(&c, &kc, &imgc, &img, &k, views.len(), self.opts.sigma_color),
            };
            compute_costs(&pb, &mut st);
            for it in 0..if s == 0 { self.opts.fine_iterations } else { iters } {
                iterate(&pb, &mut st, &regions, it);
            }
            stage(format!("scale {s} ({w}×{h})"), &mut lap);
            if s == 0 {
                if self.opts.planar_prior {
                    self.with_prior(&pb, &mut st, frame.image_id, &regions, iters);
                    stage("planar prior".into(), &mut lap);
                }
                let fp = self.filter_params(false);
                let keep = keep_mask(&st, &support_counts(&pb, &st, &fp), &fp);
                normals::refine(&mut st, &keep, &k);
                self.write_maps(&frame.name, MapKind::Photometric, &st, &keep)?;
                stage("filter + write".into(), &mut lap);
                let kept = keep.iter().filter(|&&k| k).count() as f64 / keep.len() as f64;
                return Ok(FrameReport {
                    name: frame.name.clone(),
                    pass: Pass::Photometric,
                    sources: views.len(),
                    width: w,
                    height: h,
                    seconds: start.elapsed().as_secs_f64(),
                    stages,
                    kept,
                });
            }
            prev = Some((st, k, img));
        }
        unreachable!("scales ≥ 1 is validated")
    }

    /// Geometric maps of one frame from its own and its sources' photometric maps.
    pub fn geometric(&self, frame: &Frame) -> Result<Option<FrameReport>> {
        let start = Instant::now();
        let mut stages = Vec::new();
        let mut lap = Instant::now();
        let mut stage = |name: &str, lap: &mut Instant| {
            stages.push(Stage { name: name.into(), seconds: lap.elapsed().as_secs_f64() });
            *lap = Instant::now();
        };
        let reference = self.load(frame.image_id)?;
        let (w, h) = (reference.gray.width, reference.gray.height);
        let own_depth = DepthMap::read(&self.map_path(&frame.name, MapKind::Photometric, false))?;
        let own_normal = NormalMap::read(&self.map_path(&frame.name, MapKind::Photometric, true))?;
        if (own_depth.width(), own_depth.height()) != (w, h) || (own_normal.width(), own_normal.height()) != (w, h) {
            return Err(Error::Invalid(format!(
                "{}: photometric maps are {}×{}, expected {w}×{h} (computed with another --max-image-size? use --overwrite)",
                self.map_path(&frame.name, MapKind::Photometric, false).display(),
                own_depth.width(),
                own_depth.height()
            )));
        }
        let mut sources = Vec::new();
        for s in &self.sources[&frame.image_id] {
            let name = &self.model.images[&s.image_id].name;
            if sources.len() == self.opts.sources.min(MAX_VIEWS) {
                break;
            }
            if !self.has_maps(name, MapKind::Photometric) {
                continue;
            }
            let l = self.load(s.image_id)?;
            let d = DepthMap::read(&self.map_path(name, MapKind::Photometric, false))?;
            if (d.width(), d.height()) != (l.gray.width, l.gray.height) {
                continue;
            }
            sources.push((s.image_id, Sampler::new(&l.gray), l.k, d));
        }
        if sources.is_empty() {
            return Ok(None);
        }
        stage("load", &mut lap);
        let im = &self.model.images[&frame.image_id];
        let views: Vec<SourceView> = sources
            .iter()
            .map(|(id, smp, k, d)| {
                SourceView::new(&im.cam_from_world, &self.model.images[id].cam_from_world, *k, smp, Some(&d.0.data))
            })
            .collect();
        let win = self.window();
        let regions = Regions::new();
        let range = self.depth_range(frame.image_id);
        let stream = Stream::new(self.opts.seed, &[frame.image_id as u64, 1, 0]);
        let pb = self.problem(&reference.gray, reference.k, &views, &win, range, stream, true);
        let n = w * h;
        let mut st = State {
            width: w,
            height: h,
            nv: views.len(),
            depth: own_depth.0.data.clone(),
            normal: (0..n).map(|i| own_normal.normal(i / w, i % w)).collect(),
            cost: vec![0.0; n],
            vcost: vec![0.0; n * views.len()],
        };
        fill_random(&pb, &mut st);
        compute_costs(&pb, &mut st);
        let first = self.opts.iterations;
        for it in 0..self.opts.geometric_iterations {
            iterate(&pb, &mut st, &regions, first + it);
        }
        stage("geometric", &mut lap);
        let fp = self.filter_params(true);
        let keep = keep_mask(&st, &support_counts(&pb, &st, &fp), &fp);
        normals::refine(&mut st, &keep, &reference.k);
        self.write_maps(&frame.name, MapKind::Geometric, &st, &keep)?;
        stage("filter + write", &mut lap);
        let kept = keep.iter().filter(|&&k| k).count() as f64 / keep.len() as f64;
        Ok(Some(FrameReport {
            name: frame.name.clone(),
            pass: Pass::Geometric,
            sources: views.len(),
            width: w,
            height: h,
            seconds: start.elapsed().as_secs_f64(),
            stages,
            kept,
        }))
    }

    /// COLMAP's configuration files, so its own tools (stereo_fusion) read the workspace.
    fn write_configs(&self) -> Result<()> {
        let mut pm = String::new();
        let mut fusion = String::new();
        for f in &self.frames {
            let srcs: Vec<&str> = self.sources[&f.image_id]
                .iter()
                .take(self.opts.sources)
                .map(|s| self.model.images[&s.image_id].name.as_str())
                .collect();
            if srcs.is_empty() {
                continue;
            }
            pm.push_str(&format!("{}\n{}\n", f.name, srcs.join(", ")));
            if self.has_maps(&f.name, MapKind::Geometric) || self.has_maps(&f.name, MapKind::Photometric) {
                fusion.push_str(&format!("{}\n", f.name));
            }
        }
        std::fs::create_dir_all(&self.stereo_dir)
            .map_err(|e| Error::Io { path: self.stereo_dir.clone(), source: e })?;
        planeforge_colmap::fsio::write_atomic(&self.stereo_dir.join("patch-match.cfg"), pm.as_bytes())?;
        planeforge_colmap::fsio::write_atomic(&self.stereo_dir.join("fusion.cfg"), fusion.as_bytes())?;
        Ok(())
    }

    /// Both passes over the requested frames.
    pub fn run(&self, req: &Request, progress: &(dyn Fn(Event) + Sync)) -> Result<Report> {
        let chosen: Vec<&Frame> = match &req.frames {
            Some(list) => parse_frames(list, &self.frames)?.into_iter().map(|i| &self.frames[i]).collect(),
            None => self.frames.iter().collect(),
        };
        let mut report = Report { stereo_dir: self.stereo_dir.clone(), ..Report::default() };
        let warn = |report: &mut Report, msg: String| {
            progress(Event::Warning(&msg));
            report.warnings.push(msg);
        };
        let usable: Vec<&Frame> = chosen
            .into_iter()
            .filter(|f| {
                let ok = !self.sources[&f.image_id].is_empty();
                if !ok {
                    warn(
                        &mut report,
                        format!("{}: no source view shares enough sparse points with it; skipped", f.name),
                    );
                }
                ok
            })
            .collect();
        for pass in [Pass::Photometric, Pass::Geometric] {
            if pass == Pass::Geometric && self.opts.geometric_iterations == 0 {
                break;
            }
            progress(Event::PassStart { pass, frames: usable.len() });
            for f in &usable {
                if !req.overwrite && self.has_maps(&f.name, pass.kind()) {
                    report.skipped += 1;
                    progress(Event::FrameDone { pass, name: &f.name, skipped: true });
                    continue;
                }
                let done = match pass {
                    Pass::Photometric => Some(self.photometric(f)?),
                    Pass::Geometric => self.geometric(f)?,
                };
                match done {
                    Some(r) => report.frames.push(r),
                    None => warn(
                        &mut report,
                        format!("{}: none of its source views has photometric maps; no geometric maps", f.name),
                    ),
                }
                progress(Event::FrameDone { pass, name: &f.name, skipped: false });
            }
        }
        self.write_configs()?;
        Ok(report)
    }
}

/// Opens the workspace at `root` and computes the requested frames' maps.
pub fn run(root: &Path, opts: &Options, req: &Request, progress: &(dyn Fn(Event) + Sync)) -> Result<Report> {
    Stereo::open(root, opts)?.run(req, progress)
}
