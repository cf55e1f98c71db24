//! Convolution gradients on the CPU as im2col / col2im around a GEMM (the `gemm` crate).
//!
//! One im2col view serves all four gradients: a `Window` samples a source image of `c`
//! channels with a `kh`×`kw` kernel at `oh`×`ow` positions, giving a column matrix of
//! `c·kh·kw` rows (channel-major, then kernel row, kernel column: the layout of a conv weight)
//! by `oh·ow` positions.
//! - conv weight gradient: Σ_b dy[b] · col(x[b])ᵀ
//! - conv input gradient: col2im(Wᵀ · dy[b])
//! - transposed-conv weight gradient: Σ_b x[b] · col(dy[b])ᵀ, the window being the
//!   forward convolution that the transposed one is the adjoint of.
//!
//! Work is cut into bands of whole output rows so that a band's columns stay in cache.
//! Every sum runs in an order fixed by the shapes alone (never by how rayon splits the work),
//! so results are bit-identical from run to run.
use gemm::Parallelism;
use rayon::prelude::*;

/// How a kernel samples a source image; see the module docs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    /// Source channels, height and width.
    pub c: usize,
    pub h: usize,
    pub w: usize,
    /// Kernel height and width.
    pub kh: usize,
    pub kw: usize,
    pub stride: [usize; 2],
    /// Padding before the first row and column (the end padding only shapes `oh`, `ow`).
    pub pad: [usize; 2],
    pub dilation: [usize; 2],
    /// Sampling positions (the convolution's output size).
    pub oh: usize,
    pub ow: usize,
}

/// Columns of one band are kept under this many floats (2 MiB) where a row allows.
const BAND_FLOATS: usize = 1 << 19;
/// Fewest positions per band (GEMM efficiency).
const MIN_BAND_POSITIONS: usize = 256;
/// Most partial sums of a weight gradient (each is one weight-sized buffer).
const MAX_PARTIALS: usize = 8;

impl Window {
    /// Rows of the column matrix: c·kh·kw.
    pub fn rows(&self) -> usize {
        self.c * self.kh * self.kw
    }

    /// Sampling positions: oh·ow.
    pub fn positions(&self) -> usize {
        self.oh * self.ow
    }

    /// Output rows per band.
    fn band_rows(&self) -> usize {
        let by_cache = BAND_FLOATS / (self.rows() * self.ow).max(1);
        let by_gemm = MIN_BAND_POSITIONS.div_ceil(self.ow.max(1));
        by_cache.max(by_gemm).clamp(1, self.oh.max(1))
    }

    fn bands(&self) -> Vec<(usize, usize)> {
        let step = self.band_rows();
        (0..self.oh).step_by(step).map(|r0| (r0, (r0 + step).min(self.oh))).collect()
    }

    /// Positions `o` of one row whose source column `o·s + off` lies inside `0..n`.
    fn valid(n: usize, positions: usize, stride: usize, off: isize) -> (usize, usize) {
        let s = stride as isize;
        let lo = if off >= 0 { 0 } else { ((-off) + s - 1) / s };
        let hi = if n as isize - off <= 0 { 0 } else { (n as isize - 1 - off) / s + 1 };
        let hi = (hi.max(0) as usize).min(positions);
        ((lo as usize).min(hi), hi)
    }

    fn col_offset(&self, j: usize) -> isize {
        (j * self.dilation[1]) as isize - self.pad[1] as isize
    }

    /// Source row sampled by output row `r` at kernel row `i`, if inside the image.
    fn src_row(&self, r: usize, i: usize) -> Option<usize> {
        let y = (r * self.stride[0] + i * self.dilation[0]) as isize - self.pad[0] as isize;
        (y >= 0 && (y as usize) < self.h).then_some(y as usize)
    }
}

