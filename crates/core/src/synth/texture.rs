//! Procedural materials: albedo (linear RGB) as a function of surface coordinates in metres.
//! Fine detail fades to its mean once a pixel covers more than a detail's size (`footprint`,
//! metres per pixel on the surface), which keeps distant facades from aliasing into noise.
use super::hash::{fbm2, hash3, unit, unit3, value2, value3};

/// Surface materials. `tint` picks a colour from the material's palette; sizes are decimetres.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Material {
    Asphalt,
    Paving { tint: u8 },
    Kerb,
    Brick { tint: u8 },
    Plaster { tint: u8 },
    Glass { tint: u8, w_dm: u8, h_dm: u8 },
    ShopGlass { tint: u8, w_dm: u8, h_dm: u8 },
    Door { tint: u8, w_dm: u8, h_dm: u8 },
    Roof { tint: u8 },
    Foliage { tint: u8 },
    Bark,
    Metal { tint: u8 },
    CarPaint { tint: u8 },
    CarCabin { tint: u8 },
}

impl Material {
    /// Glass-like surfaces mirror the sky.
    pub fn reflectance(self) -> f64 {
        match self {
            Material::Glass { .. } => 0.35,
            Material::ShopGlass { .. } => 0.25,
            Material::CarCabin { .. } => 0.2,
            Material::CarPaint { .. } => 0.08,
            _ => 0.0,
        }
    }
}

type Rgb = [f64; 3];

/// Road markings need street coordinates: `along`/`across` in the block's frame.
#[derive(Clone, Copy, Debug)]
pub struct RoadCoords {
    pub along: f64,
    pub across: f64,
    /// Block length (intersections start at along = length) and half width kerb to kerb.
    pub length: f64,
    pub half_width: f64,
    /// Width of the parking lane along each kerb.
    pub parking: f64,
}

const BRICK: [Rgb; 5] =
    [[0.42, 0.14, 0.08], [0.50, 0.24, 0.12], [0.55, 0.42, 0.25], [0.33, 0.12, 0.09], [0.60, 0.55, 0.45]];
const PLASTER: [Rgb; 7] = [
    [0.78, 0.72, 0.60],
    [0.85, 0.84, 0.80],
    [0.72, 0.55, 0.32],
    [0.55, 0.58, 0.60],
    [0.70, 0.45, 0.40],
    [0.60, 0.68, 0.62],
    [0.82, 0.76, 0.50],
];
const FRAME: [Rgb; 4] = [[0.85, 0.85, 0.83], [0.12, 0.12, 0.12], [0.35, 0.22, 0.12], [0.25, 0.33, 0.28]];
const CAR: [Rgb; 8] = [
    [0.75, 0.75, 0.76],
    [0.05, 0.05, 0.06],
    [0.55, 0.06, 0.05],
    [0.08, 0.16, 0.42],
    [0.85, 0.85, 0.85],
    [0.30, 0.32, 0.34],
    [0.10, 0.28, 0.16],
    [0.70, 0.55, 0.20],
];

#[inline]
fn scale(c: Rgb, s: f64) -> Rgb {
    [c[0] * s, c[1] * s, c[2] * s]
}

#[inline]
fn mix(a: Rgb, b: Rgb, t: f64) -> Rgb {
    [a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t, a[2] + (b[2] - a[2]) * t]
}

/// How much of a detail of size `size` metres survives at this footprint (1 sharp, 0 averaged).
#[inline]
fn detail(footprint: f64, size: f64) -> f64 {
    (1.5 - footprint / size).clamp(0.0, 1.0)
}

