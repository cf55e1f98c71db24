use planeforge_core::colmap::Reconstruction;
use planeforge_core::project::{Overrides, Project};
use planeforge_core::propagate::{plane_map, rays::RayCache};
use planeforge_core::propagate::{FrameSource, PropagateSettings, SceneSource};
use planeforge_core::records::GtPlanes;
use planeforge_core::synth::{self, NoisePreset, SynthConfig};
use planeforge_core::Plane;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The street the harness looks at: `DIR` (default /tmp/dbg/street), generated when missing — a
/// name containing "full" gets the README's 1280×720 street; `NFRAMES`, `W`, `H` override.
fn street_dir() -> PathBuf {
    let dir = PathBuf::from(std::env::var("DIR").unwrap_or("/tmp/dbg/street".into()));
    if !dir.join("planeforge.toml").exists() {
        let full = dir.to_string_lossy().contains("full");
        let env = |k: &str, default: usize| std::env::var(k).ok().and_then(|v| v.parse().ok()).unwrap_or(default);
        let config = SynthConfig {
            seed: if full { 1 } else { 3 },
            frames: env("NFRAMES", if full { 100 } else { 61 }),
            width: env("W", if full { 1280 } else { 480 }),
            height: env("H", if full { 720 } else { 270 }),
            noise: NoisePreset::Colmap,
            keyframe_every: 10,
            shadows: false,
            ..SynthConfig::default()
        };
        synth::generate(&config, &dir, &mut |_| {}).unwrap();
    }
    dir
}

/// A project's settings, scene and key frames, with the metric scale resolved.
fn open(dir: &Path) -> Project {
    let p = Project::open(dir, &Overrides::none()).unwrap();
    eprintln!("metric {:?} {:?}", p.metric().unwrap(), p.scale_notes);
    p
}

#[test]
#[ignore]
fn debug_fits() {
    let p = open(&street_dir());
    let (dir, settings, scene, keys) = (p.dir(), &p.settings, &p.scene, &p.keys);
    let source = SceneSource::new(scene, p.metric().unwrap().clone());
    let gt: GtPlanes = planeforge_core::atomic::read_json(&dir.join("gt/planes.json")).unwrap();
    let gtp: HashMap<u32, (String, Plane)> = gt
        .planes
        .iter()
        .map(|p| (p.id, (p.class.clone(), Plane::new(nalgebra::Vector3::new(p.n[0], p.n[1], p.n[2]), p.d).unwrap())))
        .collect();
    let truth = Reconstruction::read(&dir.join("gt/sparse/0")).unwrap();
    let poses: HashMap<String, planeforge_core::colmap::Pose> =
        truth.images.values().map(|i| (i.name.clone(), i.cam_from_world)).collect();
    // compare poses
    for f in source.frames().iter().take(3) {
        let t = poses[&f.name];
        eprintln!(
            "{} est C {:?} true C {:?} rot diff {:.4}°",
            f.name,
            f.cam_from_world.center(),
            t.center(),
            f.cam_from_world.rotation.angle_to(&t.rotation).to_degrees()
        );
    }
    let mut ps = PropagateSettings::default();
    if let Ok(v) = std::env::var("NSIG") {
        ps.normal_sigma_deg = v.parse().unwrap();
    }
    let (map, _) = plane_map::build(&source, &keys, &settings.fit, &ps, &RayCache::default());
    for p in &map.planes {
        let (c, g) = &gtp[&p.id];
        for &k in &p.key_frames {
            let f = &source.frames()[k];
            let pc = p.plane.to_cam(&f.cam_from_world).facing_origin();
            let gc = g.to_cam(&poses[&f.name]).facing_origin();
            eprintln!("plane {} {} ({c}) key {k} px {} ir {:.2} sup {:.3} : est n {:?} d {:.3} | gt n {:?} d {:.3} | err {:.2}°", p.id, p.class, p.fit.labelled, p.fit.inlier_ratio, p.fit.inliers as f64 / p.fit.labelled as f64, pc.n.as_slice(), pc.d, gc.n.as_slice(), gc.d, pc.n.dot(&gc.n).clamp(-1.0,1.0).acos().to_degrees());
        }
    }
}

