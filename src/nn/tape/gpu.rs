//! The tape on the GPU: buffers for every node, the forward (values, tangents, loss kernels) and
//! the backward (reverse order, accumulating) recorded once as two compute passes. A training
//! step is one command buffer: clear every gradient, forward, backward, then whatever the caller
//! appends (the optimizer). Nothing is read back unless asked.
//!
//! The walk is generic: each node's op records its own kernels
//! ([`TapeOp::gpu_forward`](super::TapeOp::gpu_forward), its `gpu_backward`) against the buffers of the nodes before it, handed over in a
//! [`GpuForward`] or [`GpuBackward`]; each loss through a [`GpuLoss`].
//!
//! Storage: a node owns its value (and tangent) buffer unless it is a view (`reshape`, `detach`,
//! `no_tangent`, `tangent_of`, `with_tangent`), which shares its source's buffers, gradients
//! included (`TapeOp::gradient_view`). Ops keep what their backward reads beside (`saved`):
//! linear nodes their pre-activation, LayerNorm its row statistics, pooling its argmax.

use std::cell::OnceCell;

use super::{Node, Tape, Var, Weights, not_input};
use crate::nn::shared::{ReduceDims, record_combine, record_reduce};
use crate::nn::{Nn, NnError, ParamId, ParamStore, Program, Tensor};

/// What a compiled tape does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Forward (with tangents) only: inference.
    Forward,
    /// Forward and loss values, no gradients: validation.
    Eval,
    /// Forward, losses, gradients.
    Train,
}

/// Per-loss device state.
struct LossSlot {
    /// Item losses to sum.
    items: Tensor,
    reduce_dims: wgpu::Buffer,
}

pub struct GpuTape {
    pub tape: Tape,
    pub mode: Mode,
    vals: Vec<Tensor>,
    tans: Vec<Option<Tensor>>,
    grads: Vec<Option<Tensor>>,
    needs: Vec<bool>,
    forward: Program,
    backward: Program,
    /// Buffers cleared at the start of every training step (gradients, not views).
    clears: Vec<wgpu::Buffer>,
    losses: Vec<LossSlot>,
    /// [history, losses]: loss values by step slot.
    ring: Tensor,
    history: usize,
}

/// An op's outputs on the GPU: its value, its tangent (when the node carries one) and what its
/// backward reads.
pub struct GpuOut {
    pub value: Tensor,
    pub tangent: Option<Tensor>,
    pub saved: Option<Tensor>,
}

impl GpuOut {
    pub fn new(value: Tensor, tangent: Option<Tensor>) -> Self {
        Self { value, tangent, saved: None }
    }

    pub fn saving(self, saved: Tensor) -> Self {
        Self { saved: Some(saved), ..self }
    }
}

fn weights(store: &ParamStore, w: Weights) -> &Tensor {
    match w {
        Weights::Live => store.params.gpu(),
        Weights::Ema => store.ema.as_ref().expect("compile checks that an EMA-reading tape has the copy").gpu(),
    }
}

/// What an op's forward sees: the engine, its node, the buffers of the nodes before it.
pub struct GpuForward<'a> {
    pub nn: &'a Nn,
    pub node: &'a Node,
    nodes: &'a [Node],
    vals: &'a [Tensor],
    tans: &'a [Option<Tensor>],
    store: &'a ParamStore,
    unused: &'a Tensor,
}

impl<'a> GpuForward<'a> {
    pub fn value(&self, v: Var) -> &'a Tensor {
        &self.vals[v.0]
    }

    /// v's tangent, when v carries one.
    pub fn tangent(&self, v: Var) -> Option<&'a Tensor> {
        self.tans[v.0].as_ref()
    }

    /// v's tangent when this node carries one (a kernel's optional tangent input).
    pub fn tangent_in(&self, v: Var) -> Option<&'a Tensor> {
        self.tangent(v).filter(|_| self.node.tangent)
    }

    pub fn node_of(&self, v: Var) -> &'a Node {
        &self.nodes[v.0]
    }

    /// A new zero buffer of this node's shape, labelled `what` and the node's label.
    pub fn fresh(&self, what: &str) -> Tensor {
        Tensor::zeros(&self.nn.ctx, &format!("{what} {}", self.node.label), self.node.rows, self.node.cols)
    }

    /// A new tangent buffer when this node carries a tangent.
    pub fn own_tangent(&self) -> Option<Tensor> {
        self.node.tangent.then(|| self.fresh("tangent"))
    }

    pub fn scratch(&self, label: &str, rows: usize, cols: usize) -> Tensor {
        Tensor::zeros(&self.nn.ctx, label, rows, cols)
    }

    /// Bound where a kernel's optional output is unused (never nn.dummy, which kernels bind
    /// read-only in the same dispatch).
    pub fn unused(&self) -> &'a Tensor {
        self.unused
    }

    pub fn weights(&self, w: Weights) -> &'a Tensor {
        weights(self.store, w)
    }
}

