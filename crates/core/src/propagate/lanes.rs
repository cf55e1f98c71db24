//! Eight pixels of a row as one SIMD value: the loads and stores the per-pixel passes share.
use wide::{f32x8, u32x8};

/// `s[i..i + 8]` as eight lanes.
#[inline(always)]
pub fn f32s(s: &[f32], i: usize) -> f32x8 {
    let s = &s[i..i + 8];
    f32x8::new([s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7]])
}

/// `s[i..i + 8]` as eight lanes.
#[inline(always)]
pub fn u32s(s: &[u32], i: usize) -> u32x8 {
    let s = &s[i..i + 8];
    u32x8::new([s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7]])
}

/// Writes eight lanes to `s[i..i + 8]`.
#[inline(always)]
pub fn put_f32s(s: &mut [f32], i: usize, v: f32x8) {
    s[i..i + 8].copy_from_slice(v.as_array());
}

/// Writes eight lanes to `s[i..i + 8]`.
#[inline(always)]
pub fn put_u32s(s: &mut [u32], i: usize, v: u32x8) {
    s[i..i + 8].copy_from_slice(v.as_array());
}