struct Collect(std::sync::Mutex<Vec<planeforge_core::sink::FrameResult>>);
impl planeforge_core::sink::Sink for Collect {
    fn accept(&self, r: &planeforge_core::sink::FrameResult) -> planeforge_core::Result<()> {
        self.0.lock().unwrap().push(r.clone());
        Ok(())
    }
}

fn colour(id: u32) -> [u8; 3] {
    let h = ((id + 1).wrapping_mul(2654435761)) >> 8;
    [(h & 255) as u8, ((h >> 8) & 255) as u8, ((h >> 16) & 255) as u8]
}

#[test]
#[ignore]
fn debug_frames() {
    let p = open(&street_dir());
    let (dir, settings, scene, keys) = (p.dir(), &p.settings, &p.scene, &p.keys);
    let source = SceneSource::new(scene, p.metric().unwrap().clone());
    let mut ps = PropagateSettings::default();
    if let Ok(m) = std::env::var("METHOD") {
        ps.method = m.parse().unwrap();
    }
    if std::env::var("NOGROW").is_ok() {
        ps.grow = false;
    }
    if std::env::var("NOREFINE").is_ok() {
        ps.refine = false;
    }
    let sink = Collect(std::sync::Mutex::new(Vec::new()));
    let frames: Vec<usize> =
        std::env::var("FRAMES").unwrap_or("0,3,5,8".into()).split(',').map(|s| s.parse().unwrap()).collect();
    let report =
        planeforge_core::propagate::propagate(&source, &keys, &settings.fit, &ps, Some(&frames), &sink, &|_| {})
            .unwrap();
    let _kept: std::collections::BTreeSet<u32> = report.plane_map.planes.iter().map(|p| p.id).collect();
    if let Ok(pid) = std::env::var("PID") {
        let pid: u32 = pid.parse().unwrap();
        if let Some(p) = report.plane_map.planes.iter().find(|p| p.id == pid) {
            eprintln!(
                "record {} {} keys {:?} parts {} regions {:?} plane {:?} fit {:?}",
                p.id,
                p.class,
                p.key_frames,
                p.extent.len(),
                p.extent.iter().map(|e| (e.key_frame, e.regions.len(), e.holes.len())).collect::<Vec<_>>(),
                p.plane,
                p.fit
            );
            for &f in &frames {
                let maps = source.load(f, false).unwrap().unwrap();
                let sp = planeforge_core::propagate::extent::project_extent(
                    &p.extent,
                    &source.frames()[f].cam_from_world,
                    &maps.camera,
                    0.1,
                )
                .unwrap();
                eprintln!("  frame {f}: extent area {}", planeforge_core::propagate::extent::area(&sp));
            }
        }
        for m in &report.messages {
            if m.message.contains(&format!("plane {pid}")) {
                eprintln!("  msg {m}");
            }
        }
    }
    for r in sink.0.into_inner().unwrap() {
        let seg = image::open(dir.join("gt/segmentation").join(format!("{}.png", r.stem))).unwrap().into_luma16();
        let (w, h) = (seg.width(), seg.height());
        let mut img = image::RgbImage::new(w, h * 2);
        let ids: HashMap<u8, u32> = r.planes.labels.iter().map(|l| (l.label as u8, l.plane_id)).collect();
        for y in 0..h {
            for x in 0..w {
                let g = seg.get_pixel(x, y)[0];
                if g > 0 {
                    img.put_pixel(x, y, image::Rgb(colour(g as u32 - 1)));
                }
                let p = r.labels.get_pixel(x, y)[0];
                if p > 0 {
                    img.put_pixel(x, y + h, image::Rgb(colour(ids[&p])));
                }
            }
        }
        img.save(format!("/tmp/dbg/frame_{}.png", r.stem)).unwrap();
        if let Ok(focus) = std::env::var("FOCUS") {
            let focus: u32 = focus.parse().unwrap();
            let im = image::open(dir.join("colmap/images").join(&r.planes.image)).unwrap().to_rgb8();
            let mut d = image::RgbImage::new(w, h);
            for y in 0..h {
                for x in 0..w {
                    let g = seg.get_pixel(x, y)[0] as u32 == focus + 1;
                    let p = ids.get(&r.labels.get_pixel(x, y)[0]).copied() == Some(focus);
                    let q = im.get_pixel(x, y);
                    let px = match (g, p) {
                        (true, true) => [0, 200, 0],
                        (true, false) => [255, 0, 0],
                        (false, true) => [0, 0, 255],
                        _ => [q[0] / 2, q[1] / 2, q[2] / 2],
                    };
                    d.put_pixel(x, y, image::Rgb(px));
                }
            }
            let maps = source.load(r.frame_index, false).unwrap().unwrap();
            let gtd =
                planeforge_core::colmap::DepthMap::read(&dir.join("gt/depth").join(format!("{}.bin", r.planes.image)))
                    .unwrap();
            let rays = planeforge_core::propagate::rays::Rays::new(&maps.camera).unwrap();
            if let Some(rec) = r.planes.labels.iter().find(|l| l.plane_id == focus) {
                let pl =
                    Plane::new(nalgebra::Vector3::new(rec.n_cam[0], rec.n_cam[1], rec.n_cam[2]), rec.d_cam).unwrap();
                let mut shown = 0;
                for y in 0..h {
                    for x in 0..w {
                        let g = seg.get_pixel(x, y)[0] as u32 == focus + 1;
                        let pv = r.labels.get_pixel(x, y)[0];
                        let pid = ids.get(&pv).copied();
                        if g && pid != Some(focus) && shown < 40 {
                            shown += 1;
                            let ray = rays.ray(y as usize, x as usize);
                            eprintln!(
                                "   miss ({x},{y}) z {:.2} gt {:.2} plane {:.2} pred {:?} normal {:?}",
                                maps.depth.depth(y as usize, x as usize),
                                gtd.depth(y as usize, x as usize),
                                pl.ray_depth(&ray).unwrap_or(-1.0),
                                pid,
                                maps.normals.as_ref().map(|n| n.normal(y as usize, x as usize))
                            );
                        }
                    }
                }
            }
            let d = image::imageops::resize(&d, w * 2, h * 2, image::imageops::FilterType::Nearest);
            d.save(format!("/tmp/dbg/focus_{}_{focus}.png", r.stem)).unwrap();
        }
        let mut per: std::collections::BTreeMap<u32, (usize, usize, usize)> = Default::default();
        let depth =
            planeforge_core::colmap::DepthMap::read(&dir.join("gt/depth").join(format!("{}.bin", r.planes.image)))
                .unwrap();
        for ((p, g), z) in r.labels.as_raw().iter().zip(seg.as_raw()).zip(&depth.0.data) {
            let pid = ids.get(p).copied();
            let gid = (*g > 0 && *z <= 50.0).then(|| *g as u32 - 1);
            if let Some(a) = pid {
                per.entry(a).or_default().0 += 1;
            }
            if let Some(b) = gid {
                per.entry(b).or_default().1 += 1;
                if pid == Some(b) {
                    per.entry(b).or_default().2 += 1;
                }
            }
        }
        for (id, (pa, g, i)) in per {
            if pa > 0 || g > 100 {
                let rec = r.planes.labels.iter().find(|l| l.plane_id == id);
                eprintln!(
                    "  plane {id} {:?} pred {pa} gt {g} inter {i} dice {:.3}",
                    rec.map(|r| r.class.clone()),
                    2.0 * i as f64 / (pa + g).max(1) as f64
                );
            }
        }
        eprintln!("{} q {:?}", r.stem, r.planes.quality);
    }
}

