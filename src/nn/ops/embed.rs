//! Sinusoidal time embedding with tangent (shaders/nn/embed.wgsl) and its backward
//! (shaders/nn/embed_backward.wgsl). Shapes: s, ts, ds [B, 1]; e, te, de [B, 2 half].
//! CPU reference: [`reference`]. On the tape: [`Embed`].

use crate::nn::kernels::Shader;
use crate::nn::kernel_options::KernelOptions;
use crate::gpu::{Binding, GpuContext, Kernel};
use crate::nn::tape::cpu::{CpuBackward, CpuForward, CpuOut};
use crate::nn::native::{narrow, narrow_into, to_f64};
use crate::nn::tape::native::{NativeBackward, NativeForward, NativeOut};
use crate::nn::tape::gpu::{GpuBackward, GpuForward, GpuOut};
use crate::nn::tape::{Tape, TapeOp, Var, shape_err};
use crate::nn::{Nn, NnError, Program, Tensor, expect_shape};

pub const WG: usize = 64;

pub const NN_EMBED: &str = include_str!("../../../shaders/nn/embed.wgsl");
pub const NN_EMBED_BACKWARD: &str = include_str!("../../../shaders/nn/embed_backward.wgsl");

pub const SHADERS: &[Shader] = &[
    Shader::new("nn/embed.wgsl", NN_EMBED, "EmbedDims", size_of::<EmbedDims>()),
    Shader::new("nn/embed_backward.wgsl", NN_EMBED_BACKWARD, "EmbedDims", size_of::<EmbedDims>()),
];

pub struct Kernels {
    pub forward: Kernel,
    pub backward: Kernel,
}

impl Kernels {
    pub fn new(ctx: &GpuContext, _: &KernelOptions) -> Self {
        use Binding::{Read, ReadWrite, Uniform};
        Self {
            forward: Kernel::new(ctx, "nn.embed", NN_EMBED, "forward", &[ReadWrite, ReadWrite, Read, Read, Uniform]),
            backward: Kernel::new(ctx, "nn.embed.backward", NN_EMBED_BACKWARD, "backward", &[ReadWrite, Read, Read, Uniform]),
        }
    }
}

#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct EmbedDims {
    pub rows: u32,
    pub half: u32,
    pub tangent: u32,
    pub pad0: u32,
    pub max_period: f32,
    pub scale: f32,
    pub pad1: f32,
    pub pad2: f32,
}

/// Frequencies `scale max_period^(-j / half)`, j < half.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Embedding {
    pub half: usize,
    pub max_period: f32,
    pub scale: f32,
}

impl Embedding {
    fn dims(&self, rows: usize, tangent: bool) -> EmbedDims {
        EmbedDims {
            rows: rows as u32,
            half: self.half as u32,
            tangent: tangent as u32,
            pad0: 0,
            max_period: self.max_period,
            scale: self.scale,
            pad1: 0.0,
            pad2: 0.0,
        }
    }
}

pub fn record_embed_forward(
    nn: &Nn,
    prog: &mut Program,
    e: &Tensor,
    te: &Tensor,
    s: &Tensor,
    ts: Option<&Tensor>,
    emb: Embedding,
) -> Result<(), NnError> {
    let rows = s.rows;
    expect_shape("embedding input", (rows, 1), s.shape())?;
    expect_shape("embedding output", (rows, 2 * emb.half), e.shape())?;
    if let Some(t) = ts {
        expect_shape("embedding input tangent", (rows, 1), t.shape())?;
        expect_shape("embedding output tangent", (rows, 2 * emb.half), te.shape())?;
    }
    let u = nn.uniform("embed dims", &emb.dims(rows, ts.is_some()));
    let k = &nn.kernels::<Kernels>().forward;
    let bind = k.bind(&nn.ctx, &[&e.buf, &te.buf, &s.buf, ts.map_or(&nn.dummy, |t| &t.buf), &u]);
    prog.push(k, bind, (rows.div_ceil(WG) as u32, 1, 1));
    Ok(())
}

pub fn record_embed_backward(
    nn: &Nn,
    prog: &mut Program,
    ds: &Tensor,
    de: &Tensor,
    s: &Tensor,
    emb: Embedding,
) -> Result<(), NnError> {
    let rows = s.rows;
    expect_shape("embedding input", (rows, 1), s.shape())?;
    expect_shape("embedding input gradient", (rows, 1), ds.shape())?;
    expect_shape("embedding output gradient", (rows, 2 * emb.half), de.shape())?;
    let u = nn.uniform("embed dims", &emb.dims(rows, false));
    let k = &nn.kernels::<Kernels>().backward;
    let bind = k.bind(&nn.ctx, &[&ds.buf, &de.buf, &s.buf, &u]);
    prog.push(k, bind, (rows.div_ceil(WG) as u32, 1, 1));
    Ok(())
}

// ---- on the tape ----

/// Sinusoidal embedding of s [rows, 1].
#[derive(Clone, Debug)]
pub struct Embed {
    pub s: Var,
    pub emb: Embedding,
}

