//! Views: nodes that share their source's storage on the GPU (value, tangent and gradient
//! buffers) and change only a shape or what carries gradients and tangents. No kernels. One
//! rule serves the five, which differ only in these choices:
//!
//! | view | value | tangent | gradient to x |
//! |---|---|---|---|
//! | `reshape` | x's, another shape | x's | yes (shared buffer) |
//! | `detach` | x's (frozen in the twin) | x's | no |
//! | `no_tangent` | x's | none | yes (shared buffer) |
//! | `tangent_of` | x's tangent (frozen in the twin) | none | no |
//! | `with_tangent` | x's | t's value | yes (shared buffer) |

use crate::nn::tape::cpu::{CpuBackward, CpuForward, CpuOut};
use crate::nn::tape::gpu::{GpuBackward, GpuForward, GpuOut};
use crate::nn::tape::native::{NativeBackward, NativeForward, NativeOut};
use crate::nn::tape::{Tape, TapeOp, Var, fmt_shape, shape_err};
use crate::nn::{NnError, Program};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ViewKind {
    /// The same values as another shape (row-major), sharing storage.
    Reshape { rows: usize, cols: usize },
    /// x with no gradient flowing back.
    Detach,
    /// x with a zero tangent.
    NoTangent,
    /// The tangent of x as a value (no gradient, no tangent).
    TangentOf,
    /// x's value (gradient flows to x) with t's value as its tangent.
    WithTangent { t: Var },
}

#[derive(Clone, Debug)]
pub struct View {
    pub x: Var,
    pub kind: ViewKind,
}

impl Tape {
    /// x viewed as [rows, cols] (row-major, same element count).
    pub fn reshape(&mut self, x: Var, rows: usize, cols: usize) -> Var {
        self.record(View { x, kind: ViewKind::Reshape { rows, cols } }, "reshape")
    }

    /// Stop-gradient: the same value, no gradient back to x.
    pub fn detach(&mut self, x: Var) -> Var {
        self.record(View { x, kind: ViewKind::Detach }, "detach")
    }

    /// The same value with a zero tangent.
    pub fn no_tangent(&mut self, x: Var) -> Var {
        self.record(View { x, kind: ViewKind::NoTangent }, "no_tangent")
    }

    /// x's tangent as a value (constant: no gradient, no tangent).
    pub fn tangent_of(&mut self, x: Var) -> Var {
        self.record(View { x, kind: ViewKind::TangentOf }, "tangent_of")
    }

    /// x with the value of t as its tangent.
    pub fn with_tangent(&mut self, x: Var, t: Var) -> Var {
        self.record(View { x, kind: ViewKind::WithTangent { t } }, "with_tangent")
    }
}

impl View {
    /// Whether x gets this node's gradient.
    fn passes_gradient(&self) -> bool {
        !matches!(self.kind, ViewKind::Detach | ViewKind::TangentOf)
    }
}

impl TapeOp for View {
    fn name(&self) -> &'static str {
        match self.kind {
            ViewKind::Reshape { .. } => "reshape",
            ViewKind::Detach => "detach",
            ViewKind::NoTangent => "no_tangent",
            ViewKind::TangentOf => "tangent_of",
            ViewKind::WithTangent { .. } => "with_tangent",
        }
    }

    fn inputs(&self) -> Vec<Var> {
        match self.kind {
            ViewKind::WithTangent { t } => vec![self.x, t],
            _ => vec![self.x],
        }
    }

    fn grad_inputs(&self) -> Vec<Var> {
        if self.passes_gradient() { vec![self.x] } else { Vec::new() }
    }

    fn gradient_view(&self) -> Option<Var> {
        self.passes_gradient().then_some(self.x)
    }

    fn infer(&self, tape: &Tape) -> Result<(usize, usize, bool), NnError> {
        let x = tape.node(self.x);
        Ok(match self.kind {
            ViewKind::Reshape { rows, cols } => {
                if rows * cols != x.len() {
                    return Err(shape_err("reshape".into(), format!("{} elements", x.len()), fmt_shape((rows, cols))));
                }
                (rows, cols, x.tangent)
            }
            ViewKind::Detach => (x.rows, x.cols, x.tangent),
            ViewKind::NoTangent => (x.rows, x.cols, false),
            ViewKind::TangentOf => {
                if !x.tangent {
                    return Err(shape_err(format!("tangent_of '{}'", x.label), "a tangent".into(), "none".into()));
                }
                (x.rows, x.cols, false)
            }
            ViewKind::WithTangent { t } => {
                tape.same_shape("with_tangent value and tangent", self.x, t)?;
                (x.rows, x.cols, true)
            }
        })
    }

    fn gpu_forward(&self, cx: &GpuForward, _: &mut Program) -> Result<GpuOut, NnError> {
        let (r, c) = (cx.node.rows, cx.node.cols);
        let (x, tx) = (cx.value(self.x).view(r, c), cx.tangent(self.x).map(|t| t.view(r, c)));
        Ok(match self.kind {
            ViewKind::Reshape { .. } | ViewKind::Detach => GpuOut::new(x, tx),
            ViewKind::NoTangent => GpuOut::new(x, None),
            ViewKind::TangentOf => GpuOut::new(tx.expect("tangent_of checks its input"), None),
            ViewKind::WithTangent { t } => GpuOut::new(x, Some(cx.value(t).view(r, c))),
        })
    }

    fn gpu_backward(&self, _: &GpuBackward, _: &mut Program) -> Result<(), NnError> {
        // Views share their source's gradient buffer: its consumers' backwards add into it.
        Ok(())
    }

    fn cpu_forward(&self, cx: &CpuForward) -> Result<CpuOut, NnError> {
        let x = || cx.value(self.x).to_vec();
        let held = |v: Vec<f64>| cx.frozen().map_or(v, <[f64]>::to_vec);
        Ok(match self.kind {
            ViewKind::Reshape { .. } | ViewKind::NoTangent => CpuOut::new(x(), cx.passed_tangent(self.x)),
            ViewKind::Detach => CpuOut::new(held(x()), cx.passed_tangent(self.x)),
            ViewKind::TangentOf => CpuOut::new(held(cx.tangent(self.x).unwrap_or_default().to_vec()), Vec::new()),
            ViewKind::WithTangent { t } => CpuOut::new(x(), cx.value(t).to_vec()),
        })
    }

    fn cpu_backward(&self, cx: &mut CpuBackward) {
        if self.passes_gradient() {
            let dy = cx.dy;
            cx.add_grad(self.x, dy);
        }
    }

    // The native executor copies where the GPU shares a buffer (a copy costs far less than the
    // products around it), so a view's gradient is added back into its source's.
    fn native_forward(&self, cx: &NativeForward, out: NativeOut) -> Result<(), NnError> {
        let (x, tx) = (cx.value(self.x), cx.tangent(self.x));
        match self.kind {
            ViewKind::Reshape { .. } | ViewKind::Detach | ViewKind::NoTangent => out.value.copy_from_slice(x),
            ViewKind::TangentOf => out.value.copy_from_slice(tx.expect("tangent_of checks its input")),
            ViewKind::WithTangent { .. } => out.value.copy_from_slice(x),
        }
        if let Some(t) = out.tangent {
            match self.kind {
                ViewKind::WithTangent { t: tv } => t.copy_from_slice(cx.value(tv)),
                _ => t.copy_from_slice(tx.expect("a view carries a tangent only when its source does")),
            }
        }
        Ok(())
    }

    fn native_backward(&self, cx: &mut NativeBackward) {
        if self.passes_gradient() {
            let dy = cx.dy;
            cx.add_grad(self.x, dy);
        }
    }
}
