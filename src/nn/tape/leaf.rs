//! The tape's leaves: inputs the host writes, constant zeros, and parameter tensors read as
//! values. No kernels of their own: a parameter read is a column copy (nn::ops::join).

use crate::nn::shared::record_columns;
use crate::nn::tape::cpu::{CpuBackward, CpuForward, CpuOut, slice};
use crate::nn::tape::gpu::{GpuBackward, GpuForward, GpuOut};
use crate::nn::tape::native::{NativeBackward, NativeForward, NativeOut};
use crate::nn::tape::{Tape, TapeOp, Var, Weights, shape_err};
use crate::nn::{NnError, ParamId, Program};

pub use super::Input;

/// A constant zero matrix (padding columns up to a kernel-friendly width).
#[derive(Clone, Debug)]
pub struct Zeros;

/// A parameter tensor read as a [1, len] value (a free parameter vector such as the exploration
/// scale); its gradient goes to the parameter like a layer's weights.
#[derive(Clone, Debug)]
pub struct Param {
    pub id: ParamId,
    pub weights: Weights,
}

impl Tape {
    /// A [rows, cols] input written by the host; `tangent` gives it a host-written tangent.
    pub fn input(&mut self, label: &str, rows: usize, cols: usize, tangent: bool) -> Var {
        self.push(Input { grad: false }, rows, cols, tangent, label)
    }

    /// An input whose gradient is computed (for tests and input-sensitivity work).
    pub fn input_with_grad(&mut self, label: &str, rows: usize, cols: usize, tangent: bool) -> Var {
        self.push(Input { grad: true }, rows, cols, tangent, label)
    }

    /// A constant [rows, cols] of zeros.
    pub fn zeros(&mut self, rows: usize, cols: usize) -> Var {
        self.push(Zeros, rows, cols, false, "zeros")
    }

    /// The parameter tensor `id` as a [1, len] value (reshape it for another shape). Live reads
    /// get a gradient when `id`'s group is trainable; EMA reads never do.
    pub fn param(&mut self, id: ParamId, weights: Weights, label: &str) -> Var {
        self.record(Param { id, weights }, label)
    }
}

fn missing(what: &str, label: &str) -> NnError {
    NnError::Shape { what: format!("{what} of input '{label}'"), expected: "a fed value".into(), got: "none".into() }
}

fn fed<'a>(data: Option<&'a [f64]>, what: &str, label: &str, want: usize) -> Result<&'a [f64], NnError> {
    let data = data.ok_or_else(|| missing(what, label))?;
    if data.len() != want {
        return Err(NnError::Shape {
            what: format!("input '{label}'"),
            expected: format!("{want} values"),
            got: data.len().to_string(),
        });
    }
    Ok(data)
}

impl TapeOp for Input {
    fn name(&self) -> &'static str {
        "input"
    }

    fn inputs(&self) -> Vec<Var> {
        Vec::new()
    }

    fn infer(&self, _: &Tape) -> Result<(usize, usize, bool), NnError> {
        unreachable!("inputs are pushed with their shape")
    }

    fn gpu_forward(&self, cx: &GpuForward, _: &mut Program) -> Result<GpuOut, NnError> {
        Ok(GpuOut::new(cx.fresh("input"), cx.own_tangent()))
    }

    fn gpu_backward(&self, _: &GpuBackward, _: &mut Program) -> Result<(), NnError> {
        Ok(())
    }

    fn cpu_forward(&self, cx: &CpuForward) -> Result<CpuOut, NnError> {
        let (node, feed) = (cx.node, cx.feed());
        let value = fed(feed.value(cx.var), "value", &node.label, node.len())?.to_vec();
        let tangent = if node.tangent {
            fed(feed.tangent(cx.var), "tangent", &node.label, node.len())?.to_vec()
        } else {
            Vec::new()
        };
        Ok(CpuOut::new(value, tangent))
    }

    fn cpu_backward(&self, _: &mut CpuBackward) {}

    fn native_forward(&self, _: &NativeForward, _: NativeOut) -> Result<(), NnError> {
        unreachable!("the native executor keeps what the host wrote into an input")
    }

    fn native_backward(&self, _: &mut NativeBackward) {}
}

impl TapeOp for Zeros {
    fn name(&self) -> &'static str {
        "zeros"
    }

    fn inputs(&self) -> Vec<Var> {
        Vec::new()
    }

    fn infer(&self, _: &Tape) -> Result<(usize, usize, bool), NnError> {
        unreachable!("zeros are pushed with their shape")
    }

    fn gpu_forward(&self, cx: &GpuForward, _: &mut Program) -> Result<GpuOut, NnError> {
        // wgpu zero-fills new buffers and nothing writes this one.
        Ok(GpuOut::new(cx.fresh("zeros"), None))
    }

    fn gpu_backward(&self, _: &GpuBackward, _: &mut Program) -> Result<(), NnError> {
        Ok(())
    }

    fn cpu_forward(&self, cx: &CpuForward) -> Result<CpuOut, NnError> {
        Ok(CpuOut::new(vec![0.0; cx.node.len()], Vec::new()))
    }

    fn cpu_backward(&self, _: &mut CpuBackward) {}

    fn native_forward(&self, _: &NativeForward, out: NativeOut) -> Result<(), NnError> {
        out.value.fill(0.0);
        Ok(())
    }

    fn native_backward(&self, _: &mut NativeBackward) {}
}

impl TapeOp for Param {
    fn name(&self) -> &'static str {
        "param"
    }

    fn inputs(&self) -> Vec<Var> {
        Vec::new()
    }

    fn params(&self) -> Option<(Weights, Vec<ParamId>)> {
        Some((self.weights, vec![self.id]))
    }

    fn infer(&self, _: &Tape) -> Result<(usize, usize, bool), NnError> {
        if self.id.len == 0 {
            return Err(shape_err("parameter value".into(), "a non-empty tensor".into(), "0 elements".into()));
        }
        Ok((1, self.id.len, false))
    }

    fn gpu_forward(&self, cx: &GpuForward, prog: &mut Program) -> Result<GpuOut, NnError> {
        let y = cx.fresh("value");
        record_columns(cx.nn, prog, &y, 0, cx.weights(self.weights), self.id.offset, self.id.len, false)?;
        Ok(GpuOut::new(y, None))
    }

    fn gpu_backward(&self, cx: &GpuBackward, prog: &mut Program) -> Result<(), NnError> {
        if cx.learns(self.weights, self.id) {
            record_columns(cx.nn, prog, cx.param_grads(true), self.id.offset, cx.dy, 0, self.id.len, true)?;
        }
        Ok(())
    }

    fn cpu_forward(&self, cx: &CpuForward) -> Result<CpuOut, NnError> {
        Ok(CpuOut::new(slice(cx.weights(self.weights), self.id).to_vec(), Vec::new()))
    }

    fn cpu_backward(&self, cx: &mut CpuBackward) {
        if cx.learns(self.weights, self.id) {
            let dy = cx.dy;
            cx.add_param_grad(self.id, dy);
        }
    }

    fn native_forward(&self, cx: &NativeForward, out: NativeOut) -> Result<(), NnError> {
        let w = cx.weights(self.weights);
        out.value.copy_from_slice(&w[self.id.offset..self.id.offset + self.id.len]);
        Ok(())
    }

    fn native_backward(&self, cx: &mut NativeBackward) {
        if cx.learns(self.weights, self.id) {
            let dy = cx.dy;
            crate::nn::native::add_into(cx.param_grad(self.id), dy);
        }
    }
}
