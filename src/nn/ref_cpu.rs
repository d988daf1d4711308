//! Plain-Rust f64 references of every nn kernel, for GPU comparisons and finite differences (a
//! whole network's f64 twin is nn::tape::cpu, built on these). Same shapes and names as the
//! shaders (row-major; W [I, O]). Each lives beside its kernels (nn::ops::FAMILY::reference);
//! this module gathers them under one path, with the optimizer's AdamW and two helpers.

use super::AdamWConfig;
pub use super::native::{narrow, narrow_into, to_f64};

pub use super::ops::classify::reference::{cross_entropy, focal_bce, rank_loss};
pub use super::ops::elementwise::reference::{ema, scaled_add};
pub use super::ops::embed::reference::{embed_backward, embed_forward};
pub use super::ops::join::reference::{add, add_backward, columns, concat, split};
pub use super::ops::linear::reference::{linear_backward, linear_forward};
pub use super::ops::loss::reference::regression_loss;
pub use super::ops::meanflow_loss::reference::meanflow_loss;
pub use super::ops::norm::reference::{layernorm_backward, layernorm_forward};
pub use super::ops::pool::reference::{pool_backward, pool_forward};
pub use super::ops::rows::reference::{combine, repeat_rows, repeat_rows_backward};

/// One AdamW update (1-based `step`) in place, with the clipping of adamw.wgsl.
pub fn adamw(p: &mut [f64], m: &mut [f64], v: &mut [f64], g: &[f64], cfg: &AdamWConfig, step: u64, lr: f64) {
    let (b1, b2) = (cfg.beta1 as f64, cfg.beta2 as f64);
    let norm = g.iter().map(|x| x * x).sum::<f64>().sqrt();
    let scale = if cfg.clip > 0.0 { (cfg.clip as f64 / (norm + 1e-6)).min(1.0) } else { 1.0 };
    let (bc1, bc2) = (1.0 - b1.powi(step as i32), 1.0 - b2.powi(step as i32));
    for i in 0..p.len() {
        let gi = g[i] * scale;
        m[i] = b1 * m[i] + (1.0 - b1) * gi;
        v[i] = b2 * v[i] + (1.0 - b2) * gi * gi;
        p[i] = p[i] * (1.0 - lr * cfg.weight_decay as f64) - lr * (m[i] / bc1) / ((v[i] / bc2).sqrt() + cfg.eps as f64);
    }
}

pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