/// Albedo of `material` at surface coordinates `uv` (metres). `object` varies the look between
/// objects of one material; `road` is only read for asphalt.
pub fn albedo(material: Material, uv: [f64; 2], object: u32, footprint: f64, road: Option<&RoadCoords>) -> Rgb {
    let [u, v] = uv;
    let ok = object as u64;
    match material {
        Material::Asphalt => {
            let grain =
                detail(footprint, 0.025) * (unit3(11, (u * 40.0).floor() as i64, (v * 40.0).floor() as i64, 0) - 0.5);
            let blobs = detail(footprint, 0.1) * (value2(13, u * 8.0, v * 8.0) - 0.5);
            let patch = fbm2(12, u * 0.3, v * 0.3);
            let base = 0.07 + 0.045 * patch + 0.06 * grain + 0.05 * blobs;
            let mut c = [base, base, base * 1.04];
            if let Some(r) = road {
                let paint = marking(r, footprint);
                c = mix(c, [0.7, 0.7, 0.67], paint);
            }
            c
        }
        Material::Paving { tint } => {
            let size = if tint % 2 == 0 { 0.4 } else { 0.3 };
            let (iu, iv) = ((u / size).floor(), (v / size).floor());
            let tile = 0.85 + 0.3 * unit3(21, iu as i64, iv as i64, tint as i64);
            let base: Rgb = if tint % 3 == 2 { [0.42, 0.38, 0.34] } else { [0.45, 0.45, 0.44] };
            let joint = pulse(u / size, 0.04, footprint / size).max(pulse(v / size, 0.04, footprint / size));
            let c = mix(scale(base, 1.0 + (tile - 1.0) * detail(footprint, size * 0.5)), scale(base, 0.6), joint);
            scale(c, 0.8 + 0.3 * fbm2(22 ^ tint as u64, u * 0.6, v * 0.6))
        }
        Material::Kerb => {
            let joint = (u - u.floor()) < 0.015;
            let speck = detail(footprint, 0.02) * (unit3(31, (u * 60.0) as i64, (v * 60.0) as i64, 0) - 0.5);
            let b = if joint && footprint < 0.03 { 0.3 } else { 0.55 + 0.1 * speck };
            [b, b, b * 0.98]
        }
        Material::Brick { tint } => {
            let base = BRICK[tint as usize % BRICK.len()];
            let course = 0.075;
            let row = (v / course).floor();
            let shift = if (row as i64) & 1 == 1 { 0.1125 } else { 0.0 };
            let col = ((u + shift) / 0.225).floor();
            let mortar_c: Rgb = [0.62, 0.60, 0.56];
            let h = unit3(41 ^ ok, col as i64, row as i64, 0);
            let brick_c = mix(base, scale(base, 0.75 + 0.45 * h), detail(footprint, 0.1));
            // Mortar coverage of the pixel footprint (box-filtered joints, no moiré).
            let bed = pulse(v / course, 0.14, footprint / course);
            let head = pulse((u + shift) / 0.225, 0.045, footprint / 0.225);
            let m = bed + head - bed * head;
            let c = mix(brick_c, mortar_c, m);
            scale(c, 0.85 + 0.25 * fbm2(42 ^ ok, u * 0.7, v * 0.7))
        }
        Material::Plaster { tint } => {
            let base = PLASTER[tint as usize % PLASTER.len()];
            let grain = detail(footprint, 0.015) * (unit3(51, (u * 80.0) as i64, (v * 80.0) as i64, 0) - 0.5);
            let rough = detail(footprint, 0.12) * (value2(53 ^ ok, u * 8.0, v * 8.0) - 0.5);
            let stain = fbm2(52 ^ ok, u * 0.8, v * 0.4);
            let streak = value2(54 ^ ok, u * 3.0, v * 0.25);
            scale(base, 0.8 + 0.22 * stain + 0.1 * streak + 0.1 * grain + 0.12 * rough)
        }
        Material::Glass { tint, w_dm, h_dm } => {
            let (w, h) = (w_dm as f64 * 0.1, h_dm as f64 * 0.1);
            let frame = FRAME[tint as usize % FRAME.len()];
            let f = 0.07;
            let mut is_frame = u < f || u > w - f || v < f || v > h - f;
            if w > 1.1 && (u - w * 0.5).abs() < f * 0.5 {
                is_frame = true;
            }
            if h > 1.2 && (v - h * 0.7).abs() < f * 0.5 {
                is_frame = true;
            }
            let pane = 0.04 + 0.05 * unit(hash3(61, object as i64, 0, 0)) + 0.03 * value2(62 ^ ok, u * 2.0, v * 2.0);
            let glass = [pane * 0.9, pane, pane * 1.15];
            mix(glass, frame, if is_frame { detail(footprint, f) * 0.8 + 0.2 } else { 0.0 })
        }
        Material::ShopGlass { tint, w_dm, h_dm } => {
            let (w, h) = (w_dm as f64 * 0.1, h_dm as f64 * 0.1);
            let frame = FRAME[(tint as usize + 1) % FRAME.len()];
            let f = 0.09;
            let is_frame = u < f || u > w - f || v < f || v > h - f || (v - h + 0.5).abs() < f * 0.4;
            let inside = 0.05 + 0.12 * value2(71 ^ ok, u * 1.5, v * 3.0).powi(2);
            let warm = [inside * 1.2, inside, inside * 0.8];
            mix(warm, frame, if is_frame { detail(footprint, f) * 0.8 + 0.2 } else { 0.0 })
        }
        Material::Door { tint, w_dm, h_dm } => {
            let (w, h) = (w_dm as f64 * 0.1, h_dm as f64 * 0.1);
            let wood: Rgb = match tint % 4 {
                0 => [0.28, 0.15, 0.07],
                1 => [0.12, 0.18, 0.12],
                2 => [0.10, 0.12, 0.22],
                _ => [0.40, 0.28, 0.16],
            };
            let grain = 0.9 + 0.2 * value2(81, u * 3.0, v * 40.0);
            let m = 0.12;
            let leaf = w > 1.4 && (u - w * 0.5).abs() < 0.02;
            let panel = u > m && u < w - m && ((v > m && v < h * 0.45) || (v > h * 0.52 && v < h - m));
            let groove = !panel && u > m * 0.6 && u < w - m * 0.6 && v > m * 0.6 && v < h - m * 0.6;
            let s = if leaf || groove { 0.6 } else { 1.0 };
            scale(wood, grain * (1.0 + (s - 1.0) * detail(footprint, 0.05)))
        }
        Material::Roof { tint } => {
            let base: Rgb = if tint % 2 == 0 { [0.22, 0.23, 0.26] } else { [0.45, 0.20, 0.12] };
            let row = (v / 0.22).floor();
            let col = ((u + if (row as i64) & 1 == 1 { 0.15 } else { 0.0 }) / 0.3).floor();
            let fv = v / 0.22 - row;
            let h = unit3(91 ^ ok, col as i64, row as i64, 0);
            let sharp = if fv < 0.12 { scale(base, 0.55) } else { scale(base, 0.8 + 0.4 * h) };
            mix(scale(base, 0.9), sharp, detail(footprint, 0.1))
        }
        Material::Foliage { tint } => {
            // uv are the crown's local x and z; a third coordinate comes from the object.
            let n1 = value3(101 ^ ok, u * 2.5, v * 2.5, ok as f64 * 0.37);
            let n2 = value3(102, u * 9.0, v * 9.0, 0.5) * detail(footprint, 0.08);
            let base: Rgb = match tint % 3 {
                0 => [0.10, 0.22, 0.06],
                1 => [0.16, 0.26, 0.08],
                _ => [0.08, 0.18, 0.08],
            };
            scale(base, 0.55 + 0.6 * n1 + 0.4 * (n2 - 0.5))
        }
        Material::Bark => {
            let s = 0.8 + 0.3 * value2(111, u * 30.0, v * 3.0);
            [0.20 * s, 0.14 * s, 0.09 * s]
        }
        Material::Metal { tint } => match tint % 4 {
            0 => [0.12, 0.13, 0.13],
            1 => [0.10, 0.20, 0.14],
            2 => [0.45, 0.46, 0.47],
            _ => [0.025, 0.025, 0.03],
        },
        Material::CarPaint { tint } => {
            let paint = CAR[tint as usize % CAR.len()];
            // Local z of the body ellipsoid: the lowest part reads as tyres and shadowed sills.
            if v < -0.3 {
                [0.03, 0.03, 0.03]
            } else if (v + 0.05).abs() < 0.025 {
                scale(paint, 0.5)
            } else {
                paint
            }
        }
        Material::CarCabin { tint } => {
            let paint = CAR[tint as usize % CAR.len()];
            if v > 0.02 {
                [0.03, 0.035, 0.04]
            } else {
                paint
            }
        }
    }
}

