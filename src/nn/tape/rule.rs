//! What the tape asks of every op and every loss, and all the executors know of them.
//!
//! An op is a struct in its family's file under nn::ops that implements [`TapeOp`]: its inputs,
//! its shape and tangent rule, its forward on the GPU (value and JVP tangent, recorded as
//! kernels) and its backward there (adding into its inputs' gradients), and the same two in f64
//! for the CPU twin, written beside each other (burn-autodiff keeps each op's backward beside its
//! forward for the same reason: the two change together). A loss implements [`TapeLoss`]. The
//! executors (nn::tape::gpu, nn::tape::cpu) walk the recorded nodes and call these; they name
//! no op.

use std::any::Any;
use std::fmt::Debug;

use super::cpu::{CpuBackward, CpuForward, CpuLoss, CpuOut};
use super::gpu::{GpuBackward, GpuForward, GpuLoss, GpuOut};
use super::native::{NativeBackward, NativeForward, NativeOut};
use super::{Tape, Var, Weights};
use crate::nn::{NnError, ParamId, Program, Tensor};

/// One operation of the tape (see the module docs).
pub trait TapeOp: Any + Debug + Send + Sync {
    /// The op's name in messages.
    fn name(&self) -> &'static str;

    /// Inputs that values come from, in order.
    fn inputs(&self) -> Vec<Var>;

    /// Inputs a gradient flows back to.
    fn grad_inputs(&self) -> Vec<Var> {
        self.inputs()
    }

    /// Inputs that must be constants of the step (no tangent).
    fn constants(&self) -> Vec<Var> {
        Vec::new()
    }

    /// Which copy of the parameters the op reads, and which parameters (weights first).
    fn params(&self) -> Option<(Weights, Vec<ParamId>)> {
        None
    }

    /// The input whose gradient buffer this node shares on the GPU (a view of that input).
    fn gradient_view(&self) -> Option<Var> {
        None
    }

    /// The output's (rows, cols, carries a tangent); the tape has checked that every input
    /// exists and that no constant carries a tangent.
    fn infer(&self, tape: &Tape) -> Result<(usize, usize, bool), NnError>;

    /// Records the value (and the tangent, when the node carries one) into `prog`.
    fn gpu_forward(&self, cx: &GpuForward, prog: &mut Program) -> Result<GpuOut, NnError>;

    /// Records the backward of a node that gets a gradient: adds into the gradients of the
    /// inputs that get one (`cx.grad`) and of the parameters.
    fn gpu_backward(&self, cx: &GpuBackward, prog: &mut Program) -> Result<(), NnError>;

    /// The value and tangent in f64.
    fn cpu_forward(&self, cx: &CpuForward) -> Result<CpuOut, NnError>;

    /// The backward in f64 (as [`TapeOp::gpu_backward`]).
    fn cpu_backward(&self, cx: &mut CpuBackward);

    /// The value and tangent in f32 on the native executor, into `out` (every element written).
    fn native_forward(&self, cx: &NativeForward, out: NativeOut) -> Result<(), NnError>;

    /// The backward on the native executor (as [`TapeOp::gpu_backward`]; parameter gradients
    /// only where [`NativeBackward::learns`]).
    fn native_backward(&self, cx: &mut NativeBackward);
}

impl dyn TapeOp {
    /// The live parameters this op reads (weights first), if any.
    pub fn live_params(&self) -> Vec<ParamId> {
        match self.params() {
            Some((Weights::Live, ids)) => ids,
            _ => Vec::new(),
        }
    }

    /// Whether the op reads the EMA copy.
    pub fn reads_ema(&self) -> bool {
        matches!(self.params(), Some((Weights::Ema, _)))
    }

    /// The op as its own type, when it is a `T`.
    pub fn downcast<T: TapeOp>(&self) -> Option<&T> {
        (self as &dyn Any).downcast_ref()
    }
}

/// One loss of the tape: its value is reported, its gradient seeds the backward.
pub trait TapeLoss: Any + Debug + Send + Sync {
    /// The input the loss differentiates.
    fn differentiated(&self) -> Var;

    /// Every input, differentiated first.
    fn inputs(&self) -> Vec<Var>;

    /// Checks the inputs' shapes (each exists).
    fn check(&self, tape: &Tape) -> Result<(), NnError>;

    /// Records the loss kernels: the gradient with respect to the differentiated input into
    /// `cx.dz`, seeded into that input's gradient with [`GpuLoss::seed`], and the item losses
    /// whose sum is the loss (returned).
    fn gpu(&self, cx: &GpuLoss, prog: &mut Program) -> Result<Tensor, NnError>;

    /// (loss, its gradient with respect to the differentiated input) in f64.
    fn cpu(&self, cx: &CpuLoss) -> Result<(f64, Vec<f64>), NnError>;

    /// (loss, its unweighted gradient with respect to the differentiated input) on the native
    /// executor. A loss reads a few values per item, so every loss runs its f64 rule
    /// ([`TapeLoss::cpu`]) on its inputs widened, and rounds the result once: more exact than an
    /// f32 sum and the same for any thread count.
    fn native(&self, tape: &Tape, vals: &[Vec<f32>], tans: &[Vec<f32>]) -> Result<(f32, Vec<f32>), NnError> {
        let (values, tangents) = super::cpu::widen_for(tape, &self.inputs(), vals, tans);
        let (loss, grad) = self.cpu(&CpuLoss::over(tape, &values, &tangents))?;
        Ok((loss as f32, grad.iter().map(|&g| g as f32).collect()))
    }
}
