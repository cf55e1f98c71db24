//! `planeforge bench ransac`: one plane on a point file, timed like the Open3D reference in
//! `../shared/bench/plane_anchors.py --time-file` (one warm-up, median of the runs, process CPU
//! time, F1 against the generator's inlier labels), printed as one JSON line.
use anyhow::{bail, Context};
use nalgebra::Vector3;
use planeforge_core::ransac::{ransac_plane, RansacParams, Tolerance};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(clap::Args)]
pub struct Args {
    /// Points: .npy, float32 or float64, shape (N, 3), C order.
    #[arg(long)]
    points: PathBuf,
    /// Inlier distance (same units as the points).
    #[arg(long, default_value_t = 0.02)]
    threshold: f64,
    /// Truth labels: .npy bool (N,). Default: inliers_<N>.npy next to a points_<N>.npy, if present.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Timed runs after one warm-up; the median is reported.
    #[arg(long, default_value_t = 5)]
    repeat: usize,
    /// Seed of run k is seed + k.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value_t = 1000)]
    iterations: usize,
    /// Early-termination confidence.
    #[arg(long, default_value_t = 0.999)]
    confidence: f64,
    /// Points scoring each hypothesis (0 = all).
    #[arg(long, default_value_t = RansacParams::default().score_sample)]
    score_sample: usize,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let arr = npy::read(&args.points)?;
    if arr.shape.len() != 2 || arr.shape[1] != 3 {
        bail!("{}: expected an (N, 3) array, got shape {:?}", args.points.display(), arr.shape);
    }
    let values = arr.to_f64().with_context(|| format!("{}: points", args.points.display()))?;
    let points: Vec<Vector3<f64>> = values.chunks_exact(3).map(|p| Vector3::new(p[0], p[1], p[2])).collect();
    let n = points.len();
    let truth_path = args.truth.clone().or_else(|| sibling(&args.points, "inliers_", "npy"));
    let truth = match &truth_path {
        Some(p) => {
            let t = npy::read(p)?.to_bool().with_context(|| format!("{}: truth labels", p.display()))?;
            if t.len() != n {
                bail!("{}: {} labels for {} points", p.display(), t.len(), n);
            }
            Some(t)
        }
        None => None,
    };
    let params = RansacParams {
        max_iterations: args.iterations,
        confidence: args.confidence,
        score_sample: args.score_sample,
        seed: args.seed,
        ..RansacParams::default()
    };
    let mut wall = Vec::new();
    let mut cpu = Vec::new();
    let mut last = None;
    for k in 0..=args.repeat.max(1) {
        let p = RansacParams { seed: args.seed.wrapping_add(k as u64), ..params.clone() };
        let (t0, c0) = (Instant::now(), cpu_time_ms());
        let res = ransac_plane(&points, Tolerance::Fixed(args.threshold), None, &p);
        let (dt, dc) = (t0.elapsed().as_secs_f64() * 1e3, cpu_time_ms() - c0);
        if k > 0 {
            wall.push(dt);
            cpu.push(dc);
        }
        last = res;
    }
    let res = last.with_context(|| format!("{}: no plane found", args.points.display()))?;
    let mut line = serde_json::json!({
        "tool": "planeforge",
        "n": n,
        "median_ms": r3(median(&mut wall.clone())),
        "min_ms": r3(wall.iter().copied().fold(f64::INFINITY, f64::min)),
        "cpu_ms": r3(median(&mut cpu)),
        "normal": res.plane.n.as_slice(),
        "offset": res.plane.d,
        "inliers": res.inliers.len(),
        "iterations": res.iterations,
        "rms": res.rms,
        "runs": wall.len(),
        "thresh": args.threshold,
        "iters": args.iterations,
        "score_sample": args.score_sample,
        "file": args.points.file_name().map(|f| f.to_string_lossy().into_owned()),
    });
    if let Some(t) = &truth {
        let mut found = vec![false; n];
        res.inliers.iter().for_each(|&i| found[i as usize] = true);
        let tp = found.iter().zip(t).filter(|(a, b)| **a && **b).count() as f64;
        let (fp, fneg) = (res.inliers.len() as f64 - tp, t.iter().filter(|&&b| b).count() as f64 - tp);
        let f1 = if tp > 0.0 { 2.0 * tp / (2.0 * tp + fp + fneg) } else { 0.0 };
        line["f1"] = r3(f1).into();
    }
    if let Some(pj) = sibling(&args.points, "plane_", "json") {
        let text = std::fs::read_to_string(&pj).with_context(|| format!("reading {}", pj.display()))?;
        let v: serde_json::Value = serde_json::from_str(&text).with_context(|| format!("{}", pj.display()))?;
        if let (Some(nv), Some(d)) = (v["normal"].as_array(), v["offset"].as_f64()) {
            let nt: Vec<f64> = nv.iter().filter_map(|x| x.as_f64()).collect();
            if nt.len() == 3 {
                let nt = Vector3::new(nt[0], nt[1], nt[2]).normalize();
                let c = res.plane.n.dot(&nt);
                let off = if c >= 0.0 { (res.plane.d - d).abs() } else { (res.plane.d + d).abs() };
                line["angle_deg"] = r3(c.abs().min(1.0).acos().to_degrees()).into();
                line["offset_m"] = r3(off).into();
            }
        }
    }
    println!("{line}");
    Ok(())
}

