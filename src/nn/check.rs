//! Whole-network checks of a tape, the same for every network (llm.c's test program, candle's
//! per-device test body): the f64 twin's gradients against central differences of the total
//! loss (stop-gradient values held fixed), its tangents against central differences along the
//! input tangents, the adjoint identity <u, J v> = <J^T u, v>, and the GPU against the twin node
//! by node (values, tangents, gradients, parameter gradients, losses). Each failure names the
//! node or parameter, the index, both values and the difference.

use super::tape::cpu::{CpuTape, Feed, Forward};
use super::tape::exec::Compiled;
use super::tape::gpu::Mode;
use super::tape::{Tape, Var};
use crate::nn::ops::view::{View, ViewKind};
use crate::nn::ref_cpu::{dot, to_f64};
use crate::nn::{Nn, ParamId, ParamLayout, ParamStore};
use crate::util::Rng;

/// Central-difference step in f64: truncation ~h^2 = 1e-12, rounding ~1e-16 / h = 1e-10.
pub const FD_STEP: f64 = 1e-6;
/// Agreement of a derivative with its central difference, relative to max(1, |derivative|).
pub const FD_TOL: f64 = 1e-6;
/// The adjoint identity in f64: only rounding separates the two sides.
pub const ADJOINT_TOL: f64 = 1e-9;
/// GPU (f32) against the f64 twin, relative to the largest magnitude of the tensor compared:
/// sums of a few hundred f32 products lose ~1e-5; chains of a dozen ops compound it.
pub const GPU_TOL: f64 = 2e-4;
/// The native executor (f32) against the f64 twin: the same f32 rounding as the GPU's, so the
/// same bound.
pub const NATIVE_TOL: f64 = GPU_TOL;

/// What to check a tape with.
pub struct Check<'a> {
    pub tape: &'a Tape,
    /// The flat parameters (f32 values widened, so GPU and twin see the same numbers).
    pub params: Vec<f64>,
    /// The EMA copy (the parameters again when the tape reads none).
    pub ema: Vec<f64>,
    pub feed: Feed,
    pub trainable: &'a dyn Fn(ParamId) -> bool,
}

fn worst(got: &[f64], want: &[f64]) -> (f64, usize) {
    let scale = want.iter().fold(0.0f64, |m, v| m.max(v.abs())).max(1e-30);
    let mut w = (0.0, 0);
    for (i, (g, v)) in got.iter().zip(want).enumerate() {
        let d = (g - v).abs() / scale;
        if d > w.0 || d.is_nan() {
            w = (if d.is_nan() { f64::INFINITY } else { d }, i);
        }
    }
    w
}

