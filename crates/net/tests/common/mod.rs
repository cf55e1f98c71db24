//! A tiny PlaneRecover export written by hand, following spec planerecover.md §1: a road plane
//! below the camera and a facade on the right, exact depth from the planes.
#![allow(dead_code)]
use image::{ImageBuffer, Luma, Rgb};
use std::path::Path;

pub const K: [f32; 4] = [48.0, 48.0, 48.0, 32.0]; // fx, fy, cx, cy for 96 × 64

/// Camera-frame planes as p = n/d (pᵀX = 1): road y = 1.5 m, facade x = 4 m.
pub const ROAD: [f32; 3] = [0.0, 1.0 / 1.5, 0.0];
pub const FACADE: [f32; 3] = [1.0 / 4.0, 0.0, 0.0];

/// (depth in metres, label 0/1, plane index or None) at pixel (x, y), sky/far = non-planar 60 m.
pub fn scene(x: usize, y: usize, k: [f32; 4], shift: f32) -> (f32, u8, Option<usize>) {
    let rx = (x as f32 - k[2]) / k[0];
    let ry = (y as f32 - k[3]) / k[1];
    let mut best: Option<(f32, usize)> = None;
    for (i, p) in [ROAD, [FACADE[0] * (1.0 + shift), 0.0, 0.0]].iter().enumerate() {
        let inv = p[0] * rx + p[1] * ry + p[2];
        if inv > 1e-6 {
            let z = 1.0 / inv;
            if z < 40.0 && best.is_none_or(|(bz, _)| z < bz) {
                best = Some((z, i));
            }
        }
    }
    match best {
        Some((z, i)) => (z, 1, Some(i)),
        None => (60.0, 0, None),
    }
}

pub struct Fixture {
    pub width: u32,
    pub height: u32,
    pub frames: usize,
}

/// Writes `frames` samples into folder `00` and the list files `train_<n>.txt`, `tst_1.txt`.
pub fn write_export(root: &Path, f: &Fixture) {
    let dir = root.join("00");
    std::fs::create_dir_all(&dir).unwrap();
    let sx = f.width as f32 / 96.0;
    let sy = f.height as f32 / 64.0;
    let k = [K[0] * sx, K[1] * sy, K[2] * sx, K[3] * sy];
    let mut list = String::new();
    for i in 0..f.frames {
        let name = format!("{:06}", i);
        let shift = i as f32 * 0.05;
        let mut rgb = ImageBuffer::<Rgb<u8>, Vec<u8>>::new(f.width, f.height);
        let mut depth = ImageBuffer::<Rgb<u16>, Vec<u16>>::new(f.width, f.height);
        let mut label = ImageBuffer::<Luma<u8>, Vec<u8>>::new(f.width, f.height);
        for y in 0..f.height {
            for x in 0..f.width {
                let (z, l, plane) = scene(x as usize, y as usize, k, shift);
                let cm = (z * 100.0).round() as u16;
                depth.put_pixel(x, y, Rgb([cm, cm, cm]));
                label.put_pixel(x, y, Luma([l]));
                let stripe = ((x / 4 + y / 4) % 2) as u8 * 30;
                let c = match plane {
                    Some(0) => [90 + stripe, 90 + stripe, 95 + stripe],
                    Some(_) => [170 + stripe, 110, 80],
                    None => [120, 170, 230],
                };
                rgb.put_pixel(x, y, Rgb(c));
            }
        }
        rgb.save(dir.join(format!("{name}.jpg"))).unwrap();
        depth.save(dir.join(format!("{name}_depth.png"))).unwrap();
        label.save(dir.join(format!("{name}_label.png"))).unwrap();
        std::fs::write(
            dir.join(format!("{name}_cam.txt")),
            format!("{:.6},0.,{:.6},0.,{:.6},{:.6},0.,0.,1.", k[0], k[2], k[1], k[3]),
        )
        .unwrap();
        list.push_str(&format!("00 {name}\n"));
    }
    std::fs::write(root.join(format!("train_{}.txt", f.frames)), &list).unwrap();
    let first = list.lines().next().unwrap_or("").to_string();
    std::fs::write(root.join("tst_1.txt"), format!("{first}\n")).unwrap();
}
