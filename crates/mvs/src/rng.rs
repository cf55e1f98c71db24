//! Counter-based random numbers: every draw is a hash of (seed, stream, pixel, draw), so a pixel's
//! numbers do not depend on which thread computes it or in what order.

/// SplitMix64's finaliser: a bijective mix of 64 bits.
#[inline]
fn mix(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// A stream of draws for one pass over an image (seed, image, pass, scale, iteration folded in).
#[derive(Clone, Copy, Debug)]
pub struct Stream(u64);

impl Stream {
    pub fn new(seed: u64, parts: &[u64]) -> Stream {
        let mut h = mix(seed ^ 0x6a09_e667_f3bc_c909);
        for &p in parts {
            h = mix(h ^ mix(p.wrapping_add(0x9e37_79b9_7f4a_7c15)));
        }
        Stream(h)
    }
    /// Draw `k` of pixel `pixel`, uniform in [0, 1).
    #[inline]
    pub fn uniform(self, pixel: usize, k: u32) -> f32 {
        let h = mix(self.0 ^ mix(((pixel as u64) << 8) ^ k as u64));
        // 24 high bits: every value is exact in f32 and below 1.
        (h >> 40) as f32 * (1.0 / (1u64 << 24) as f32)
    }
    /// Uniform in [-1, 1).
    #[inline]
    pub fn signed(self, pixel: usize, k: u32) -> f32 {
        2.0 * self.uniform(pixel, k) - 1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn draws_are_uniform_and_repeatable() {
        let s = Stream::new(7, &[1, 2, 3]);
        let n = 100_000;
        let mean = (0..n).map(|p| s.uniform(p, 0) as f64).sum::<f64>() / n as f64;
        assert!((mean - 0.5).abs() < 0.01, "{mean}");
        assert_eq!(s.uniform(42, 3), Stream::new(7, &[1, 2, 3]).uniform(42, 3));
        assert_ne!(s.uniform(42, 3), Stream::new(8, &[1, 2, 3]).uniform(42, 3));
        assert!((0..n).all(|p| (0.0..1.0).contains(&s.uniform(p, 1))));
    }
}
