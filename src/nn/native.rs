//! The native executor's compute: f32 matrix products on matrixmultiply's SIMD kernels and
//! row-parallel loops on rayon's pool, every one split over a fixed partition (row blocks and
//! K chunks sized by constants, never by the thread count) and reduced in a fixed order, so a
//! result has the same bytes for any number of threads and on every rerun. The ops' native rules
//! (nn::ops, `native_forward`/`native_backward`) are written on these.
//!
//! Shape letters as in nn: a product is C [M, N] (+)= A [M, K] B [K, N], all row-major; `ta`
//! and `tb` read A or B transposed from their row-major [K, M] / [N, K] storage.

use rayon::prelude::*;

/// The least output rows (or columns) per task of a product: each task is one single-threaded
/// SIMD product that packs its own copy of the other operand, so a task must be large.
const MIN_BLOCK: usize = 64;
/// The most tasks a product is split into (fixed: a partition never depends on the threads).
const MAX_TASKS: usize = 32;
/// Rows of K per partial product of a tall-K product (a weight gradient over many rows).
const K_CHUNK: usize = 2048;
/// Elements per task of a row-parallel loop (smaller loops run on the calling thread).
const ELEMS_PER_TASK: usize = 1 << 14;

/// One operand of a product: row-major data and whether it is read transposed.
#[derive(Clone, Copy)]
pub struct Operand<'a> {
    pub data: &'a [f32],
    pub trans: bool,
}

impl<'a> Operand<'a> {
    pub fn plain(data: &'a [f32]) -> Self {
        Self { data, trans: false }
    }

    pub fn transposed(data: &'a [f32]) -> Self {
        Self { data, trans: true }
    }

    /// (row stride, column stride) of the logical [rows, cols] matrix.
    fn strides(&self, rows: usize, cols: usize) -> (isize, isize) {
        if self.trans { (1, rows as isize) } else { (cols as isize, 1) }
    }
}

/// One single-threaded C[m0.., n0..] block: c points at the block's first element of the full C
/// (row stride `ldc`).
///
/// # Safety
/// The block lies inside C, A and B (the callers compute it from the full shapes).
#[allow(clippy::too_many_arguments)]
unsafe fn block(
    c: *mut f32,
    ldc: usize,
    a: Operand,
    b: Operand,
    (m, n, k): (usize, usize, usize),
    (m0, mb): (usize, usize),
    (n0, nb): (usize, usize),
    (k0, kb): (usize, usize),
    beta: f32,
) {
    let (ars, acs) = a.strides(m, k);
    let (brs, bcs) = b.strides(k, n);
    unsafe {
        let ap = a.data.as_ptr().offset(m0 as isize * ars + k0 as isize * acs);
        let bp = b.data.as_ptr().offset(k0 as isize * brs + n0 as isize * bcs);
        let cp = c.add(m0 * ldc + n0);
        matrixmultiply::sgemm(mb, kb, nb, 1.0, ap, ars, acs, bp, brs, bcs, beta, cp, ldc as isize, 1);
    }
}

/// A raw output pointer shared by tasks that write disjoint blocks.
#[derive(Clone, Copy)]
struct Out(*mut f32);
unsafe impl Send for Out {}
unsafe impl Sync for Out {}

/// C [m, n] = A B, or += with `accumulate`. The tasks are fixed blocks of C (rows, or columns
/// when there are few rows); K is split into fixed chunks summed in order when it is tall and C
/// is small (a weight gradient over many rows), so every element has one order of summation.
pub fn matmul(c: &mut [f32], a: Operand, b: Operand, m: usize, n: usize, k: usize, accumulate: bool) {
    assert_eq!(c.len(), m * n, "product output");
    assert!(a.data.len() >= m * k && b.data.len() >= k * n, "product operands");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            c.fill(0.0);
        }
        return;
    }
    let beta = if accumulate { 1.0 } else { 0.0 };
    if k > 2 * K_CHUNK && m * n <= 256 * 256 {
        return matmul_tall_k(c, a, b, m, n, k, accumulate);
    }
    let out = Out(c.as_mut_ptr());
    // Blocks of at least MIN_BLOCK and at most MAX_TASKS of them, a multiple of 16 wide.
    let size = |len: usize| len.div_ceil(MAX_TASKS).next_multiple_of(16).max(MIN_BLOCK);
    let tasks: Vec<((usize, usize), (usize, usize))> = if m >= 2 * MIN_BLOCK || n < 2 * MIN_BLOCK {
        let b = size(m);
        (0..m).step_by(b).map(|m0| ((m0, b.min(m - m0)), (0, n))).collect()
    } else {
        let b = size(n);
        (0..n).step_by(b).map(|n0| ((0, m), (n0, b.min(n - n0)))).collect()
    };
    let run = |&(mr, nr): &((usize, usize), (usize, usize))| {
        let o = out;
        // Safety: the blocks tile C without overlap; A and B are read-only.
        unsafe { block(o.0, n, a, b, (m, n, k), mr, nr, (0, k), beta) }
    };
    if m * n * k < 1 << 18 {
        tasks.iter().for_each(run);
    } else {
        tasks.par_iter().for_each(run);
    }
}