#[test]
#[ignore]
fn debug_one_plane() {
    use planeforge_core::labels::raster::{labelled_planes, rasterise};
    let p = open(&street_dir());
    let (dir, settings, scene, keys) = (p.dir(), &p.settings, &p.scene, &p.keys);
    let source = SceneSource::new(scene, p.metric().unwrap().clone());
    let id: u32 = std::env::var("PID").unwrap_or("3333".into()).parse().unwrap();
    let ki: usize = std::env::var("KEY").unwrap_or("0".into()).parse().unwrap();
    let key = &keys[ki];
    let maps = planeforge_core::propagate::source::load_frame(&source, key.frame, false, true).unwrap().unwrap();
    let lp = labelled_planes(&key.file).into_iter().find(|p| p.plane_id == id).unwrap();
    let mask = rasterise(&lp, key.file.image_width, key.file.image_height, maps.width(), maps.height());
    let fit =
        planeforge_core::fit::fit_region(&mask, &maps.depth, maps.normals.as_ref(), &maps.camera, 1.0, &settings.fit)
            .unwrap();
    eprintln!("fit {:?} ir {} kept {} inl {}", fit.plane_cam.facing_origin(), fit.inlier_ratio, fit.kept, fit.inliers);
    {
        let rays = planeforge_core::propagate::rays::Rays::new(&maps.camera).unwrap();
        let smp = planeforge_core::propagate::plane_map::region_samples(&mask, &maps, &rays, 50.0);
        let ps = PropagateSettings::default();
        let (p, m, inl) = planeforge_core::propagate::refit::refit(
            &smp,
            &fit.plane_cam,
            &planeforge_core::colmap::Pose::identity(),
            nalgebra::Vector3::zeros(),
            &ps,
        );
        eprintln!("refit {:?} inliers {inl} of {} count {}", p, smp.len(), m.count);
    }
    let rays = planeforge_core::propagate::rays::Rays::new(&maps.camera).unwrap();
    let gt: GtPlanes = planeforge_core::atomic::read_json(&dir.join("gt/planes.json")).unwrap();
    let g = gt.planes.iter().find(|p| p.id == id).unwrap();
    let truth = Reconstruction::read(&dir.join("gt/sparse/0")).unwrap();
    let pose = truth.images.values().find(|i| i.name == source.frames()[key.frame].name).unwrap().cam_from_world;
    let gp = Plane::new(nalgebra::Vector3::new(g.n[0], g.n[1], g.n[2]), g.d).unwrap().to_cam(&pose).facing_origin();
    eprintln!("gt {:?}", gp);
    let nm = maps.normals.as_ref().unwrap();
    let mut pts = Vec::new();
    for r in 0..maps.height() {
        for c in 0..maps.width() {
            if !fit.inlier_mask.get(r, c) {
                continue;
            }
            let z = maps.depth.depth(r, c) as f64;
            let x = rays.ray(r, c) * z;
            let n = nm.normal(r, c);
            let gdist = gp.signed_distance(&x.into());
            pts.push((r, c, z, gdist, n));
        }
    }
    for p in pts.iter().step_by((pts.len() / 40).max(1)) {
        eprintln!("  r {} c {} z {:.2} gt-dist {:.3} n {:?}", p.0, p.1, p.2, p.3, p.4);
    }
}

