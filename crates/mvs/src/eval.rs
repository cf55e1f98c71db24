//! Measuring dense maps against reference depth (LiDAR, or a synthetic street's exact depth).
//! Reference data are read here for evaluation only; nothing in this module feeds the stereo.
//!
//! Counting rules (per pixel with reference depth in the range):
//! - coverage: share with an estimate (depth > 0);
//! - abs_rel and the shares within 1 / 2 / 5 %: over the pixels with both;
//! - completeness: share of all reference pixels estimated within 5 % (a pixel the filter
//!   dropped counts as a failure);
//! - class coverage: the same share as coverage over the pixels of a class;
//! - normals: against normals fitted to the reference depth, over the class pixels where such a
//!   normal exists; "counting" counts a missing estimate as a failure, "estimated" leaves it out.
use crate::view::Intrinsics;
use delaunator::{triangulate, Point};
use nalgebra::{Matrix3, Point3, SymmetricEigen, Vector3};
use planeforge_colmap::{DepthMap, NormalMap, Reconstruction};

/// Additive tallies; `Summary` turns them into rates.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Counts {
    pub reference: u64,
    pub both: u64,
    pub sum_abs_rel: f64,
    pub within: [u64; 3],
    /// Road (classes 7-10) and building (41): reference pixels and those with an estimate.
    pub road: [u64; 2],
    pub building: [u64; 2],
    /// Road and building pixels with a reference normal; with our normal too; within 10°.
    pub normals: [u64; 3],
    /// Depth bins 3-10, 10-20, 20-40 m: reference pixels, estimated, within 5 %.
    pub bins: [[u64; 3]; 3],
}