/// What an op's backward sees: its node's gradient `dy`, the forward's buffers, the gradients
/// of the inputs that get one, and where parameter gradients go.
pub struct GpuBackward<'a> {
    pub nn: &'a Nn,
    pub node: &'a Node,
    pub dy: &'a Tensor,
    nodes: &'a [Node],
    vals: &'a [Tensor],
    grads: &'a [Option<Tensor>],
    needs: &'a [bool],
    saved: Option<&'a Tensor>,
    store: &'a ParamStore,
    trainable: &'a dyn Fn(ParamId) -> bool,
    frozen: &'a OnceCell<Tensor>,
}

impl<'a> GpuBackward<'a> {
    pub fn value(&self, v: Var) -> &'a Tensor {
        &self.vals[v.0]
    }

    pub fn node_of(&self, v: Var) -> &'a Node {
        &self.nodes[v.0]
    }

    /// v's gradient, when v gets one.
    pub fn grad(&self, v: Var) -> Option<&'a Tensor> {
        self.grads[v.0].as_ref().filter(|_| self.needs[v.0])
    }

    /// What this node's forward saved.
    pub fn saved(&self) -> &'a Tensor {
        self.saved.unwrap_or_else(|| panic!("the forward of '{}' saves what its backward reads", self.node.label))
    }

    pub fn weights(&self, w: Weights) -> &'a Tensor {
        weights(self.store, w)
    }

    /// Whether parameter `id` read from `w` is learned (live and trainable).
    pub fn learns(&self, w: Weights, id: ParamId) -> bool {
        w == Weights::Live && (self.trainable)(id)
    }

    /// Where parameter gradients go: the store's when `learn`, else a sink nobody reads (a
    /// kernel that writes dx writes its parameter gradients too).
    pub fn param_grads(&self, learn: bool) -> &'a Tensor {
        if learn {
            self.store.grads.gpu()
        } else {
            let n = self.store.len();
            self.frozen.get_or_init(|| Tensor::zeros(&self.nn.ctx, "frozen gradients", 1, n))
        }
    }

    pub fn scratch(&self, label: &str, rows: usize, cols: usize) -> Tensor {
        Tensor::zeros(&self.nn.ctx, label, rows, cols)
    }
}

/// What a loss records against: the values and tangents, the gradient scratch `dz` (shaped
/// like the differentiated input) and that input's gradient.
pub struct GpuLoss<'a> {
    pub nn: &'a Nn,
    /// The differentiated input's shape.
    pub rows: usize,
    pub cols: usize,
    pub dz: &'a Tensor,
    vals: &'a [Tensor],
    tans: &'a [Option<Tensor>],
    seed: Option<&'a Tensor>,
    weight: f32,
}

impl<'a> GpuLoss<'a> {
    pub fn value(&self, v: Var) -> &'a Tensor {
        &self.vals[v.0]
    }

    pub fn tangent(&self, v: Var) -> Option<&'a Tensor> {
        self.tans[v.0].as_ref()
    }

    pub fn scratch(&self, label: &str, rows: usize, cols: usize) -> Tensor {
        Tensor::zeros(&self.nn.ctx, label, rows, cols)
    }

    /// Adds weight x `factor` x s[row] x dz into the differentiated input's gradient, when it
    /// gets one (s = None: 1).
    pub fn seed(&self, prog: &mut Program, s: Option<&Tensor>, factor: f32) -> Result<(), NnError> {
        match self.seed {
            Some(g) => record_combine(self.nn, prog, g, None, s, Some(self.dz), self.weight * factor, true),
            None => Ok(()),
        }
    }
}

/// Every node's buffers, in node order.
struct Buffers {
    vals: Vec<Tensor>,
    tans: Vec<Option<Tensor>>,
    grads: Vec<Option<Tensor>>,
    saved: Vec<Option<Tensor>>,
    clears: Vec<wgpu::Buffer>,
}