impl Tape {
    pub fn embed(&mut self, s: Var, emb: Embedding) -> Var {
        self.record(Embed { s, emb }, "embed")
    }
}

impl TapeOp for Embed {
    fn name(&self) -> &'static str {
        "embed"
    }

    fn inputs(&self) -> Vec<Var> {
        vec![self.s]
    }

    fn infer(&self, tape: &Tape) -> Result<(usize, usize, bool), NnError> {
        let s = tape.node(self.s);
        if s.cols != 1 {
            return Err(shape_err("embedding input".into(), "one column".into(), s.cols.to_string()));
        }
        Ok((s.rows, 2 * self.emb.half, s.tangent))
    }

    fn gpu_forward(&self, cx: &GpuForward, prog: &mut Program) -> Result<GpuOut, NnError> {
        let (e, te) = (cx.fresh("value"), cx.own_tangent());
        let (s, ts, ter) = (cx.value(self.s), cx.tangent_in(self.s), te.as_ref().unwrap_or(cx.unused()));
        record_embed_forward(cx.nn, prog, &e, ter, s, ts, self.emb)?;
        Ok(GpuOut::new(e, te))
    }

    fn gpu_backward(&self, cx: &GpuBackward, prog: &mut Program) -> Result<(), NnError> {
        match cx.grad(self.s) {
            Some(ds) => record_embed_backward(cx.nn, prog, ds, cx.dy, cx.value(self.s), self.emb),
            None => Ok(()),
        }
    }

    fn cpu_forward(&self, cx: &CpuForward) -> Result<CpuOut, NnError> {
        let Embedding { half, max_period, scale } = self.emb;
        let (s, ts) = (cx.value(self.s), cx.tangent(self.s));
        let (e, te) = reference::embed_forward(s, ts, half, max_period as f64, scale as f64);
        Ok(CpuOut::new(e, te))
    }

    fn cpu_backward(&self, cx: &mut CpuBackward) {
        if cx.needs(self.s) {
            let Embedding { half, max_period, scale } = self.emb;
            let ds = reference::embed_backward(cx.dy, cx.value(self.s), half, max_period as f64, scale as f64);
            cx.add_grad(self.s, &ds);
        }
    }

    // One scalar per row in, 2 half values out: the f64 rule on widened inputs, rounded once
    // (the sines are the work, and f64 keeps them exact at large arguments).
    fn native_forward(&self, cx: &NativeForward, out: NativeOut) -> Result<(), NnError> {
        let Embedding { half, max_period, scale } = self.emb;
        let s = to_f64(cx.value(self.s));
        let ts = cx.tangent(self.s).map(to_f64);
        let (e, te) = reference::embed_forward(&s, ts.as_deref(), half, max_period as f64, scale as f64);
        narrow_into(out.value, &e);
        if let Some(t) = out.tangent {
            narrow_into(t, &te);
        }
        Ok(())
    }

    fn native_backward(&self, cx: &mut NativeBackward) {
        if cx.needs(self.s) {
            let Embedding { half, max_period, scale } = self.emb;
            let (de, s) = (to_f64(cx.dy), to_f64(cx.value(self.s)));
            let ds = reference::embed_backward(&de, &s, half, max_period as f64, scale as f64);
            cx.add_grad(self.s, &narrow(&ds));
        }
    }
}

/// The f64 reference of both embedding kernels.
pub mod reference {
    fn freq(j: usize, half: usize, max_period: f64, scale: f64) -> f64 {
        scale * (-(max_period.ln()) * j as f64 / half as f64).exp()
    }

    /// (e, te) of the sinusoidal embedding; `ts = None` gives an empty `te`.
    pub fn embed_forward(s: &[f64], ts: Option<&[f64]>, half: usize, max_period: f64, scale: f64) -> (Vec<f64>, Vec<f64>) {
        let mut e = vec![0.0; s.len() * 2 * half];
        let mut te = if ts.is_some() { vec![0.0; e.len()] } else { Vec::new() };
        for (r, &sv) in s.iter().enumerate() {
            for j in 0..half {
                let f = freq(j, half, max_period, scale);
                let a = sv * f;
                e[r * 2 * half + j] = a.sin();
                e[r * 2 * half + half + j] = a.cos();
                if let Some(ts) = ts {
                    te[r * 2 * half + j] = ts[r] * f * a.cos();
                    te[r * 2 * half + half + j] = -ts[r] * f * a.sin();
                }
            }
        }
        (e, te)
    }

    pub fn embed_backward(de: &[f64], s: &[f64], half: usize, max_period: f64, scale: f64) -> Vec<f64> {
        s.iter()
            .enumerate()
            .map(|(r, &sv)| {
                (0..half)
                    .map(|j| {
                        let f = freq(j, half, max_period, scale);
                        let a = sv * f;
                        de[r * 2 * half + j] * f * a.cos() - de[r * 2 * half + half + j] * f * a.sin()
                    })
                    .sum()
            })
            .collect()
    }
}
