//! Responsiveness of the labelling server on a 1280×720 synthetic street: click-to-fit (in
//! process and through HTTP, first click on a frame and further ones, and where its time goes),
//! "propose planes", and propagation of one key frame to its 10 following frames.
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

    // Where a click's time goes: reading the maps, halving them, growing the plane, its fit
    // statistics, the outline; and the same growth in the full maps, for comparison.
    {
        let fresh = planeforge_web::Project::open(dir.path(), &planeforge_core::project::Overrides::none())?;
        let t = Instant::now();
        let full = fresh.maps(0)?.ok_or_else(|| anyhow::anyhow!("no depth map"))?;
        let load_ms = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        let maps = fresh.proposal_maps(0)?.ok_or_else(|| anyhow::anyhow!("no depth map"))?;
        let halve_ms = t.elapsed().as_secs_f64() * 1e3;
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
        let (_, mask) =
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
        let polys = planeforge_core::detect::mask_to_polygons(&mask);
        let outline_ms = t.elapsed().as_secs_f64() * 1e3;
        println!(
            "{}",
            serde_json::json!({"bench": "label.click_to_fit_parts", "map_width": maps.width(), "map_height": maps.height(),
                "halve_ms": halve_ms, "grow_in_full_maps_ms": full_grow_ms,
                "load_maps_ms": load_ms, "grow_ms": grow_ms, "fit_stats_ms": stats_ms, "outline_ms": outline_ms,
                "mask_pixels": mask.count(), "polygons": polys.len()})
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

    // "Propose planes": every dominant plane of the open frame.
    let mut propose = Vec::new();
    let mut found = 0;
    for _ in 0..3 {
        let t = Instant::now();
        found = project.propose(0, 8)?.len();
        propose.push(t.elapsed().as_secs_f64() * 1e3);
    }
    println!(
        "{}",
        serde_json::json!({"bench": "label.propose_planes", "width": w, "height": h, "median_ms": median(propose),
            "planes": found, "max_planes": 8})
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
