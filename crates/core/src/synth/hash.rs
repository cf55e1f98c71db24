//! Stateless randomness: every per-pixel and per-texel value is a hash of its coordinates and the
//! seed, so results do not depend on thread scheduling or on the order pixels are visited.

/// SplitMix64 finaliser: a cheap bijective 64-bit mixer.
#[inline]
pub fn mix(mut x: u64) -> u64 {
    x ^= x >> 30;
    x = x.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x ^= x >> 27;
    x = x.wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// Hash of a key and up to three integer coordinates (one mixing round: textures and noise
/// call this millions of times per frame).
#[inline]
pub fn hash3(key: u64, a: i64, b: i64, c: i64) -> u64 {
    mix(key
        ^ (a as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
        ^ (b as u64).wrapping_mul(0xc2b2_ae3d_27d4_eb4f).rotate_left(21)
        ^ (c as u64).wrapping_mul(0x1656_67b1_9e37_79f9).rotate_left(42))
}

/// A small generator for the random values of one pixel: seeded by (key, pixel index), each
/// draw one SplitMix64 step.
pub struct PixelRng(u64);

impl PixelRng {
    #[inline]
    pub fn new(key: u64, index: u64) -> PixelRng {
        PixelRng(mix(key ^ index.wrapping_mul(0xd1b5_4a32_d192_ed03)))
    }
    #[inline]
    pub fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        mix(self.0)
    }
    /// Uniform in [0, 1).
    #[inline]
    pub fn unit(&mut self) -> f64 {
        unit(self.next())
    }
    /// Approximately standard normal (sum of four uniforms, rescaled; |x| ≤ 3.47).
    #[inline]
    pub fn gauss(&mut self) -> f64 {
        let h = self.next();
        let s = (h & 0xffff) + ((h >> 16) & 0xffff) + ((h >> 32) & 0xffff) + (h >> 48);
        (s as f64 / 65535.0 - 2.0) * 3f64.sqrt()
    }
}

/// Three approximately normal values (triangular, unit variance) from one hash.
#[inline]
pub fn tri3(h: u64) -> [f64; 3] {
    let mut out = [0.0; 3];
    for (i, o) in out.iter_mut().enumerate() {
        let a = (h >> (21 * i)) & 0x3ff;
        let b = (h >> (21 * i + 10)) & 0x3ff;
        *o = ((a + b) as f64 / 1023.0 - 1.0) * 6f64.sqrt();
    }
    out
}

/// A value-noise field sampled on a coarse lattice once, interpolated per pixel: far cheaper
/// than hashing at every pixel.
pub struct Field {
    cell: f64,
    nx: usize,
    values: Vec<f32>,
}

impl Field {
    /// Values in [0, 1) on a lattice of `cell` pixels covering a `w`×`h` image.
    pub fn new(key: u64, w: usize, h: usize, cell: f64) -> Field {
        let nx = (w as f64 / cell).ceil() as usize + 2;
        let ny = (h as f64 / cell).ceil() as usize + 2;
        let values = (0..nx * ny).map(|i| unit3(key, (i % nx) as i64, (i / nx) as i64, 0) as f32).collect();
        Field { cell, nx, values }
    }
    #[inline]
    pub fn at(&self, col: usize, row: usize) -> f64 {
        let x = col as f64 / self.cell;
        let y = row as f64 / self.cell;
        let (xi, yi) = (x as usize, y as usize);
        let (tx, ty) = (smooth(x - xi as f64), smooth(y - yi as f64));
        let i = yi * self.nx + xi;
        let (v00, v10, v01, v11) =
            (self.values[i], self.values[i + 1], self.values[i + self.nx], self.values[i + self.nx + 1]);
        let a = v00 as f64 + (v10 - v00) as f64 * tx;
        let b = v01 as f64 + (v11 - v01) as f64 * tx;
        a + (b - a) * ty
    }
}

/// Uniform in [0, 1) from a hash.
#[inline]
pub fn unit(h: u64) -> f64 {
    (h >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// Uniform in [0, 1) at integer coordinates.
#[inline]
pub fn unit3(key: u64, a: i64, b: i64, c: i64) -> f64 {
    unit(hash3(key, a, b, c))
}

/// Standard normal at integer coordinates (Box–Muller on two hashes).
#[inline]
pub fn gauss3(key: u64, a: i64, b: i64, c: i64) -> f64 {
    let h = hash3(key, a, b, c);
    let u1 = unit(h).max(1e-300);
    let u2 = unit(mix(h ^ 0x5851_f42d_4c95_7f2d));
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// Derives an independent key for a named stream (e.g. "depth noise of frame 7").
#[inline]
pub fn stream(seed: u64, what: u64, index: u64) -> u64 {
    mix(mix(seed ^ what.wrapping_mul(0xd6e8_feb8_6659_fd93)) ^ index)
}

#[inline]
fn smooth(t: f64) -> f64 {
    t * t * (3.0 - 2.0 * t)
}

/// 2-D value noise in [0, 1), lattice spacing 1.
pub fn value2(key: u64, x: f64, y: f64) -> f64 {
    let (xf, yf) = (x.floor(), y.floor());
    let (xi, yi) = (xf as i64, yf as i64);
    let (tx, ty) = (smooth(x - xf), smooth(y - yf));
    let v00 = unit3(key, xi, yi, 0);
    let v10 = unit3(key, xi + 1, yi, 0);
    let v01 = unit3(key, xi, yi + 1, 0);
    let v11 = unit3(key, xi + 1, yi + 1, 0);
    let a = v00 + (v10 - v00) * tx;
    let b = v01 + (v11 - v01) * tx;
    a + (b - a) * ty
}

/// 3-D value noise in [0, 1), lattice spacing 1.
pub fn value3(key: u64, x: f64, y: f64, z: f64) -> f64 {
    let (xf, yf, zf) = (x.floor(), y.floor(), z.floor());
    let (xi, yi, zi) = (xf as i64, yf as i64, zf as i64);
    let (tx, ty, tz) = (smooth(x - xf), smooth(y - yf), smooth(z - zf));
    let l = |dx: i64, dy: i64, dz: i64| unit3(key, xi + dx, yi + dy, zi + dz);
    let lerp = |a: f64, b: f64, t: f64| a + (b - a) * t;
    let x00 = lerp(l(0, 0, 0), l(1, 0, 0), tx);
    let x10 = lerp(l(0, 1, 0), l(1, 1, 0), tx);
    let x01 = lerp(l(0, 0, 1), l(1, 0, 1), tx);
    let x11 = lerp(l(0, 1, 1), l(1, 1, 1), tx);
    lerp(lerp(x00, x10, ty), lerp(x01, x11, ty), tz)
}

/// Two-octave 2-D noise in [0, 1).
pub fn fbm2(key: u64, x: f64, y: f64) -> f64 {
    (value2(key, x, y) * 2.0 + value2(key ^ 0x77, x * 2.03, y * 2.03)) / 3.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unit_values_cover_the_interval_evenly() {
        let n = 20_000;
        let mut bins = [0usize; 10];
        for i in 0..n {
            let u = unit3(42, i, 0, 0);
            assert!((0.0..1.0).contains(&u));
            bins[(u * 10.0) as usize] += 1;
        }
        for b in bins {
            assert!((b as f64 - n as f64 / 10.0).abs() < 0.1 * n as f64 / 10.0, "{bins:?}");
        }
    }

    #[test]
    fn gaussian_has_unit_variance() {
        let n = 20_000;
        let xs: Vec<f64> = (0..n).map(|i| gauss3(7, i, 3, 1)).collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 0.03, "{mean}");
        assert!((var - 1.0).abs() < 0.05, "{var}");
    }

    #[test]
    fn pixel_rng_gaussian_has_unit_variance() {
        let mut r = PixelRng::new(3, 17);
        let xs: Vec<f64> = (0..20_000).map(|_| r.gauss()).collect();
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        assert!(mean.abs() < 0.03 && (var - 1.0).abs() < 0.05, "{mean} {var}");
        let t: Vec<f64> = (0..20_000u64).flat_map(|i| tri3(mix(i))).collect();
        let var = t.iter().map(|x| x * x).sum::<f64>() / t.len() as f64;
        assert!((var - 1.0).abs() < 0.05, "{var}");
    }

    #[test]
    fn value_noise_is_continuous() {
        for i in 0..100 {
            let x = i as f64 * 0.37;
            let a = value2(1, x, 2.5);
            let b = value2(1, x + 1e-4, 2.5);
            assert!((a - b).abs() < 1e-3);
        }
    }
}