/// `points_<N>.npy` → `<prefix><N>.<ext>` in the same folder, if that file exists.
fn sibling(points: &Path, prefix: &str, ext: &str) -> Option<PathBuf> {
    let stem = points.file_stem()?.to_str()?;
    let suffix = stem.strip_prefix("points_")?;
    let p = points.with_file_name(format!("{prefix}{suffix}.{ext}"));
    p.exists().then_some(p)
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let m = v.len() / 2;
    if v.len() % 2 == 1 {
        v[m]
    } else {
        0.5 * (v[m - 1] + v[m])
    }
}

fn r3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

/// CPU time of the whole process (all threads), ms.
fn cpu_time_ms() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 * 1e-6
}

/// A reader for the two .npy layouts the benchmark data uses (numeric arrays, C order, format
/// versions 1–3). Hand-written: the format is a short text header in front of raw little-endian
/// values, and the crates that read it bring ndarray along for no gain here.
mod npy {
    use anyhow::{bail, Context};
    use std::path::{Path, PathBuf};

    pub struct Array {
        pub path: PathBuf,
        pub dtype: String,
        pub shape: Vec<usize>,
        pub data: Vec<u8>,
    }

    pub fn read(path: &Path) -> anyhow::Result<Array> {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        parse(&bytes, path)
    }