impl GpuTape {
    /// Allocates every buffer and records the programs. `trainable` says which live parameters
    /// get gradients (Train mode); `history` is the number of loss slots kept on the device.
    pub fn compile(
        nn: &Nn,
        tape: &Tape,
        store: &ParamStore,
        mode: Mode,
        trainable: &dyn Fn(ParamId) -> bool,
        history: usize,
    ) -> Result<Self, NnError> {
        tape.check_store(store, crate::nn::Executor::Wgpu)?;
        let nodes = tape.nodes();
        let needs = if mode == Mode::Train { tape.gradient_flags(trainable) } else { vec![false; nodes.len()] };
        let mut forward = Program::new();
        let b = Self::record_forward(nn, nodes, store, &needs, &mut forward)?;
        let history = history.max(1);
        let ring = Tensor::zeros(&nn.ctx, "loss ring", history, tape.losses().len().max(1));
        let losses = if mode == Mode::Forward {
            Vec::new()
        } else {
            Self::record_losses(nn, tape, &b, &needs, &ring, &mut forward)?
        };
        let mut backward = Program::new();
        if mode == Mode::Train {
            let frozen = OnceCell::new();
            for i in (0..nodes.len()).rev().filter(|&i| needs[i]) {
                let cx = GpuBackward {
                    nn,
                    node: &nodes[i],
                    dy: b.grads[i].as_ref().expect("a node that needs a gradient has one"),
                    nodes,
                    vals: &b.vals,
                    grads: &b.grads,
                    needs: &needs,
                    saved: b.saved[i].as_ref(),
                    store,
                    trainable,
                    frozen: &frozen,
                };
                nodes[i].op.gpu_backward(&cx, &mut backward)?;
            }
        }
        let Buffers { vals, tans, grads, clears, .. } = b;
        Ok(Self {
            tape: tape.clone(),
            mode,
            vals,
            tans,
            grads,
            needs,
            forward,
            backward,
            clears,
            losses,
            ring,
            history,
        })
    }

    /// Every node's buffers and forward kernels, in order; gradient buffers where `needs`.
    fn record_forward(
        nn: &Nn,
        nodes: &[Node],
        store: &ParamStore,
        needs: &[bool],
        prog: &mut Program,
    ) -> Result<Buffers, NnError> {
        let unused = Tensor::zeros(&nn.ctx, "unused output", 1, 4);
        let n = nodes.len();
        let mut b = Buffers {
            vals: Vec::with_capacity(n),
            tans: Vec::with_capacity(n),
            grads: Vec::with_capacity(n),
            saved: Vec::with_capacity(n),
            clears: vec![store.grads.gpu().buf.clone()],
        };
        for (i, node) in nodes.iter().enumerate() {
            let cx = GpuForward { nn, node, nodes, vals: &b.vals, tans: &b.tans, store, unused: &unused };
            let out = node.op.gpu_forward(&cx, prog)?;
            let grad = match node.op.gradient_view() {
                _ if !needs[i] => None,
                Some(x) => b.grads[x.0].as_ref().map(|g| g.view(node.rows, node.cols)),
                None => {
                    let g = cx.fresh("gradient");
                    b.clears.push(g.buf.clone());
                    Some(g)
                }
            };
            b.vals.push(out.value);
            b.tans.push(out.tangent);
            b.grads.push(grad);
            b.saved.push(out.saved);
        }
        Ok(b)
    }

    /// Loss kernels: item losses and raw gradients into scratch, the weighted gradient added into
    /// the differentiated input's gradient, the sum into the loss ring.
    fn record_losses(
        nn: &Nn,
        tape: &Tape,
        b: &Buffers,
        needs: &[bool],
        ring: &Tensor,
        prog: &mut Program,
    ) -> Result<Vec<LossSlot>, NnError> {
        let mut slots = Vec::new();
        for (li, l) in tape.losses().iter().enumerate() {
            let v = l.kind.differentiated();
            let (rows, cols) = tape.shape(v);
            let dz = Tensor::zeros(&nn.ctx, "loss gradient", rows, cols);
            let seed = b.grads[v.0].as_ref().filter(|_| needs[v.0]);
            let cx = GpuLoss { nn, rows, cols, dz: &dz, vals: &b.vals, tans: &b.tans, seed, weight: l.weight };
            let items = l.kind.gpu(&cx, prog)?;
            let reduce_dims = record_reduce(nn, prog, ring, &items, false, li)?;
            slots.push(LossSlot { items, reduce_dims });
        }
        Ok(slots)
    }

    /// Queues the host values of input `v`.
    pub fn write(&self, nn: &Nn, v: Var, data: &[f32]) -> Result<(), NnError> {
        let node = self.tape.node(v);
        if node.input().is_none() {
            return Err(not_input(&node.label));
        }
        self.vals[v.0].write(&nn.ctx, data)
    }