/// Columns of output rows `r0..r1` of one source image (`c·h·w`) into `col`
/// (`rows × (r1 − r0)·ow`, row-major).
pub fn im2col(src: &[f32], g: &Window, r0: usize, r1: usize, col: &mut [f32]) {
    let lt = (r1 - r0) * g.ow;
    let plane_len = g.h * g.w;
    let s = g.stride[1];
    for ci in 0..g.c {
        let plane = &src[ci * plane_len..(ci + 1) * plane_len];
        for i in 0..g.kh {
            for j in 0..g.kw {
                let row = &mut col[((ci * g.kh + i) * g.kw + j) * lt..][..lt];
                let off = g.col_offset(j);
                let (lo, hi) = Window::valid(g.w, g.ow, s, off);
                for (t, r) in (r0..r1).enumerate() {
                    let out = &mut row[t * g.ow..(t + 1) * g.ow];
                    let Some(y) = g.src_row(r, i) else {
                        out.fill(0.0);
                        continue;
                    };
                    let line = &plane[y * g.w..(y + 1) * g.w];
                    out[..lo].fill(0.0);
                    out[hi..].fill(0.0);
                    if lo == hi {
                        continue;
                    }
                    let start = (lo as isize * s as isize + off) as usize;
                    if s == 1 {
                        out[lo..hi].copy_from_slice(&line[start..start + (hi - lo)]);
                    } else {
                        for (o, v) in out[lo..hi].iter_mut().zip(line[start..].iter().step_by(s)) {
                            *o = *v;
                        }
                    }
                }
            }
        }
    }
}

/// Adds the columns `dcol` (`rows × (r1 − r0)·ow`) of output rows `r0..r1` back into channel
/// `ci` of a source-shaped gradient (`plane`: `h·w`), the adjoint of [`im2col`].
pub fn col2im_channel(dcol: &[f32], g: &Window, r0: usize, r1: usize, ci: usize, plane: &mut [f32]) {
    let lt = (r1 - r0) * g.ow;
    let s = g.stride[1];
    for i in 0..g.kh {
        for j in 0..g.kw {
            let row = &dcol[((ci * g.kh + i) * g.kw + j) * lt..][..lt];
            let off = g.col_offset(j);
            let (lo, hi) = Window::valid(g.w, g.ow, s, off);
            if lo == hi {
                continue;
            }
            let start = (lo as isize * s as isize + off) as usize;
            for (t, r) in (r0..r1).enumerate() {
                let Some(y) = g.src_row(r, i) else { continue };
                let line = &mut plane[y * g.w..(y + 1) * g.w];
                let from = &row[t * g.ow + lo..t * g.ow + hi];
                if s == 1 {
                    for (d, v) in line[start..start + (hi - lo)].iter_mut().zip(from) {
                        *d += *v;
                    }
                } else {
                    for (d, v) in line[start..].iter_mut().step_by(s).zip(from) {
                        *d += *v;
                    }
                }
            }
        }
    }
}

fn threads() -> usize {
    rayon::current_num_threads().max(1)
}