impl Counts {
    pub fn add(&mut self, o: &Counts) {
        self.reference += o.reference;
        self.both += o.both;
        self.sum_abs_rel += o.sum_abs_rel;
        for k in 0..3 {
            self.within[k] += o.within[k];
            self.normals[k] += o.normals[k];
            for j in 0..3 {
                self.bins[k][j] += o.bins[k][j];
            }
        }
        for k in 0..2 {
            self.road[k] += o.road[k];
            self.building[k] += o.building[k];
        }
    }
    pub fn summary(&self) -> Summary {
        let r = |a: u64, b: u64| if b == 0 { 0.0 } else { a as f64 / b as f64 };
        Summary {
            coverage: r(self.both, self.reference),
            abs_rel: if self.both == 0 { 0.0 } else { self.sum_abs_rel / self.both as f64 },
            within1: r(self.within[0], self.both),
            within2: r(self.within[1], self.both),
            within5: r(self.within[2], self.both),
            completeness: r(self.within[2], self.reference),
            road_coverage: r(self.road[1], self.road[0]),
            building_coverage: r(self.building[1], self.building[0]),
            normals_counting: r(self.normals[2], self.normals[0]),
            normals_estimated: r(self.normals[2], self.normals[1]),
            bins: self.bins.map(|b| [r(b[1], b[0]), r(b[2], b[0])]),
            pixels: self.reference,
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Summary {
    pub coverage: f64,
    pub abs_rel: f64,
    pub within1: f64,
    pub within2: f64,
    pub within5: f64,
    pub completeness: f64,
    pub road_coverage: f64,
    pub building_coverage: f64,
    /// Share of road and building pixels whose normal is within 10° (missing = failure).
    pub normals_counting: f64,
    /// The same over the pixels that have our normal.
    pub normals_estimated: f64,
    /// Per depth bin (3-10, 10-20, 20-40 m): coverage and completeness.
    pub bins: [[f64; 2]; 3],
    pub pixels: u64,
}

pub const BIN_EDGES: [f32; 4] = [3.0, 10.0, 20.0, 40.0];

/// Compares one frame. The estimate may have another size than the reference (nearest pixel);
/// `scale` converts its depth to the reference's units; `classes` (0 = none) is the reference's
/// per-pixel class map or empty; `ref_normals` from `reference_normals`.
#[allow(clippy::too_many_arguments)]
pub fn compare(
    est: &DepthMap,
    est_normal: Option<&NormalMap>,
    scale: f32,
    reference: &DepthMap,
    classes: &[u8],
    ref_normals: &[Option<[f32; 3]>],
    range: (f32, f32),
) -> Counts {
    let (w, h) = (reference.width(), reference.height());
    let (we, he) = (est.width(), est.height());
    let mut c = Counts::default();
    for row in 0..h {
        let re = ((row as f64 + 0.5) * he as f64 / h as f64) as usize;
        for col in 0..w {
            let g = reference.depth(row, col);
            if !(g >= range.0 && g <= range.1) {
                continue;
            }
            let ce = ((col as f64 + 0.5) * we as f64 / w as f64) as usize;
            let e = est.depth(re.min(he - 1), ce.min(we - 1)) * scale;
            let has = e > 0.0 && e.is_finite();
            let class = classes.get(row * w + col).copied().unwrap_or(0);
            let road = (7..=10).contains(&class);
            let building = class == 41;
            c.reference += 1;
            let bin = BIN_EDGES.windows(2).position(|b| g >= b[0] && g < b[1]).unwrap_or(2);
            c.bins[bin][0] += 1;
            if road {
                c.road[0] += 1;
                c.road[1] += has as u64;
            }
            if building {
                c.building[0] += 1;
                c.building[1] += has as u64;
            }
            if (road || building) && ref_normals.len() == w * h {
                if let Some(nr) = ref_normals[row * w + col] {
                    c.normals[0] += 1;
                    if let (true, Some(nm)) = (has, est_normal) {
                        let n = nm.normal(re.min(he - 1), ce.min(we - 1));
                        if n != [0.0; 3] {
                            c.normals[1] += 1;
                            let cos = n[0] * nr[0] + n[1] * nr[1] + n[2] * nr[2];
                            c.normals[2] += (cos >= 10f32.to_radians().cos()) as u64;
                        }
                    }
                }
            }
            if !has {
                continue;
            }
            c.both += 1;
            c.bins[bin][1] += 1;
            let rel = ((e - g).abs() / g) as f64;
            c.sum_abs_rel += rel;
            for (k, t) in [0.01, 0.02, 0.05].iter().enumerate() {
                c.within[k] += (rel <= *t) as u64;
            }
            c.bins[bin][2] += (rel <= 0.05) as u64;
        }
    }
    c
}

/// Normals fitted to the reference depth: a least-squares plane through the points within 4 px
/// whose depth is within 5 % of the pixel's, where those points are many, planar and not on one
/// line (sparse LiDAR rows would otherwise give arbitrary normals). Camera frame, facing it.
pub fn reference_normals(depth: &DepthMap, k: &Intrinsics) -> Vec<Option<[f32; 3]>> {
    let (w, h) = (depth.width(), depth.height());
    let r = 4isize;
    let mut out = vec![None; w * h];
    let point = |row: usize, col: usize| {
        let d = depth.depth(row, col) as f64;
        let ray = k.ray(col, row);
        Vector3::new(d * ray[0] as f64, d * ray[1] as f64, d)
    };
    for row in 0..h {
        for col in 0..w {
            let d = depth.depth(row, col);
            if !(d > 0.0) {
                continue;
            }
            let mut pts = Vec::new();
            for dr in -r..=r {
                for dc in -r..=r {
                    let (rr, cc) = (row as isize + dr, col as isize + dc);
                    if rr < 0 || cc < 0 || rr >= h as isize || cc >= w as isize {
                        continue;
                    }
                    let dj = depth.depth(rr as usize, cc as usize);
                    if dj > 0.0 && (dj - d).abs() < 0.05 * d {
                        pts.push(point(rr as usize, cc as usize));
                    }
                }
            }
            if pts.len() < 10 {
                continue;
            }
            let c = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
            let cov = pts.iter().fold(Matrix3::zeros(), |m, p| m + (p - c) * (p - c).transpose());
            let eig = SymmetricEigen::new(cov);
            let mut idx = [0usize, 1, 2];
            idx.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
            let (l0, l1) = (eig.eigenvalues[idx[0]], eig.eigenvalues[idx[1]]);
            if !(l0 < 0.05 * l1) {
                continue;
            }
            let mut n = eig.eigenvectors.column(idx[0]).into_owned();
            let x = point(row, col);
            if n.dot(&x) > 0.0 {
                n = -n;
            }
            out[row * w + col] = Some([n.x as f32, n.y as f32, n.z as f32]);
        }
    }
    out
}

/// The floor to beat: the sparse points an image observes, triangulated in the image and
/// interpolated linearly in depth, at `width`×`height` with intrinsics `k` (the model's camera
/// scaled to that size).
pub fn sparse_interpolation(
    model: &Reconstruction,
    image_id: u32,
    k: &Intrinsics,
    width: usize,
    height: usize,
) -> DepthMap {
    let im = &model.images[&image_id];
    let mut pts = Vec::new();
    let mut z = Vec::new();
    for p2 in &im.points2d {
        let Some(p) = p2.point3d_id.and_then(|id| model.points3d.get(&id)) else { continue };
        let x = im.cam_from_world.transform(&Point3::from(p.xyz));
        if let Some([u, v]) = k.project([x.x as f32, x.y as f32, x.z as f32]) {
            pts.push(Point { x: u as f64, y: v as f64 });
            z.push(x.z as f32);
        }
    }
    let mut depth = vec![0f32; width * height];
    let tri = triangulate(&pts);
    for t in tri.triangles.chunks_exact(3) {
        let (a, b, c) = (&pts[t[0]], &pts[t[1]], &pts[t[2]]);
        let area = (b.x - a.x) * (c.y - a.y) - (c.x - a.x) * (b.y - a.y);
        if area.abs() < 1e-9 {
            continue;
        }
        let x0 = a.x.min(b.x).min(c.x).floor().max(0.0) as usize;
        let x1 = (a.x.max(b.x).max(c.x).ceil().max(0.0) as usize).min(width);
        let y0 = a.y.min(b.y).min(c.y).floor().max(0.0) as usize;
        let y1 = (a.y.max(b.y).max(c.y).ceil().max(0.0) as usize).min(height);
        for row in y0..y1 {
            for col in x0..x1 {
                let (px, py) = (col as f64 + 0.5, row as f64 + 0.5);
                let w0 = ((b.x - px) * (c.y - py) - (c.x - px) * (b.y - py)) / area;
                let w1 = ((c.x - px) * (a.y - py) - (a.x - px) * (c.y - py)) / area;
                let w2 = 1.0 - w0 - w1;
                if w0 >= 0.0 && w1 >= 0.0 && w2 >= 0.0 {
                    depth[row * width + col] = (w0 * z[t[0]] as f64 + w1 * z[t[1]] as f64 + w2 * z[t[2]] as f64) as f32;
                }
            }
        }
    }
    DepthMap::new(width, height, depth)
}

/// A reference frame in COLMAP's layout (`gt/stereo/depth_maps/<name>.geometric.bin`,
/// `gt/semantic/<stem>.png`, as the PandaSet fixture stores LiDAR depth and classes).
pub struct ReferenceFrame {
    pub depth: DepthMap,
    pub classes: Vec<u8>,
}

/// Reads frame `name` of a reference folder; classes are empty where there is no class image.
pub fn reference_frame(gt: &std::path::Path, name: &str) -> crate::Result<ReferenceFrame> {
    let depth = DepthMap::read(&gt.join("stereo/depth_maps").join(format!("{name}.geometric.bin")))?;
    let stem = name.rsplit_once('.').map_or(name, |(s, _)| s);
    let sem = gt.join("semantic").join(format!("{stem}.png"));
    let classes = if sem.is_file() {
        let img =
            image::open(&sem).map_err(|e| crate::Error::Image { path: sem.clone(), msg: e.to_string() })?.into_luma8();
        if (img.width() as usize, img.height() as usize) != (depth.width(), depth.height()) {
            return Err(crate::Error::Image { path: sem, msg: "class image and depth map differ in size".into() });
        }
        img.into_raw()
    } else {
        Vec::new()
    };
    Ok(ReferenceFrame { depth, classes })
}

/// What to measure in `evaluate`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Maps {
    /// The sparse model's points interpolated in each image (the floor).
    SparseInterpolation,
    Dense(planeforge_colmap::MapKind),
}

/// Tallies of `maps` of the frames `names` of a computed workspace against the reference folder
/// `gt` on reference depths in `range` (the model's units must be the reference's).
pub fn evaluate(
    stereo: &crate::Stereo,
    gt: &std::path::Path,
    names: &[String],
    maps: Maps,
    range: (f32, f32),
) -> crate::Result<Counts> {
    let mut total = Counts::default();
    for name in names {
        let frame = stereo
            .frames
            .iter()
            .find(|f| &f.name == name)
            .ok_or_else(|| crate::Error::Invalid(format!("{name}: not a registered image")))?;
        let r = reference_frame(gt, name)?;
        let cam = &stereo.model.cameras[&stereo.model.images[&frame.image_id].camera_id];
        let (fx, fy, cx, cy) = cam.focal_principal()?;
        let k = Intrinsics { fx: fx as f32, fy: fy as f32, cx: cx as f32, cy: cy as f32 }
            .scaled((cam.width as usize, cam.height as usize), (r.depth.width(), r.depth.height()));
        let normals = reference_normals(&r.depth, &k);
        let counts = match maps {
            Maps::SparseInterpolation => {
                let fl = sparse_interpolation(&stereo.model, frame.image_id, &k, r.depth.width(), r.depth.height());
                compare(&fl, None, 1.0, &r.depth, &r.classes, &normals, range)
            }
            Maps::Dense(kind) => {
                let d = DepthMap::read(&stereo.map_path(name, kind, false))?;
                let n = NormalMap::read(&stereo.map_path(name, kind, true))?;
                compare(&d, Some(&n), 1.0, &r.depth, &r.classes, &normals, range)
            }
        };
        total.add(&counts);
    }
    Ok(total)
}