/// Where the DICE goes: per class and truth-area bucket, mean DICE and the shares of missed truth
/// pixels (given to another plane / unclaimed with map depth / unclaimed without) and of wrong
/// predictions (truth another plane / truth non-planar or beyond max_depth).
#[test]
#[ignore]
fn debug_dice() {
    let p = open(&street_dir());
    let (dir, settings, scene, keys) = (p.dir(), &p.settings, &p.scene, &p.keys);
    let source = SceneSource::new(scene, p.metric().unwrap().clone());
    let mut ps = settings.propagate.clone();
    if let Ok(m) = std::env::var("METHOD") {
        ps.method = m.parse().unwrap();
    }
    let sink = Collect(std::sync::Mutex::new(Vec::new()));
    let report =
        planeforge_core::propagate::propagate(&source, &keys, &settings.fit, &ps, None, &sink, &|_| {}).unwrap();
    let kept: std::collections::BTreeSet<u32> =
        report.plane_map.planes.iter().flat_map(|p| std::iter::once(p.id).chain(p.aliases.iter().copied())).collect();
    let gt: GtPlanes = planeforge_core::atomic::read_json(&dir.join("gt/planes.json")).unwrap();
    let class_of: HashMap<u32, String> = gt.planes.iter().map(|p| (p.id, p.class.clone())).collect();
    let key_ids: HashMap<String, std::collections::BTreeSet<u32>> = keys
        .iter()
        .map(|k| {
            let stem = k.path.file_stem().unwrap().to_string_lossy().into_owned();
            (stem, planeforge_core::labels::raster::labelled_planes(&k.file).iter().map(|p| p.plane_id).collect())
        })
        .collect();
    let max_depth = settings.fit.max_depth_m as f32;
    let min_area = std::env::var("MIN_AREA").ok().and_then(|v| v.parse().ok()).unwrap_or(51usize);
    // (class, bucket) → [n, dice, truth, other, nodepth, withdepth, pred, fp_other, fp_none]
    let mut agg: std::collections::BTreeMap<(bool, String, usize), [f64; 9]> = Default::default();
    let mut by_dist: std::collections::BTreeMap<i64, (f64, usize)> = Default::default();
    let mut worst: Vec<(f64, String, u32, usize)> = Vec::new();
    let mut confusion: std::collections::BTreeMap<(String, String, bool, bool), usize> = Default::default();
    let mut miss4: std::collections::BTreeMap<String, [usize; 4]> = Default::default();
    let mut relhist: std::collections::BTreeMap<String, [usize; 10]> = Default::default();
    let mut results = sink.0.into_inner().unwrap();
    results.sort_by_key(|r| r.frame_index);
    for r in &results {
        let q = &r.planes.quality;
        let seg = image::open(dir.join("gt/segmentation").join(format!("{}.png", r.stem))).unwrap().into_luma16();
        let gtd =
            planeforge_core::colmap::DepthMap::read(&dir.join("gt/depth").join(format!("{}.bin", r.planes.image)))
                .unwrap();
        let maps = source.load(r.frame_index, false).unwrap().unwrap();
        let ids: HashMap<u8, u32> = r.planes.labels.iter().map(|l| (l.label as u8, l.plane_id)).collect();
        let offered: std::collections::BTreeSet<u32> = q
            .source_key_frames
            .iter()
            .filter_map(|s| key_ids.get(s))
            .flatten()
            .copied()
            .filter(|id| kept.contains(id))
            .collect();
        let pose = source.frames()[r.frame_index].cam_from_world;
        let (w, h) = (maps.width(), maps.height());
        let rays = planeforge_core::propagate::rays::Rays::new(&maps.camera).unwrap();
        let mut inside: HashMap<u32, (Vec<bool>, Plane)> = HashMap::new();
        for p in &report.plane_map.planes {
            if !offered.contains(&p.id) {
                continue;
            }
            let sp = planeforge_core::propagate::extent::project_extent(&p.extent, &pose, &maps.camera, 0.1).unwrap();
            let mut m = vec![false; w * h];
            for s in sp {
                for c in s.c0..s.c1 {
                    m[s.row as usize * w + c as usize] = true;
                }
            }
            inside.insert(p.id, (m, p.plane.to_cam(&pose)));
        }
        let mut per: HashMap<u32, [usize; 7]> = HashMap::new();
        for i in 0..seg.as_raw().len() {
            let p = ids.get(&r.labels.as_raw()[i]).copied();
            let g = seg.as_raw()[i];
            let gid = (g > 0 && gtd.0.data[i] <= max_depth).then(|| g as u32 - 1);
            if let Some(b) = gid {
                let e = per.entry(b).or_default();
                e[0] += 1;
                match p {
                    Some(a) if a == b => e[1] += 1,
                    Some(a) => {
                        e[2] += 1;
                        let inb = inside.get(&b).map(|m| m.0[i]).unwrap_or(false);
                        let ina = inside.get(&a).map(|m| m.0[i]).unwrap_or(false);
                        if q.key_distance != 0 {
                            let tag =
                                format!("{}{}", if offered.contains(&b) { "" } else { "(unoffered)" }, class_of[&b]);
                            *confusion.entry((tag, class_of[&a].clone(), inb, ina)).or_default() += 1;
                        }
                    }
                    None if maps.depth.0.data[i] > 0.0 => {
                        e[4] += 1;
                        if let Some((m, pl)) = inside.get(&b) {
                            let z = maps.depth.0.data[i] as f64;
                            let zp = pl.ray_depth(&rays.ray(i / w, i % w)).unwrap_or(-1.0);
                            let pass = (z - zp).abs() <= 0.03 * z + 0.05;
                            let k = (m[i] as usize) * 2 + pass as usize;
                            miss4.entry(class_of[&b].clone()).or_default()[k] += 1;
                            if !pass {
                                let rel = (z - zp) / (0.03 * z + 0.05);
                                let bin = (rel.clamp(-5.0, 4.99) + 5.0) as usize;
                                relhist.entry(class_of[&b].clone()).or_default()[bin] += 1;
                            }
                        }
                    }
                    None => e[3] += 1,
                }
            }
            if let Some(a) = p {
                let e = per.entry(a).or_default();
                e[5] += 1;
                if gid != Some(a) {
                    if gid.is_some() {
                        e[6] += 1;
                    }
                }
            }
        }
        for id in &offered {
            let e = per.get(id).copied().unwrap_or_default();
            if e[0] < min_area {
                continue;
            }
            let dice = 2.0 * e[1] as f64 / (e[0] + e[5]) as f64;
            let d = by_dist.entry(q.key_distance).or_default();
            d.0 += dice;
            d.1 += 1;
            let key0 = q.key_distance == 0;
            let bucket = match e[0] {
                0..=199 => 0,
                200..=999 => 1,
                1000..=4999 => 2,
                _ => 3,
            };
            let a = agg.entry((key0, class_of[id].clone(), bucket)).or_default();
            let fp_none = e[5] - e[1] - e[6];
            for (k, v) in [
                1.0,
                dice,
                e[0] as f64,
                e[2] as f64,
                e[3] as f64,
                e[4] as f64,
                e[5] as f64,
                e[6] as f64,
                fp_none as f64,
            ]
            .iter()
            .enumerate()
            {
                a[k] += v;
            }
            if !key0 {
                worst.push((dice, r.stem.clone(), *id, e[0]));
            }
        }
    }
    eprintln!(
        "DICE by signed key distance: {:?}",
        by_dist.iter().map(|(k, v)| (*k, (v.0 / v.1 as f64 * 1000.0).round() / 1000.0, v.1)).collect::<Vec<_>>()
    );
    eprintln!(
        "class bucket n dice | miss: other nodepth withdepth (of truth) | fp: other none (of pred) | lost dice-weight"
    );
    let total_n: f64 = agg.iter().filter(|(k, _)| !k.0).map(|(_, a)| a[0]).sum();
    for ((k0, c, b), a) in &agg {
        eprintln!(
            "{} {c:9} {b} {:4} {:.3} | {:.3} {:.3} {:.3} | {:.3} {:.3} | {:.4}",
            if *k0 { "KEY" } else { "   " },
            a[0],
            a[1] / a[0],
            a[3] / a[2],
            a[4] / a[2],
            a[5] / a[2],
            a[7] / a[6].max(1.0),
            a[8] / a[6].max(1.0),
            (a[0] - a[1]) / total_n
        );
    }
    for (k, v) in &confusion {
        if *v > 300 {
            eprintln!("truth {} given to {} (in truth's extent {}, in pred's extent {}): {v}", k.0, k.1, k.2, k.3);
        }
    }
    eprintln!("missed with depth: [out&fail, out&pass, in&fail, in&pass]: {miss4:?}");
    eprintln!("residual/tol histogram of failing (-5..5): {relhist:?}");
    worst.sort_by(|a, b| a.0.total_cmp(&b.0));
    for w in worst.iter().take(25) {
        eprintln!("worst {:.3} frame {} plane {} ({}) truth {}", w.0, w.1, w.2, class_of[&w.2], w.3);
    }
}