/// Fraction of the interval [x − w/2, x + w/2] inside the periodic pulse [k, k + width) (period
/// 1): a box filter of joint lines over a pixel's footprint `w`.
#[inline]
fn pulse(x: f64, width: f64, w: f64) -> f64 {
    let integral = |t: f64| t.floor() * width + (t - t.floor()).min(width);
    if w < 1e-6 {
        return if x - x.floor() < width { 1.0 } else { 0.0 };
    }
    ((integral(x + w / 2.0) - integral(x - w / 2.0)) / w).clamp(0.0, 1.0)
}

/// Painted road markings (0 = asphalt, 1 = paint), anti-aliased by the footprint.
fn marking(r: &RoadCoords, footprint: f64) -> f64 {
    let soft = |dist: f64, half: f64| ((half + 0.5 * footprint - dist) / footprint.max(1e-3)).clamp(0.0, 1.0);
    let mut paint: f64 = 0.0;
    if r.along >= 0.0 && r.along <= r.length {
        // Dashed centre line: 3 m paint, 6 m gap.
        if (r.along.rem_euclid(9.0)) < 3.0 && r.along < r.length - 6.0 && r.along > 2.0 {
            paint = paint.max(soft(r.across.abs(), 0.06));
        }
        // Parking lane edges.
        if r.parking > 0.0 && r.along > 2.0 && r.along < r.length - 6.0 {
            paint = paint.max(soft((r.across.abs() - (r.half_width - r.parking)).abs(), 0.05));
        }
        // Zebra crossing before the intersection.
        if r.along > r.length - 4.5 && r.along < r.length - 1.5 && r.across.abs() < r.half_width - 0.3 {
            let stripe = (r.across + 0.25).rem_euclid(1.0);
            if stripe < 0.5 {
                paint = paint.max(detail(footprint, 0.25).max(0.5));
            }
        }
    }
    paint.min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn brick_shows_mortar_up_close_and_averages_far_away() {
        let m = Material::Brick { tint: 0 };
        let near: Vec<f64> = (0..200).map(|i| albedo(m, [i as f64 * 0.013, 0.35], 0, 0.002, None)[0]).collect();
        let far: Vec<f64> = (0..200).map(|i| albedo(m, [i as f64 * 0.013, 0.35], 0, 0.5, None)[0]).collect();
        let spread = |v: &[f64]| {
            let m = v.iter().sum::<f64>() / v.len() as f64;
            (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
        };
        assert!(spread(&near) > 2.0 * spread(&far), "{} {}", spread(&near), spread(&far));
    }

    #[test]
    fn centre_line_is_painted_and_lane_is_not() {
        let r = RoadCoords { along: 10.0, across: 0.0, length: 60.0, half_width: 6.0, parking: 2.0 };
        assert!(albedo(Material::Asphalt, [0.0, 0.0], 0, 0.01, Some(&r))[0] > 0.5);
        let r = RoadCoords { across: 2.0, ..r };
        assert!(albedo(Material::Asphalt, [0.0, 0.0], 0, 0.01, Some(&r))[0] < 0.3);
    }
}
