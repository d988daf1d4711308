//! The tape: a network is written once, as its forward, and the tape gives everything else.
//!
//! Modules call ops on a [`Tape`] (`linear`, `layernorm`, `add`, `concat`, `pool`, `repeat`,
//! `embed`, `detach`, `tangent_of`, `param`, `gaussian_log_prob`, losses, ...). Each op records a node with its shape and
//! whether it carries a JVP tangent; nothing runs yet. A finished tape is executed by
//! [`gpu::GpuTape`] (WGSL kernels, one command buffer per step: clear gradients, forward with
//! tangents, loss kernels, backward in reverse order, optimizer) or by [`cpu::CpuTape`] (the same
//! graph in f64 on the kernels' CPU references), so every network has its CPU twin and tests
//! compare the two node by node.
//!
//! Rules the executors share:
//! - **Tangents** (forward mode) follow the values: a node carries one when any differentiable
//!   input does; inputs declare theirs; `with_tangent` seeds one, `no_tangent` drops one, and
//!   `tangent_of` turns a tangent into a plain value (for a MeanFlow target).
//! - **Gradients** (reverse mode) flow only along values, never through tangents: a node gets a
//!   gradient when it depends on a trainable parameter (or an input asked to have one) and
//!   reaches a loss. `detach` stops them. Every backward adds into its gradient buffer; all of
//!   them are cleared once at the start of a step (one rule, so a tensor read by several
//!   consumers sums their gradients).
//! - **Row scales** (`s` of `scaled_add`) and pooling masks are constants of the step.
//! - **Weights**: a module reads the live parameters or their EMA copy ([`Weights`]); EMA reads
//!   never receive gradients.
//!
//! Errors are sticky: an op with a shape error records it and returns a placeholder, so model
//! code reads straight through; [`Tape::finish`] returns the first error.
//!
//! Each op is a struct in its family's file under nn::ops, with its rule for both executors
//! ([`rule::TapeOp`]) and the `Tape` method that records it; this file holds what every op
//! shares: the recording, its checks, and which nodes get gradients.

pub mod cpu;
pub mod exec;
pub mod gpu;
pub mod leaf;
pub mod native;
pub mod rule;

use std::sync::Arc;

pub use exec::Compiled;
pub use rule::{TapeLoss, TapeOp};

use super::{NnError, ParamId};

/// A leaf the tape records itself: written by the host before a step (its tangent too, when it has one). Its rules
/// for every executor are in [`leaf`].
#[derive(Clone, Debug)]
pub struct Input {
    /// The input gets a gradient (tests and input-sensitivity work).
    pub grad: bool,
}

/// A value on the tape: a [rows, cols] f32 matrix.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Var(pub(crate) usize);

impl Var {
    pub fn index(self) -> usize {
        self.0
    }
}

/// Which copy of the parameters a module reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Weights {
    Live,
    /// The EMA copy (`ParamStore::ema`); no gradients.
    Ema,
}

/// A recorded node: its op, shape, whether it carries a tangent, a label for messages.
#[derive(Clone, Debug)]
pub struct Node {
    pub op: Arc<dyn TapeOp>,
    pub rows: usize,
    pub cols: usize,
    pub tangent: bool,
    pub label: String,
}

impl Node {
    pub fn len(&self) -> usize {
        self.rows * self.cols
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The node's op when it is a host-written input.
    pub fn input(&self) -> Option<&Input> {
        self.op.downcast()
    }
}

/// A loss: its value is reported, and its gradient (times `weight`) seeds the backward.
#[derive(Clone, Debug)]
pub struct Loss {
    pub name: String,
    pub kind: Arc<dyn TapeLoss>,
    /// Its weight in the total objective (gradients are scaled by it; reported values are not).
    pub weight: f32,
}

/// The recording. See the module docs.
#[derive(Debug, Default)]
pub struct Tape {
    nodes: Vec<Node>,
    losses: Vec<Loss>,
    error: Option<NnError>,
}

impl Clone for Tape {
    fn clone(&self) -> Self {
        let error = self.error.as_ref().map(|e| match e {
            NnError::Shape { what, expected, got } => {
                NnError::Shape { what: what.clone(), expected: expected.clone(), got: got.clone() }
            }
            e => NnError::Shape { what: e.to_string(), expected: String::new(), got: String::new() },
        });
        Self { nodes: self.nodes.clone(), losses: self.losses.clone(), error }
    }
}

pub(crate) fn shape_err(what: String, expected: String, got: String) -> NnError {
    NnError::Shape { what, expected, got }
}

impl Tape {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }

    pub fn node(&self, v: Var) -> &Node {
        &self.nodes[v.0]
    }

    pub fn losses(&self) -> &[Loss] {
        &self.losses
    }

    pub fn shape(&self, v: Var) -> (usize, usize) {
        let n = self.node(v);
        (n.rows, n.cols)
    }

    pub fn rows(&self, v: Var) -> usize {
        self.node(v).rows
    }

    pub fn cols(&self, v: Var) -> usize {
        self.node(v).cols
    }

    pub fn has_tangent(&self, v: Var) -> bool {
        self.node(v).tangent
    }

    /// The first error recorded, if any.
    pub fn error(&self) -> Option<&NnError> {
        self.error.as_ref()
    }

    /// The finished tape, or the first error any op recorded.
    pub fn finish(self) -> Result<Tape, NnError> {
        match self.error {
            Some(e) => Err(e),
            None => Ok(self),
        }
    }

    /// Records the first error (naming `label`) and returns a placeholder.
    pub(crate) fn fail(&mut self, e: NnError, label: &str) -> Var {
        if self.error.is_none() {
            self.error = Some(match e {
                NnError::Shape { what, expected, got } => {
                    NnError::Shape { what: format!("{what} (at '{label}')"), expected, got }
                }
                e => e,
            });
        }
        self.push(Input { grad: false }, 0, 0, false, label)
    }

    /// Appends a node whose shape the caller has worked out.
    pub(crate) fn push(&mut self, op: impl TapeOp, rows: usize, cols: usize, tangent: bool, label: &str) -> Var {
        self.nodes.push(Node { op: Arc::new(op), rows, cols, tangent, label: label.to_owned() });
        Var(self.nodes.len() - 1)
    }

    pub(crate) fn valid(&self, v: Var) -> bool {
        v.0 < self.nodes.len()
    }

    /// Checks that every input exists and has no tangent where a constant is required.
    fn check(&self, op: &dyn TapeOp) -> Result<(), NnError> {
        for v in op.inputs() {
            if !self.valid(v) {
                return Err(shape_err(format!("{} input", op.name()), "a value of this tape".into(), format!("{v:?}")));
            }
        }
        if let Some(c) = op.constants().into_iter().find(|&c| self.has_tangent(c)) {
            return Err(shape_err(
                format!("{} constant operand '{}'", op.name(), self.node(c).label),
                "no tangent".into(),
                "a tangent".into(),
            ));
        }
        Ok(())
    }

    /// Records `op` after checking its inputs and inferring its shape and tangent flag.
    pub(crate) fn record(&mut self, op: impl TapeOp, label: &str) -> Var {
        if let Err(e) = self.check(&op) {
            return self.fail(e, label);
        }
        match op.infer(self) {
            Ok((rows, cols, tangent)) => self.push(op, rows, cols, tangent, label),
            Err(e) => self.fail(e, label),
        }
    }

    /// `Err(Shape)` naming `what` unless a and b have one shape.
    pub(crate) fn same_shape(&self, what: &str, a: Var, b: Var) -> Result<(), NnError> {
        if self.shape(a) == self.shape(b) {
            Ok(())
        } else {
            Err(shape_err(what.into(), fmt_shape(self.shape(a)), fmt_shape(self.shape(b))))
        }
    }

    /// `Err(Shape)` naming `what` unless v is [rows, cols].
    pub(crate) fn need_shape(&self, what: &str, v: Var, shape: (usize, usize)) -> Result<(), NnError> {
        if self.shape(v) == shape {
            Ok(())
        } else {
            Err(shape_err(what.into(), fmt_shape(shape), fmt_shape(self.shape(v))))
        }
    }