/// C (+)= A B with K split into chunks of K_CHUNK: each chunk's partial product in parallel,
/// then the partials added to C in chunk order.
fn matmul_tall_k(c: &mut [f32], a: Operand, b: Operand, m: usize, n: usize, k: usize, accumulate: bool) {
    let chunks: Vec<(usize, usize)> = (0..k).step_by(K_CHUNK).map(|k0| (k0, K_CHUNK.min(k - k0))).collect();
    let partials: Vec<Vec<f32>> = chunks
        .par_iter()
        .map(|&kr| {
            let mut p = vec![0.0f32; m * n];
            // Safety: p is the whole [m, n] block; the chunk lies inside A and B.
            unsafe { block(p.as_mut_ptr(), n, a, b, (m, n, k), (0, m), (0, n), kr, 0.0) };
            p
        })
        .collect();
    if !accumulate {
        c.fill(0.0);
    }
    for p in &partials {
        for (x, y) in c.iter_mut().zip(p) {
            *x += y;
        }
    }
}

/// Runs `f(row, out_row)` over the rows of `out` ([rows, cols]), in parallel over fixed blocks of
/// rows when the work is large enough. Each row is written by exactly one call.
pub fn par_rows(out: &mut [f32], cols: usize, f: impl Fn(usize, &mut [f32]) + Sync + Send) {
    if cols == 0 || out.is_empty() {
        return;
    }
    let rows_per = (ELEMS_PER_TASK / cols).max(1);
    if out.len() <= ELEMS_PER_TASK {
        out.chunks_mut(cols).enumerate().for_each(|(r, row)| f(r, row));
        return;
    }
    out.par_chunks_mut(rows_per * cols).enumerate().for_each(|(b, blk)| {
        for (i, row) in blk.chunks_mut(cols).enumerate() {
            f(b * rows_per + i, row);
        }
    });
}

/// `par_rows` over two outputs of the same shape at once (a value and its tangent).
pub fn par_rows2(
    out: &mut [f32],
    out2: &mut [f32],
    cols: usize,
    f: impl Fn(usize, &mut [f32], &mut [f32]) + Sync + Send,
) {
    if cols == 0 || out.is_empty() {
        return;
    }
    assert_eq!(out.len(), out2.len(), "paired row outputs");
    let rows_per = (ELEMS_PER_TASK / cols).max(1);
    let step = rows_per * cols;
    let run = |(b, (x, y)): (usize, (&mut [f32], &mut [f32]))| {
        for (i, (rx, ry)) in x.chunks_mut(cols).zip(y.chunks_mut(cols)).enumerate() {
            f(b * rows_per + i, rx, ry);
        }
    };
    if out.len() <= ELEMS_PER_TASK {
        out.chunks_mut(step).zip(out2.chunks_mut(step)).enumerate().for_each(run);
    } else {
        out.par_chunks_mut(step).zip(out2.par_chunks_mut(step)).enumerate().for_each(run);
    }
}

/// dst (+)= src elementwise (`accumulate`), in parallel over fixed blocks.
pub fn add_into(dst: &mut [f32], src: &[f32]) {
    assert_eq!(dst.len(), src.len(), "add_into lengths");
    if dst.len() <= ELEMS_PER_TASK {
        dst.iter_mut().zip(src).for_each(|(d, s)| *d += s);
    } else {
        dst.par_chunks_mut(ELEMS_PER_TASK)
            .zip(src.par_chunks(ELEMS_PER_TASK))
            .for_each(|(d, s)| d.iter_mut().zip(s).for_each(|(d, s)| *d += s));
    }
}

/// Column sums of x [rows, cols] added into `out` [cols]: fixed blocks of rows summed in
/// parallel, then the block sums added in block order.
pub fn add_column_sums(out: &mut [f32], x: &[f32], cols: usize) {
    if cols == 0 || x.is_empty() {
        return;
    }
    let rows_per = (ELEMS_PER_TASK / cols).max(1);
    let sums = |blk: &[f32]| {
        let mut s = vec![0.0f32; cols];
        for row in blk.chunks(cols) {
            s.iter_mut().zip(row).for_each(|(a, b)| *a += b);
        }
        s
    };
    let partials: Vec<Vec<f32>> =
        if x.len() <= ELEMS_PER_TASK { vec![sums(x)] } else { x.par_chunks(rows_per * cols).map(sums).collect() };
    for p in &partials {
        out.iter_mut().zip(p).for_each(|(a, b)| *a += b);
    }
}

/// sum of squares in f64 over fixed blocks (the global gradient norm), in block order.
pub fn sum_squares(x: &[f32]) -> f64 {
    let part = |c: &[f32]| c.iter().map(|&v| (v as f64) * (v as f64)).sum::<f64>();
    let partials: Vec<f64> = x.par_chunks(ELEMS_PER_TASK).map(part).collect();
    partials.iter().sum()
}

/// f(i, &mut x[i]) over every element, in parallel over fixed blocks.
pub fn par_each(x: &mut [f32], f: impl Fn(usize, &mut f32) + Sync + Send) {
    if x.len() <= ELEMS_PER_TASK {
        x.iter_mut().enumerate().for_each(|(i, v)| f(i, v));
    } else {
        x.par_chunks_mut(ELEMS_PER_TASK).enumerate().for_each(|(b, c)| {
            c.iter_mut().enumerate().for_each(|(i, v)| f(b * ELEMS_PER_TASK + i, v));
        });
    }
}

/// f32 values widened to f64.
pub fn to_f64(v: &[f32]) -> Vec<f64> {
    v.iter().map(|&x| x as f64).collect()
}

/// f64 values rounded to f32 once.
pub fn narrow(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

/// f64 values rounded to f32 into `dst` (the same length).
pub fn narrow_into(dst: &mut [f32], v: &[f64]) {
    assert_eq!(dst.len(), v.len(), "narrow_into lengths");
    dst.iter_mut().zip(v).for_each(|(d, &x)| *d = x as f32);
}
