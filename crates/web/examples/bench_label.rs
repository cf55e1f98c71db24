//! Responsiveness of the labelling server on a 1280×720 synthetic street: click-to-fit (in
//! process and through HTTP, first click on a frame and further ones, and where its time goes),
//! "propose planes" (on an unlabelled frame and on one whose road is labelled), and propagation of
//! one key frame to its 10 following frames; and how well click-to-fit regions match the ground
//! truth with and without the refinement at image edges.
//! Prints one JSON line per measurement. `cargo run --release -p planeforge-web --example bench_label`
use planeforge_core::synth::{self, NoisePreset, SynthConfig};
use std::io::{Read, Write};
use std::time::Instant;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn main() -> anyhow::Result<()> {
    let dir = tempfile::tempdir()?;
    let (w, h) = (1280usize, 720usize);
    let config = SynthConfig {
        seed: 5,
        frames: 11,
        width: w,
        height: h,
        keyframe_every: 1000,
        noise: NoisePreset::parse("colmap").ok_or_else(|| anyhow::anyhow!("noise preset"))?,
        shadows: false,
        ..SynthConfig::default()
    };
    synth::generate(&config, dir.path(), &mut |_| {})?;
    let mut ten_ahead = planeforge_core::project::Overrides::none();
    ten_ahead.set("propagate.ahead", 10).set("propagate.behind", 0);
    let project = planeforge_web::Project::open(dir.path(), &ten_ahead)?;
    let project = std::sync::Arc::new(project);
    let seed = (w as f64 / 2.0 + 0.5, (h as f64 * 0.78).floor() + 0.5);

    // First click on a frame whose maps nobody has read yet (a fresh server each run).
    let mut cold = Vec::new();
    for _ in 0..5 {
        let fresh = planeforge_web::Project::open(dir.path(), &planeforge_core::project::Overrides::none())?;
        let t = Instant::now();
        let a = fresh.fit_seed(0, seed.0, seed.1)?;
        cold.push(t.elapsed().as_secs_f64() * 1e3);
        anyhow::ensure!(a.is_some(), "no plane at the seed");
    }
    println!(
        "{}",
        serde_json::json!({"bench": "label.click_to_fit_cold", "width": w, "height": h, "median_ms": median(cold.clone()),
            "max_ms": cold.iter().cloned().fold(0.0, f64::max), "runs": cold.len(), "target_ms": 100})
    );

    // Further clicks on the open frame (its maps are in memory, as after the UI opened it).
    let _ = project.fit_seed(0, seed.0, seed.1)?;
    let mut times = Vec::new();
    let mut cpu = Vec::new();
    for _ in 0..7 {
        let (t, c) = (Instant::now(), cpu_ms());
        let a = project.fit_seed(0, seed.0, seed.1)?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
        cpu.push(cpu_ms() - c);
        anyhow::ensure!(a.is_some(), "no plane at the seed");
    }
    // The proposal is still the true plane: normal error against the ground-truth plane under the seed.
    let err_deg = {
        let a = project.fit_seed(0, seed.0, seed.1)?.ok_or_else(|| anyhow::anyhow!("no plane at the seed"))?;
        let gt: planeforge_core::records::GtPlanes =
            serde_json::from_slice(&std::fs::read(dir.path().join("gt/planes.json"))?)?;
        let seg = image::open(dir.path().join("gt/segmentation/000000.png"))?.to_luma16();
        let id = seg.get_pixel(seed.0 as u32, seed.1 as u32).0[0] as u32;
        let plane =
            gt.planes.iter().find(|p| id > 0 && p.id == id - 1).ok_or_else(|| anyhow::anyhow!("no gt plane"))?;
        let n = &a.plane_world;
        let dot = (n[0] * plane.n[0] + n[1] * plane.n[1] + n[2] * plane.n[2]).abs().min(1.0);
        dot.acos().to_degrees()
    };
    println!(
        "{}",
        serde_json::json!({"bench": "label.click_to_fit", "width": w, "height": h, "normal_error_deg": err_deg, "median_ms": median(times.clone()),
            "cpu_median_ms": median(cpu),
            "max_ms": times.iter().cloned().fold(0.0, f64::max), "runs": times.len(), "target_ms": 100})
    );

    // The same clicks without the refinement at image edges (the region as depth grew it).
    {
        let prompt = planeforge_web::assist::FitPrompt {
            seed: [seed.0, seed.1],
            positive: Vec::new(),
            negative: Vec::new(),
            refine: false,
        };
        let mut times = Vec::new();
        let mut cpu = Vec::new();
        for _ in 0..7 {
            let (t, c) = (Instant::now(), cpu_ms());
            let a = project.fit_prompted(0, &prompt)?;
            times.push(t.elapsed().as_secs_f64() * 1e3);
            cpu.push(cpu_ms() - c);
            anyhow::ensure!(a.is_some(), "no plane at the seed");
        }
        println!(
            "{}",
            serde_json::json!({"bench": "label.click_to_fit_depth_only", "width": w, "height": h, "median_ms": median(times),
                "cpu_median_ms": median(cpu), "runs": 7})
        );
    }

    // Where a click's time goes: reading the maps, halving them, reading the image, growing the
    // plane, its fit statistics, the refinement at image edges, the outline; and the same growth
    // in the full maps, for comparison.
    {
        let fresh = planeforge_web::Project::open(dir.path(), &planeforge_core::project::Overrides::none())?;
        let t = Instant::now();
        let full = fresh.maps(0)?.ok_or_else(|| anyhow::anyhow!("no depth map"))?;
        let load_ms = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        let maps = fresh.proposal_maps(0)?.ok_or_else(|| anyhow::anyhow!("no depth map"))?;
        let halve_ms = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        let grid = fresh.image_grid(0, &full)?;
        let image_ms = t.elapsed().as_secs_f64() * 1e3;
        let fpx =
            ((seed.0 / w as f64 * full.width() as f64) as usize, (seed.1 / h as f64 * full.height() as f64) as usize);
        let t = Instant::now();
        let _ = planeforge_core::detect::grow_from_seed(
            &full.depth,
            full.normals.as_ref(),
            &full.camera,
            fpx,
            &fresh.detect_settings(),
        );
        let full_grow_ms = t.elapsed().as_secs_f64() * 1e3;
        let px =
            ((seed.0 / w as f64 * maps.width() as f64) as usize, (seed.1 / h as f64 * maps.height() as f64) as usize);
        let detect = fresh.detect_settings();
        let t = Instant::now();
        let (plane, mask) =
            planeforge_core::detect::grow_from_seed(&maps.depth, maps.normals.as_ref(), &maps.camera, px, &detect)
                .ok_or_else(|| anyhow::anyhow!("no plane at the seed"))?;
        let grow_ms = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        let _ = planeforge_core::fit::fit_region(
            &mask,
            &maps.depth,
            maps.normals.as_ref(),
            &maps.camera,
            1.0,
            &fresh.settings().fit,
        );
        let stats_ms = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        let refined = planeforge_core::detect::refine::refine(
            &mask,
            &plane,
            &full.depth,
            &full.camera,
            &grid,
            &[],
            None,
            &detect,
            &Default::default(),
        );
        let refine_ms = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        let (polys, _) = planeforge_core::export::contour::outline(&refined.mask, &Default::default());
        let outline_ms = t.elapsed().as_secs_f64() * 1e3;
        println!(
            "{}",
            serde_json::json!({"bench": "label.click_to_fit_parts", "map_width": maps.width(), "map_height": maps.height(),
                "halve_ms": halve_ms, "grow_in_full_maps_ms": full_grow_ms, "read_image_ms": image_ms,
                "load_maps_ms": load_ms, "grow_ms": grow_ms, "fit_stats_ms": stats_ms, "refine_ms": refine_ms,
                "outline_ms": outline_ms, "mask_pixels": refined.mask.count(), "polygons": polys.regions.len(),
                "holes": polys.holes.len(), "vertices": polys.regions.iter().chain(&polys.holes).map(Vec::len).sum::<usize>()})
        );
    }

    // How well click-to-fit regions match the true planes: a click at the most central pixel of
    // each of the frame's largest ground-truth planes, with and without the refinement.
    {
        let seg = image::open(dir.path().join("gt/segmentation/000000.png"))?.to_luma16();
        let gt: planeforge_core::records::GtPlanes =
            serde_json::from_slice(&std::fs::read(dir.path().join("gt/planes.json"))?)?;
        let mut count: std::collections::BTreeMap<u16, (usize, f64, f64)> = Default::default();
        for (x, y, p) in seg.enumerate_pixels() {
            if p.0[0] > 0 {
                let e = count.entry(p.0[0]).or_default();
                e.0 += 1;
                e.1 += x as f64;
                e.2 += y as f64;
            }
        }
        let mut largest: Vec<(u16, (usize, f64, f64))> = count.into_iter().collect();
        largest.sort_by_key(|(_, c)| std::cmp::Reverse(c.0));
        let mut rows = Vec::new();
        for (id, (n, sx, sy)) in largest.into_iter().take(4) {
            // The plane's pixel nearest its centroid.
            let (cx, cy) = (sx / n as f64, sy / n as f64);
            let (x, y) = seg
                .enumerate_pixels()
                .filter(|(_, _, p)| p.0[0] == id)
                .min_by(|a, b| {
                    let d = |q: &(u32, u32, &image::Luma<u16>)| (q.0 as f64 - cx).powi(2) + (q.1 as f64 - cy).powi(2);
                    d(a).total_cmp(&d(b))
                })
                .map(|(x, y, _)| (x, y))
                .unwrap_or((0, 0));
            let truth: Vec<bool> = seg.pixels().map(|p| p.0[0] == id).collect();
            let class = gt.planes.iter().find(|p| p.id + 1 == id as u32).map(|p| p.class.clone()).unwrap_or_default();
            let mut row = serde_json::json!({"class": class, "true_pixels": n});
            for refine in [false, true] {
                let prompt = planeforge_web::assist::FitPrompt {
                    seed: [x as f64 + 0.5, y as f64 + 0.5],
                    positive: Vec::new(),
                    negative: Vec::new(),
                    refine,
                };
                let key = if refine { "refined" } else { "depth_only" };
                let Some(a) = project.fit_prompted(0, &prompt)? else {
                    row[key] = serde_json::json!({"iou": 0.0, "note": "no plane grew"});
                    continue;
                };
                let lp = planeforge_core::labels::raster::LabelledPlane {
                    plane_id: 0,
                    class: String::new(),
                    regions: a.polygons.clone(),
                    holes: a.holes.clone(),
                };
                let m = planeforge_core::labels::raster::rasterise(&lp, w as u32, h as u32, w, h);
                let inter = m.data.iter().zip(&truth).filter(|(a, b)| **a && **b).count();
                let union = m.data.iter().zip(&truth).filter(|(a, b)| **a || **b).count();
                row[key] = serde_json::json!({"iou": inter as f64 / union.max(1) as f64,
                    "polygons": a.polygons.len(), "vertices": a.polygons.iter().chain(&a.holes).map(Vec::len).sum::<usize>()});
            }
            rows.push(row);
        }
        let mean = |key: &str| {
            rows.iter().map(|r| r[key]["iou"].as_f64().unwrap_or(0.0)).sum::<f64>() / rows.len().max(1) as f64
        };
        println!(
            "{}",
            serde_json::json!({"bench": "label.click_to_fit_iou", "width": w, "height": h, "planes": rows,
                "mean_iou_depth_only": mean("depth_only"), "mean_iou_refined": mean("refined"),
                "rule": "IoU of the outline polygons (rasterised, pixel centres) with the ground-truth plane's pixels; a click that grows no plane counts 0"})
        );
    }

    // The same through the HTTP API on 127.0.0.1.
    let listener = std::net::TcpListener::bind("127.0.0.1:0")?;
    listener.set_nonblocking(true)?;
    let addr = listener.local_addr()?;
    let p2 = project.clone();
    let token = project.token().to_string();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_multi_thread().enable_all().build().expect("runtime");
        rt.block_on(async move {
            let l = tokio::net::TcpListener::from_std(listener).expect("listener");
            let _ = planeforge_web::serve(p2, l, std::future::pending()).await;
        });
    });
    let body = serde_json::json!({"seed": [seed.0, seed.1]}).to_string();
    let mut http = Vec::new();
    for _ in 0..7 {
        let t = Instant::now();
        let mut s = std::net::TcpStream::connect(addr)?;
        write!(
            s,
            "POST /api/frames/000000/fit HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\
             Content-Type: application/json\r\nX-Planeforge-Token: {token}\r\nContent-Length: {}\r\n\r\n{body}",
            body.len()
        )?;
        let mut out = Vec::new();
        s.read_to_end(&mut out)?;
        http.push(t.elapsed().as_secs_f64() * 1e3);
        anyhow::ensure!(
            out.starts_with(b"HTTP/1.1 200"),
            "fit answered {}",
            String::from_utf8_lossy(&out[..40.min(out.len())])
        );
    }
    println!(
        "{}",
        serde_json::json!({"bench": "label.click_to_fit_http", "width": w, "height": h, "median_ms": median(http),
            "target_ms": 100})
    );

    // "Propose planes": every dominant plane of the open frame; then with part of its largest
    // plane labelled (the proposals skip it and name the planes they continue).
    let mut propose = Vec::new();
    let mut propose_cpu = Vec::new();
    let mut found = Vec::new();
    for _ in 0..5 {
        let (t, c) = (Instant::now(), cpu_ms());
        found = project.propose(0, 8)?;
        propose.push(t.elapsed().as_secs_f64() * 1e3);
        propose_cpu.push(cpu_ms() - c);
    }
    println!(
        "{}",
        serde_json::json!({"bench": "label.propose_planes", "width": w, "height": h, "median_ms": median(propose),
            "cpu_median_ms": median(propose_cpu), "planes": found.len(), "max_planes": 8, "target_ms": 200})
    );
    // Where its time goes: the detection in the halved maps alone, then with each proposal's
    // statistics and outline (no refinement); the rest of the full run is the refinement.
    {
        let maps = project.proposal_maps(0)?.ok_or_else(|| anyhow::anyhow!("no depth map"))?;
        let detect = project.detect_settings();
        let (mut det, mut det_cpu, mut unrefined, mut unrefined_cpu) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for _ in 0..5 {
            let (t, c) = (Instant::now(), cpu_ms());
            let n =
                planeforge_core::detect::propose_planes(&maps.depth, maps.normals.as_ref(), &maps.camera, 8, &detect)
                    .len();
            det.push(t.elapsed().as_secs_f64() * 1e3);
            det_cpu.push(cpu_ms() - c);
            anyhow::ensure!(n > 0, "nothing detected");
            let (t, c) = (Instant::now(), cpu_ms());
            project.propose_with(0, 8, &[], false)?;
            unrefined.push(t.elapsed().as_secs_f64() * 1e3);
            unrefined_cpu.push(cpu_ms() - c);
        }
        println!(
            "{}",
            serde_json::json!({"bench": "label.propose_planes_parts", "detect_median_ms": median(det),
                "detect_cpu_median_ms": median(det_cpu), "unrefined_median_ms": median(unrefined),
                "unrefined_cpu_median_ms": median(unrefined_cpu), "runs": 5})
        );
    }
    let first = found.first().ok_or_else(|| anyhow::anyhow!("nothing proposed"))?;
    // Its lower part labelled (below 80 % of the frame's height): the rest is proposed again,
    // as the same plane.
    let cut = 0.8 * h as f64;
    let clip = |rings: &Vec<Vec<[f64; 2]>>| -> Vec<Vec<[f64; 2]>> {
        rings.iter().map(|r| r.iter().map(|p| [p[0], p[1].max(cut)]).collect()).collect()
    };
    let labelled = vec![planeforge_web::assist::PlaneRegions {
        plane_id: 0,
        class: first.suggested_class.to_string(),
        regions: clip(&first.polygons),
        holes: clip(&first.holes),
    }];
    let mut with_labels = Vec::new();
    let mut joined = 0;
    let mut n_with = 0;
    for _ in 0..5 {
        let t = Instant::now();
        let list = project.propose_with(0, 8, &labelled, true)?;
        with_labels.push(t.elapsed().as_secs_f64() * 1e3);
        joined = list.iter().filter(|a| a.merge_into == Some(0)).count();
        n_with = list.len();
    }
    println!(
        "{}",
        serde_json::json!({"bench": "label.propose_planes_labelled", "width": w, "height": h,
            "median_ms": median(with_labels), "planes": n_with, "joining_the_labelled_plane": joined,
            "labelled": first.suggested_class, "target_ms": 200})
    );

    let mut prop = Vec::new();
    let mut prop_cpu = Vec::new();
    for _ in 0..3 {
        let (t, c) = (Instant::now(), cpu_ms());
        let r = project.propagate_from(0)?;
        prop.push(t.elapsed().as_secs_f64());
        prop_cpu.push((cpu_ms() - c) / 1e3);
        anyhow::ensure!(r["frames_written"].as_u64() == Some(11), "propagation wrote {}", r["frames_written"]);
    }
    println!(
        "{}",
        serde_json::json!({"bench": "label.propagate_key_to_10", "width": w, "height": h, "median_s": median(prop),
            "cpu_median_s": median(prop_cpu), "neighbours": 10, "target_s": 1.0, "threads": rayon_threads()})
    );
    Ok(())
}

fn rayon_threads() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
}

/// CPU time of the whole process so far (all threads), ms: on a shared machine it tells the work
/// done from the time spent waiting for a core.
fn cpu_ms() -> f64 {
    // SAFETY: getrusage only writes the struct it is given.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return f64::NAN;
    }
    let t = |v: libc::timeval| v.tv_sec as f64 * 1e3 + v.tv_usec as f64 / 1e3;
    t(u.ru_utime) + t(u.ru_stime)
}