/// `dst (m×n) = [dst +] lhs (m×k) · rhs (k×n)`, strides in elements (row, column).
#[allow(clippy::too_many_arguments)]
fn gemm_into(
    m: usize,
    n: usize,
    k: usize,
    dst: &mut [f32],
    dst_rs: usize,
    accumulate: bool,
    lhs: &[f32],
    lhs_rs: usize,
    lhs_cs: usize,
    rhs: &[f32],
    rhs_rs: usize,
    rhs_cs: usize,
    parallel: bool,
) {
    if m == 0 || n == 0 {
        return;
    }
    // Every index the GEMM touches lies inside the slices it was handed.
    let last = |rs: usize, cs: usize, rows: usize, cols: usize| (rows.max(1) - 1) * rs + (cols.max(1) - 1) * cs;
    assert!(dst.len() > last(dst_rs, 1, m, n), "gemm: destination too short");
    if k > 0 {
        assert!(lhs.len() > last(lhs_rs, lhs_cs, m, k), "gemm: left operand too short");
        assert!(rhs.len() > last(rhs_rs, rhs_cs, k, n), "gemm: right operand too short");
    }
    let parallelism = if parallel { Parallelism::Rayon(threads()) } else { Parallelism::None };
    // SAFETY: the asserts above keep every access of the (m, n, k) product inside the three
    // slices; `dst` is borrowed mutably, so it aliases neither operand.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_rs as isize,
            accumulate,
            lhs.as_ptr(),
            lhs_cs as isize,
            lhs_rs as isize,
            rhs.as_ptr(),
            rhs_cs as isize,
            rhs_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// W · col(src[b]) (+ bias) for every b: the forward convolution. `w` is `[m, c·kh·kw]`,
/// `src` is `[batch, c, h, w]`; the result is `[batch, m, oh·ow]`.
pub fn forward(w: &[f32], m: usize, src: &[f32], batch: usize, g: &Window, bias: Option<&[f32]>) -> Vec<f32> {
    let (rows, l) = (g.rows(), g.positions());
    let src_len = g.c * g.h * g.w;
    assert_eq!(w.len(), m * rows, "conv forward: weight has the wrong size");
    assert_eq!(src.len(), batch * src_len, "conv forward: input has the wrong size");
    let mut y = vec![0.0f32; batch * m * l];
    if y.is_empty() {
        return y;
    }
    if let Some(bias) = bias {
        assert_eq!(bias.len(), m, "conv forward: bias has the wrong size");
        for yb in y.chunks_mut(m * l) {
            for (row, &v) in yb.chunks_mut(l).zip(bias) {
                row.fill(v);
            }
        }
    }
    let accumulate = bias.is_some();
    let bands = g.bands();
    let items: Vec<(usize, usize, usize)> =
        (0..batch).flat_map(|b| bands.iter().map(move |&(r0, r1)| (b, r0, r1))).collect();
    let inner_parallel = items.len() < threads();
    // Each band owns its columns of y: no two items write the same element.
    let y_ptr = SendPtr(y.as_mut_ptr());
    let y_len = y.len();
    items.into_par_iter().for_each_init(Vec::new, |col, (b, r0, r1)| {
        let lt = (r1 - r0) * g.ow;
        col.resize(rows * lt, 0.0);
        im2col(&src[b * src_len..(b + 1) * src_len], g, r0, r1, &mut col[..rows * lt]);
        let start = b * m * l + r0 * g.ow;
        // SAFETY: item (b, band) writes rows 0..m of batch b at the band's columns only, which
        // no other item touches; the slice ends at y's end, so the GEMM's bounds check holds.
        let dst = unsafe { std::slice::from_raw_parts_mut(y_ptr.get().add(start), y_len - start) };
        gemm_into(m, lt, rows, dst, l, accumulate, w, rows, 1, &col[..rows * lt], lt, 1, inner_parallel);
    });
    y
}

/// A raw pointer that may cross threads: the caller guarantees disjoint writes.
#[derive(Clone, Copy)]
struct SendPtr(*mut f32);
unsafe impl Send for SendPtr {}
unsafe impl Sync for SendPtr {}

impl SendPtr {
    fn get(self) -> *mut f32 {
        self.0
    }
}

/// The weight of the convolution that computes a stride-1 convolution's input gradient as a
/// forward convolution of the output gradient: `w` `[m, c, kh, kw]` → `[c, m, kh, kw]` with the
/// kernel turned by 180°.
pub fn flipped_transpose(w: &[f32], m: usize, c: usize, kh: usize, kw: usize) -> Vec<f32> {
    let k = kh * kw;
    let mut out = vec![0.0f32; w.len()];
    for o in 0..m {
        for i in 0..c {
            let src = &w[(o * c + i) * k..(o * c + i + 1) * k];
            let dst = &mut out[(i * m + o) * k..(i * m + o + 1) * k];
            for (d, s) in dst.iter_mut().zip(src.iter().rev()) {
                *d = *s;
            }
        }
    }
    out
}

/// Σ_b a[b] · col(src[b])ᵀ: `a` is `[batch, m, oh·ow]`, `src` is `[batch, c, h, w]`; the
/// result is `[m, c·kh·kw]` (a conv weight's layout when m = output channels).
pub fn weight_grad(a: &[f32], m: usize, src: &[f32], batch: usize, g: &Window) -> Vec<f32> {
    let (rows, l) = (g.rows(), g.positions());
    let src_len = g.c * g.h * g.w;
    assert_eq!(a.len(), batch * m * l, "weight_grad: output gradient has the wrong size");
    assert_eq!(src.len(), batch * src_len, "weight_grad: source has the wrong size");
    let bands = g.bands();
    let items: Vec<(usize, usize, usize)> =
        (0..batch).flat_map(|b| bands.iter().map(move |&(r0, r1)| (b, r0, r1))).collect();
    if items.is_empty() || m * rows == 0 {
        return vec![0.0; m * rows];
    }
    // Fixed groups of consecutive items, each summed into its own buffer, then added in group
    // order: the summation order depends on the shapes only.
    let budget = (64 << 20) / (4 * m * rows).max(1);
    let parts = items.len().min(MAX_PARTIALS).min(budget.max(1));
    let per = items.len().div_ceil(parts);
    let groups: Vec<&[(usize, usize, usize)]> = items.chunks(per).collect();
    let inner_parallel = groups.len() < threads();
    let partial = |group: &[(usize, usize, usize)]| -> Vec<f32> {
        let mut acc = vec![0.0f32; m * rows];
        let mut col = Vec::new();
        for (n, &(b, r0, r1)) in group.iter().enumerate() {
            let lt = (r1 - r0) * g.ow;
            col.resize(rows * lt, 0.0);
            im2col(&src[b * src_len..(b + 1) * src_len], g, r0, r1, &mut col[..rows * lt]);
            let lhs = &a[b * m * l + r0 * g.ow..];
            gemm_into(m, rows, lt, &mut acc, rows, n > 0, lhs, l, 1, &col, 1, lt, inner_parallel);
        }
        acc
    };
    let mut partials: Vec<Vec<f32>> = groups.into_par_iter().map(partial).collect();
    let mut total = partials.remove(0);
    for p in &partials {
        total.par_chunks_mut(1 << 14).zip(p.par_chunks(1 << 14)).for_each(|(t, p)| {
            for (t, p) in t.iter_mut().zip(p) {
                *t += *p;
            }
        });
    }
    total
}

/// col2im(Wᵀ · dy[b]) for every b: `w` is `[m, c·kh·kw]` (a conv weight), `dy` is
/// `[batch, m, oh·ow]`; the result is `[batch, c, h, w]`.
pub fn input_grad(w: &[f32], m: usize, dy: &[f32], batch: usize, g: &Window) -> Vec<f32> {
    let (rows, l) = (g.rows(), g.positions());
    let src_len = g.c * g.h * g.w;
    assert_eq!(w.len(), m * rows, "input_grad: weight has the wrong size");
    assert_eq!(dy.len(), batch * m * l, "input_grad: output gradient has the wrong size");
    let mut dx = vec![0.0f32; batch * src_len];
    if src_len == 0 {
        return dx;
    }
    let bands = g.bands();
    let mut dcol = Vec::new();
    for (b, dxb) in dx.chunks_mut(src_len).enumerate() {
        for &(r0, r1) in &bands {
            let lt = (r1 - r0) * g.ow;
            dcol.resize(rows * lt, 0.0);
            let rhs = &dy[b * m * l + r0 * g.ow..];
            gemm_into(rows, lt, m, &mut dcol[..rows * lt], lt, false, w, 1, rows, rhs, l, 1, true);
            let dcol = &dcol[..rows * lt];
            dxb.par_chunks_mut(g.h * g.w).enumerate().for_each(|(ci, plane)| {
                col2im_channel(dcol, g, r0, r1, ci, plane);
            });
        }
    }
    dx
}

/// Σ over batch and positions of `dy` (`[batch, m, l]`): the bias gradient, `[m]`.
pub fn bias_grad(dy: &[f32], m: usize, batch: usize) -> Vec<f32> {
    let l = if batch * m == 0 { 0 } else { dy.len() / (batch * m) };
    (0..m)
        .into_par_iter()
        .map(|c| {
            let mut s = 0.0f32;
            for b in 0..batch {
                s += dy[(b * m + c) * l..(b * m + c + 1) * l].iter().sum::<f32>();
            }
            s
        })
        .collect()
}