    /// Records a loss after checking its inputs.
    pub(crate) fn add_loss(&mut self, name: &str, kind: impl TapeLoss, weight: f32) {
        for v in kind.inputs() {
            if !self.valid(v) {
                let e = shape_err(format!("loss {name} input"), "a value of this tape".into(), format!("{v:?}"));
                self.fail(e, name);
                return;
            }
        }
        if let Err(e) = kind.check(self) {
            self.fail(e, name);
            return;
        }
        self.losses.push(Loss { name: name.to_owned(), kind: Arc::new(kind), weight });
    }

    // ---- analysis shared by the executors ----

    /// Which nodes receive a gradient: those that depend on a trainable live parameter (or an
    /// input asked to have a gradient) and reach a loss through differentiable inputs.
    pub fn gradient_flags(&self, trainable: &dyn Fn(ParamId) -> bool) -> Vec<bool> {
        let seeds: Vec<Var> = self.losses.iter().map(|l| l.kind.differentiated()).collect();
        self.gradient_flags_from(trainable, &seeds, false)
    }

    /// `gradient_flags` for cotangents seeded at `seeds`; `all_inputs` gives every input a
    /// gradient (for vector-Jacobian products with respect to the inputs).
    pub fn gradient_flags_from(
        &self,
        trainable: &dyn Fn(ParamId) -> bool,
        seeds: &[Var],
        all_inputs: bool,
    ) -> Vec<bool> {
        let mut depends = vec![false; self.nodes.len()];
        for (i, node) in self.nodes.iter().enumerate() {
            depends[i] = match node.input() {
                Some(input) => input.grad || all_inputs,
                None => {
                    node.op.live_params().into_iter().any(trainable)
                        || node.op.grad_inputs().iter().any(|v| depends[v.0])
                }
            };
        }
        let mut reaches = vec![false; self.nodes.len()];
        for v in seeds {
            reaches[v.0] = true;
        }
        for i in (0..self.nodes.len()).rev() {
            if reaches[i] && depends[i] {
                for v in self.nodes[i].op.grad_inputs() {
                    reaches[v.0] = true;
                }
            }
        }
        depends.iter().zip(&reaches).map(|(d, r)| *d && *r).collect()
    }
}

/// The loss rows of the runs `steps` from a ring of `history` slots of `losses` values each
/// (the layout both executors keep); runs older than the ring are gone.
pub(crate) fn ring_rows(
    ring: &[f32],
    losses: usize,
    history: usize,
    steps: std::ops::Range<u64>,
) -> Vec<(u64, Vec<f32>)> {
    let cap = history as u64;
    let first = steps.start.max(steps.end.saturating_sub(cap));
    let width = losses.max(1);
    (first..steps.end)
        .map(|s| {
            let slot = (s % cap) as usize;
            (s, ring[slot * width..slot * width + losses].to_vec())
        })
        .collect()
}

/// A host write to a node that is not an input.
pub(crate) fn not_input(label: &str) -> NnError {
    shape_err(format!("host write to '{label}'"), "an input".into(), "a computed value".into())
}

impl Tape {
    /// What every executor checks when it compiles against `store`: that the store is the
    /// executor's (device or host), and that an EMA-reading tape has the copy.
    pub(crate) fn check_store(
        &self,
        store: &crate::nn::ParamStore,
        executor: crate::nn::Executor,
    ) -> Result<(), NnError> {
        if store.executor() != executor {
            let (want, got) = match executor {
                crate::nn::Executor::Wgpu => ("a device store (ParamStore::upload)", "a host store"),
                crate::nn::Executor::Native => ("a host store (ParamStore::host)", "a device store"),
            };
            return Err(shape_err(format!("parameters of a {executor} tape"), want.into(), got.into()));
        }
        if self.nodes.iter().any(|n| n.op.reads_ema()) && store.ema.is_none() {
            let want = "an EMA copy (ParamStore::enable_ema)".into();
            return Err(shape_err("EMA weights read by the tape".into(), want, "none".into()));
        }
        Ok(())
    }
}

pub(crate) fn fmt_shape(s: (usize, usize)) -> String {
    format!("{}x{}", s.0, s.1)
}