    /// Queues the host tangent of input `v` (declared with a tangent).
    pub fn write_tangent(&self, nn: &Nn, v: Var, data: &[f32]) -> Result<(), NnError> {
        let node = self.tape.node(v);
        if node.input().is_none() {
            return Err(not_input(&node.label));
        }
        match &self.tans[v.0] {
            Some(t) => t.write(&nn.ctx, data),
            None => Err(NnError::Shape {
                what: format!("tangent of input '{}'", node.label),
                expected: "an input declared with a tangent".into(),
                got: "none".into(),
            }),
        }
    }

    /// The device tensor of `v`'s value (for kernels outside the tape).
    pub fn value(&self, v: Var) -> &Tensor {
        &self.vals[v.0]
    }

    pub fn read(&self, nn: &Nn, v: Var) -> Result<Vec<f32>, NnError> {
        self.vals[v.0].read(&nn.ctx)
    }

    pub fn read_tangent(&self, nn: &Nn, v: Var) -> Result<Option<Vec<f32>>, NnError> {
        self.tans[v.0].as_ref().map(|t| t.read(&nn.ctx)).transpose()
    }

    /// The gradient of `v` after a training step, when it gets one.
    pub fn read_grad(&self, nn: &Nn, v: Var) -> Result<Option<Vec<f32>>, NnError> {
        match (&self.grads[v.0], self.needs[v.0]) {
            (Some(g), true) => Ok(Some(g.read(&nn.ctx)?)),
            _ => Ok(None),
        }
    }

    /// Every dispatch of the forward and then the backward program timed alone (`reps` times in
    /// one command buffer, after one warm-up): (kernel label, seconds per dispatch), in order.
    /// Inputs must be written first; the values computed are not meaningful afterwards.
    pub fn profile(&self, nn: &Nn, reps: usize) -> Result<Vec<(&'static str, f64)>, NnError> {
        let mut out = Vec::new();
        for prog in [&self.forward, &self.backward] {
            for (i, (label, _)) in prog.dispatches().enumerate() {
                prog.submit_one(&nn.ctx, i, 1);
                nn.ctx.wait()?;
                let t = std::time::Instant::now();
                prog.submit_one(&nn.ctx, i, reps.max(1));
                nn.ctx.wait()?;
                out.push((label, t.elapsed().as_secs_f64() / reps.max(1) as f64));
            }
        }
        Ok(out)
    }

    /// The forward and backward programs (benchmarks time their dispatches).
    pub fn programs(&self) -> [&Program; 2] {
        [&self.forward, &self.backward]
    }

    /// Number of dispatches in the forward and backward programs.
    pub fn dispatches(&self) -> (usize, usize) {
        (self.forward.len(), self.backward.len())
    }

    /// Points every loss reduction at ring slot `step % history`.
    fn set_slot(&self, nn: &Nn, step: u64) {
        let slot = (step % self.history as u64) as usize;
        let nl = self.losses.len();
        for (li, l) in self.losses.iter().enumerate() {
            let d = ReduceDims { n: l.items.len() as u32, square: 0, index: (slot * nl + li) as u32, pad0: 0 };
            nn.ctx.queue.write_buffer(&l.reduce_dims, 0, bytemuck::bytes_of(&d));
        }
    }

    /// Encodes (for Train mode) the gradient clears, the forward and the backward; losses go to
    /// ring slot `step % history`.
    pub fn encode(&self, nn: &Nn, enc: &mut wgpu::CommandEncoder, step: u64) {
        self.set_slot(nn, step);
        if self.mode == Mode::Train {
            for b in &self.clears {
                enc.clear_buffer(b, 0, None);
            }
        }
        self.forward.encode(enc);
        if !self.backward.is_empty() {
            self.backward.encode(enc);
        }
    }

    /// Encodes and submits one run as its own command buffer; does not wait.
    pub fn submit(&self, nn: &Nn, step: u64) {
        let mut enc = nn.ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("tape") });
        self.encode(nn, &mut enc, step);
        nn.ctx.queue.submit([enc.finish()]);
    }

    /// Loss values of the runs `first .. first + count` (by the step numbers given to `encode`),
    /// one row of `losses().len()` values each; runs older than the ring are gone.
    pub fn read_losses(&self, nn: &Nn, steps: std::ops::Range<u64>) -> Result<Vec<(u64, Vec<f32>)>, NnError> {
        Ok(super::ring_rows(&self.ring.read(&nn.ctx)?, self.losses.len(), self.history, steps))
    }
}
