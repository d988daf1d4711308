//! Shared helpers of the nn kernel tests: inputs, central differences in f64, comparisons.
#![allow(dead_code)]

use feasibleflow::gpu::{AdapterRequest, GpuContext};
use feasibleflow::nn::ref_cpu::to_f64;
use feasibleflow::nn::{Nn, Tensor};
use feasibleflow::util::Rng;

/// Central-difference step in f64: truncation error ~1e-12, rounding ~1e-16 / 1e-6.
pub const FD_STEP: f64 = 1e-6;
/// FD agreement in f64, relative to max(1, |derivative|).
pub const FD_TOL: f64 = 1e-6;

pub fn randn(rng: &mut Rng, n: usize) -> Vec<f64> {
    (0..n).map(|_| rng.normal()).collect()
}

pub fn f32v(v: &[f64]) -> Vec<f32> {
    v.iter().map(|&x| x as f32).collect()
}

pub fn nn() -> Nn {
    Nn::new(GpuContext::new(&AdapterRequest::default()).expect("a GPU or software adapter"))
}

pub fn read(nn: &Nn, t: &Tensor) -> Vec<f64> {
    to_f64(&t.read(&nn.ctx).unwrap())
}

/// Every |got - want| within `tol` of the largest |want| (at least 1); names the worst index.
pub fn close(what: &str, got: &[f64], want: &[f64], tol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    let scale = want.iter().fold(1.0f64, |m, v| m.max(v.abs()));
    let (mut worst, mut at) = (0.0, 0);
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let d = (g - w).abs() / scale;
        if d > worst {
            (worst, at) = (d, i);
        }
    }
    assert!(worst <= tol, "{what}: index {at}: got {} want {} (relative diff {worst:e} > {tol:e})", got[at], want[at]);
}

pub fn relative(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(1e-12)
}

/// Checks `grad` against central differences of the scalar `f` at `x`.
pub fn fd_grad(what: &str, x: &[f64], grad: &[f64], f: impl Fn(&[f64]) -> f64) {
    assert_eq!(x.len(), grad.len(), "{what}: lengths");
    for k in 0..x.len() {
        let (mut a, mut b) = (x.to_vec(), x.to_vec());
        a[k] += FD_STEP;
        b[k] -= FD_STEP;
        let fd = (f(&a) - f(&b)) / (2.0 * FD_STEP);
        assert!((grad[k] - fd).abs() <= FD_TOL * fd.abs().max(1.0), "{what}[{k}]: {} vs {fd}", grad[k]);
    }
}

/// Checks a tangent against d/de f(x + e v).
pub fn fd_tangent(what: &str, x: &[f64], v: &[f64], t: &[f64], f: impl Fn(&[f64]) -> Vec<f64>) {
    let at = |e: f64| f(&x.iter().zip(v).map(|(a, b)| a + e * b).collect::<Vec<_>>());
    let (p, m) = (at(FD_STEP), at(-FD_STEP));
    let fd: Vec<f64> = p.iter().zip(&m).map(|(a, b)| (a - b) / (2.0 * FD_STEP)).collect();
    close(what, t, &fd, FD_TOL);
}