impl<'a> Check<'a> {
    fn cpu(&self) -> CpuTape<'a> {
        CpuTape::new(self.tape)
    }

    fn run(&self, params: &[f64], feed: &Feed, frozen: Option<&Forward>) -> Result<Forward, String> {
        self.cpu().forward(params, &self.ema, feed, frozen).map_err(|e| e.to_string())
    }

    /// Parameter gradients (at most `max_params` of them, spread over every tensor) and the
    /// gradients of inputs declared with one, against central differences of the total loss.
    /// Returns the number of derivatives compared.
    pub fn gradients(&self, max_params: usize, rng: &mut Rng) -> Result<usize, String> {
        let base = self.run(&self.params, &self.feed, None)?;
        let g = self.cpu().backward(&self.params, &self.ema, &base, self.trainable);
        let total = |p: &[f64], feed: &Feed| -> Result<f64, String> {
            Ok(self.run(p, feed, Some(&base))?.total_loss(self.tape))
        };
        let check = |what: String, analytic: f64, plus: f64, minus: f64| -> Result<(), String> {
            let fd = (plus - minus) / (2.0 * FD_STEP);
            if (analytic - fd).abs() <= FD_TOL * fd.abs().max(1.0) {
                Ok(())
            } else {
                Err(format!("{what}: analytic {analytic:e}, central difference {fd:e}"))
            }
        };
        let mut count = 0;
        let mut indices: Vec<usize> = (0..self.params.len()).filter(|&i| self.param_used(i)).collect();
        if indices.len() > max_params {
            for k in 0..max_params {
                let j = k + rng.below(indices.len() - k);
                indices.swap(k, j);
            }
            indices.truncate(max_params);
        }
        for i in indices {
            let (mut a, mut b) = (self.params.clone(), self.params.clone());
            a[i] += FD_STEP;
            b[i] -= FD_STEP;
            check(
                format!("parameter {}", self.param_name(i)),
                g.params[i],
                total(&a, &self.feed)?,
                total(&b, &self.feed)?,
            )?;
            count += 1;
        }
        for (v, node) in self.tape.nodes().iter().enumerate() {
            if !node.input().is_some_and(|i| i.grad) || g.nodes[v].is_empty() {
                continue;
            }
            let x = self.feed.value(Var(v)).ok_or("an input without a value")?.to_vec();
            for k in 0..x.len() {
                let (mut fa, mut fb) = (self.feed.clone(), self.feed.clone());
                let (mut xa, mut xb) = (x.clone(), x.clone());
                xa[k] += FD_STEP;
                xb[k] -= FD_STEP;
                fa.set(Var(v), xa);
                fb.set(Var(v), xb);
                check(
                    format!("input '{}'[{k}]", node.label),
                    g.nodes[v][k],
                    total(&self.params, &fa)?,
                    total(&self.params, &fb)?,
                )?;
                count += 1;
            }
        }
        Ok(count)
    }

    /// Whether parameter element `i` belongs to a trainable tensor the tape reads.
    fn param_used(&self, i: usize) -> bool {
        self.tape
            .nodes()
            .iter()
            .flat_map(|n| n.op.live_params())
            .any(|id| (id.offset..id.offset + id.len).contains(&i) && (self.trainable)(id))
    }

    fn param_name(&self, i: usize) -> String {
        format!("element {i}")
    }

    /// Every node's tangent against central differences of its value along the input tangents
    /// (the tape's tangents must all come from inputs: no `with_tangent`). Returns the number of
    /// nodes compared.
    pub fn tangents(&self) -> Result<usize, String> {
        let seeded = |v: &View| matches!(v.kind, ViewKind::WithTangent { .. });
        if self.tape.nodes().iter().any(|n| n.op.downcast::<View>().is_some_and(seeded)) {
            return Err("tangents(): the tape seeds tangents with with_tangent; check them against its own path".into());
        }
        let base = self.run(&self.params, &self.feed, None)?;
        let shifted = |e: f64| -> Result<Forward, String> {
            let mut f = self.feed.clone();
            for (v, t) in self.feed.tangents() {
                let x = self.feed.value(*v).ok_or("a tangent without a value")?;
                f.set(*v, x.iter().zip(t).map(|(a, b)| a + e * b).collect());
            }
            self.run(&self.params, &f, None)
        };
        let (p, m) = (shifted(FD_STEP)?, shifted(-FD_STEP)?);
        let mut count = 0;
        for (i, node) in self.tape.nodes().iter().enumerate() {
            // Inputs' tangents are fed, not computed (a tangent_of node carries none).
            if !node.tangent || node.input().is_some() {
                continue;
            }
            let fd: Vec<f64> = p.values[i].iter().zip(&m.values[i]).map(|(a, b)| (a - b) / (2.0 * FD_STEP)).collect();
            for (k, (t, f)) in base.tangents[i].iter().zip(&fd).enumerate() {
                if (t - f).abs() > FD_TOL * f.abs().max(1.0) {
                    return Err(format!(
                        "tangent of node {i} '{}'[{k}]: {t:e} vs central difference {f:e}",
                        node.label
                    ));
                }
            }
            count += 1;
        }
        Ok(count)
    }

    /// <u, J v> = <J^T u, v> for the map from the tangent-carrying inputs to `output`, with v the
    /// fed tangents and u random. Returns the two sides.
    pub fn adjoint(&self, output: Var, rng: &mut Rng) -> Result<(f64, f64), String> {
        let base = self.run(&self.params, &self.feed, None)?;
        let u: Vec<f64> = (0..self.tape.node(output).len()).map(|_| rng.normal()).collect();
        let lhs = dot(&u, &base.tangents[output.0]);
        let g = self.cpu().vjp(&self.params, &self.ema, &base, &|_| false, &[(output, u)]);
        let rhs: f64 = self.feed.tangents().iter().map(|(v, t)| dot(&g.nodes[v.0], t)).sum();
        if (lhs - rhs).abs() > ADJOINT_TOL * lhs.abs().max(rhs.abs()).max(1.0) {
            return Err(format!(
                "adjoint identity at '{}': <u, Jv> {lhs:e} vs <J^T u, v> {rhs:e}",
                self.tape.node(output).label
            ));
        }
        Ok((lhs, rhs))
    }

    /// Compiles the tape for training on the GPU, runs one step (no optimizer) and compares
    /// every node's value, tangent and gradient, the parameter gradients and the losses with the
    /// twin. `layout` gives the f32 parameters (their widened values must be `self.params`).
    /// Returns the largest relative difference seen.
    pub fn gpu(&self, nn: &Nn, layout: &ParamLayout, ema: Option<&[f32]>) -> Result<f64, String> {
        let store = ParamStore::upload(&nn.ctx, layout).map_err(|e| e.to_string())?;
        self.against_twin(nn, store, ema, GPU_TOL, "GPU")
    }

    /// The same comparison on the native executor (its store in host memory; `nn` only carries
    /// the context).
    pub fn native(&self, nn: &Nn, layout: &ParamLayout, ema: Option<&[f32]>) -> Result<f64, String> {
        self.against_twin(nn, ParamStore::host(layout), ema, NATIVE_TOL, "native")
    }

    fn against_twin(
        &self,
        nn: &Nn,
        mut store: ParamStore,
        ema: Option<&[f32]>,
        tol: f64,
        name: &str,
    ) -> Result<f64, String> {
        let e = |e: crate::nn::NnError| e.to_string();
        if let Some(ema) = ema {
            store.enable_ema(&nn.ctx);
            store.ema.as_ref().expect("enabled").write(&nn.ctx, ema).map_err(e)?;
        }
        let g = Compiled::compile(nn, self.tape, &store, Mode::Train, self.trainable, 1).map_err(e)?;
        for (v, d) in self.feed.values() {
            g.write(nn, *v, &d.iter().map(|&x| x as f32).collect::<Vec<_>>()).map_err(e)?;
        }
        for (v, d) in self.feed.tangents() {
            g.write_tangent(nn, *v, &d.iter().map(|&x| x as f32).collect::<Vec<_>>()).map_err(e)?;
        }
        g.submit(nn, 0);
        let base = self.run(&self.params, &self.feed, None)?;
        let grads = self.cpu().backward(&self.params, &self.ema, &base, self.trainable);
        let mut worst_all = 0.0f64;
        let mut cmp = |what: String, got: Vec<f32>, want: &[f64]| -> Result<(), String> {
            let got = to_f64(&got);
            if got.len() != want.len() {
                return Err(format!("{what}: {} values on the {name} executor, {} in the twin", got.len(), want.len()));
            }
            let (d, at) = worst(&got, want);
            worst_all = worst_all.max(d);
            if d > tol {
                return Err(format!(
                    "{what}[{at}]: {name} {} vs twin {} (relative {d:e} > {tol:e})",
                    got[at], want[at]
                ));
            }
            Ok(())
        };
        let needs = self.tape.gradient_flags(self.trainable);
        for (i, node) in self.tape.nodes().iter().enumerate() {
            let name = format!("node {i} '{}'", node.label);
            cmp(format!("{name} value"), g.read(nn, Var(i)).map_err(e)?, &base.values[i])?;
            if let Some(t) = g.read_tangent(nn, Var(i)).map_err(e)? {
                cmp(format!("{name} tangent"), t, &base.tangents[i])?;
            }
            if needs[i] {
                let got = g.read_grad(nn, Var(i)).map_err(e)?.ok_or("a gradient the executor lacks")?;
                cmp(format!("{name} gradient"), got, &grads.nodes[i])?;
            }
        }
        cmp("parameter gradients".into(), store.grads.read(&nn.ctx).map_err(e)?, &grads.params)?;
        let losses = g.read_losses(nn, 0..1).map_err(e)?;
        cmp("losses".into(), losses[0].1.clone(), &base.losses)?;
        Ok(worst_all)
    }
}

/// The flat parameters of `layout` widened to f64.
pub fn params_of(layout: &ParamLayout) -> Vec<f64> {
    to_f64(&layout.values)
}