    pub fn parse(bytes: &[u8], path: &Path) -> anyhow::Result<Array> {
        let p = path.display();
        if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
            bail!("{p}: byte 0: not a .npy file (expected the magic \\x93NUMPY)");
        }
        let (hlen, start) = match bytes[6] {
            1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10usize),
            2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
            v => bail!("{p}: byte 6: unsupported .npy format version {v}"),
        };
        let end = start.checked_add(hlen).filter(|&e| e <= bytes.len());
        let Some(end) = end else { bail!("{p}: byte {start}: header of {hlen} bytes runs past the end of the file") };
        let header = std::str::from_utf8(&bytes[start..end]).with_context(|| format!("{p}: byte {start}: header"))?;
        let descr = field(header, "descr").with_context(|| format!("{p}: byte {start}: header {header:?}"))?;
        let dtype = descr.trim().trim_matches(|c| c == '\'' || c == '"').to_string();
        let fortran = field(header, "fortran_order").with_context(|| format!("{p}: byte {start}: header"))?;
        if fortran.trim() != "False" {
            bail!("{p}: byte {start}: Fortran-order arrays are not supported (save with np.ascontiguousarray)");
        }
        let shape_txt = field(header, "shape").with_context(|| format!("{p}: byte {start}: header"))?;
        let shape = shape_txt
            .trim()
            .trim_start_matches('(')
            .trim_end_matches(')')
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(|s| s.parse::<usize>())
            .collect::<Result<Vec<_>, _>>()
            .with_context(|| format!("{p}: byte {start}: shape {shape_txt:?}"))?;
        let item = match dtype.as_str() {
            "<f4" => 4,
            "<f8" => 8,
            "|b1" | "|u1" | "<u1" => 1,
            other => bail!("{p}: byte {start}: dtype {other:?} not supported (expected <f4, <f8 or |b1)"),
        };
        let count = shape.iter().try_fold(1usize, |a, &b| a.checked_mul(b));
        let need = count.and_then(|c| c.checked_mul(item));
        match need {
            Some(need) if bytes.len() - end == need => {}
            _ => bail!(
                "{p}: byte {end}: {} data bytes, expected {} for shape {shape:?} of {dtype}",
                bytes.len() - end,
                need.map_or_else(|| "more than addressable".to_string(), |n| n.to_string())
            ),
        }
        Ok(Array { path: path.to_path_buf(), dtype, shape, data: bytes[end..].to_vec() })
    }

    /// The value text of `'key': value` in the header dict (up to the next top-level comma).
    fn field<'a>(header: &'a str, key: &str) -> anyhow::Result<&'a str> {
        let k = header
            .find(&format!("'{key}'"))
            .or_else(|| header.find(&format!("\"{key}\"")))
            .with_context(|| format!("no '{key}' in the header"))?;
        let rest = &header[k + key.len() + 2..];
        let colon = rest.find(':').with_context(|| format!("no ':' after '{key}'"))?;
        let rest = &rest[colon + 1..];
        let mut depth = 0i32;
        for (i, ch) in rest.char_indices() {
            match ch {
                '(' | '[' => depth += 1,
                ')' | ']' => depth -= 1,
                ',' | '}' if depth == 0 => return Ok(&rest[..i]),
                _ => {}
            }
        }
        Ok(rest)
    }

    impl Array {
        pub fn to_f64(&self) -> anyhow::Result<Vec<f64>> {
            match self.dtype.as_str() {
                "<f4" => {
                    Ok(self.data.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64).collect())
                }
                "<f8" => Ok(self
                    .data
                    .chunks_exact(8)
                    .map(|b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]))
                    .collect()),
                d => bail!("{}: dtype {d} is not a float array", self.path.display()),
            }
        }

        pub fn to_bool(&self) -> anyhow::Result<Vec<bool>> {
            match self.dtype.as_str() {
                "|b1" | "|u1" | "<u1" => Ok(self.data.iter().map(|&b| b != 0).collect()),
                d => bail!("{}: dtype {d} is not a bool array", self.path.display()),
            }
        }
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        fn file(header: &str, data: &[u8]) -> Vec<u8> {
            let mut h = header.to_string();
            while (10 + h.len() + 1) % 64 != 0 {
                h.push(' ');
            }
            h.push('\n');
            let mut v = b"\x93NUMPY\x01\x00".to_vec();
            v.extend_from_slice(&(h.len() as u16).to_le_bytes());
            v.extend_from_slice(h.as_bytes());
            v.extend_from_slice(data);
            v
        }

        #[test]
        fn reads_float_and_bool_arrays() {
            let data: Vec<u8> = [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0].iter().flat_map(|v| v.to_le_bytes()).collect();
            let a =
                parse(&file("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }", &data), Path::new("p.npy"))
                    .unwrap();
            assert_eq!(a.shape, vec![2, 3]);
            assert_eq!(a.to_f64().unwrap(), vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
            let b = parse(
                &file("{'descr': '|b1', 'fortran_order': False, 'shape': (3,), }", &[1, 0, 1]),
                Path::new("t.npy"),
            )
            .unwrap();
            assert_eq!(b.to_bool().unwrap(), vec![true, false, true]);
        }

        #[test]
        fn rejects_bad_files_with_positions() {
            let e = parse(b"not an npy file", Path::new("x.npy")).err().unwrap().to_string();
            assert!(e.contains("x.npy: byte 0"), "{e}");
            let short = file("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }", &[0; 20]);
            let e = parse(&short, Path::new("s.npy")).err().unwrap().to_string();
            let data_start = short.len() - 20;
            assert!(e.contains(&format!("s.npy: byte {data_start}: 20 data bytes, expected 24")), "{e}");
            let f = file("{'descr': '<f4', 'fortran_order': True, 'shape': (1,), }", &[0; 4]);
            assert!(parse(&f, Path::new("f.npy")).err().unwrap().to_string().contains("Fortran"));
            let i = file("{'descr': '<i8', 'fortran_order': False, 'shape': (1,), }", &[0; 8]);
            assert!(parse(&i, Path::new("i.npy")).err().unwrap().to_string().contains("not supported"));
        }
    }
}
