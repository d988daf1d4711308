//! The tape in f64 on the kernels' CPU references: the twin every network gets for free.
//! `forward` computes values, tangents and losses; `backward` the parameter and node gradients
//! of the weighted total loss. `frozen` makes a forward take the stop-gradient values (detached
//! nodes, `tangent_of` values, regression targets) from an earlier run, so the total loss
//! becomes the function whose gradient `backward` computes: that is what finite differences of a
//! MeanFlow loss must hold fixed.
//!
//! The walk is generic: each node's op computes its own value and tangent
//! ([`TapeOp::cpu_forward`](super::TapeOp::cpu_forward)) from a [`CpuForward`], and its backward
//! from a [`CpuBackward`]; each loss from a [`CpuLoss`].

use super::{Node, Tape, Var, Weights};
use crate::nn::NnError;
use crate::nn::ParamId;

/// Host values for a tape's inputs (values, and tangents where an input has one).
#[derive(Clone, Debug, Default)]
pub struct Feed {
    values: Vec<(Var, Vec<f64>)>,
    tangents: Vec<(Var, Vec<f64>)>,
}

impl Feed {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn set(&mut self, v: Var, data: Vec<f64>) -> &mut Self {
        self.values.retain(|(w, _)| *w != v);
        self.values.push((v, data));
        self
    }

    pub fn set_tangent(&mut self, v: Var, data: Vec<f64>) -> &mut Self {
        self.tangents.retain(|(w, _)| *w != v);
        self.tangents.push((v, data));
        self
    }

    pub fn value(&self, v: Var) -> Option<&[f64]> {
        self.values.iter().find(|(w, _)| *w == v).map(|(_, d)| d.as_slice())
    }

    pub fn tangent(&self, v: Var) -> Option<&[f64]> {
        self.tangents.iter().find(|(w, _)| *w == v).map(|(_, d)| d.as_slice())
    }

    pub fn values(&self) -> &[(Var, Vec<f64>)] {
        &self.values
    }

    pub fn tangents(&self) -> &[(Var, Vec<f64>)] {
        &self.tangents
    }
}

/// What a node saved for its backward.
#[derive(Clone, Debug, Default)]
pub enum Saved {
    #[default]
    Nothing,
    Values(Vec<f64>),
    Indices(Vec<usize>),
}

/// An op's outputs in f64: its value, its tangent (empty when the node carries none) and what
/// its backward reads.
pub struct CpuOut {
    pub value: Vec<f64>,
    pub tangent: Vec<f64>,
    pub saved: Saved,
}

impl CpuOut {
    pub fn new(value: Vec<f64>, tangent: Vec<f64>) -> Self {
        Self { value, tangent, saved: Saved::Nothing }
    }

    pub fn saving(self, saved: Saved) -> Self {
        Self { saved, ..self }
    }
}

/// One forward: values and tangents of every node (empty where none), loss values (unweighted)
/// and the weighted loss gradients that seed the backward.
#[derive(Clone, Debug)]
pub struct Forward {
    pub values: Vec<Vec<f64>>,
    pub tangents: Vec<Vec<f64>>,
    pub losses: Vec<f64>,
    saved: Vec<Saved>,
    seeds: Vec<Vec<f64>>,
}

impl Forward {
    pub fn value(&self, v: Var) -> &[f64] {
        &self.values[v.0]
    }

    pub fn tangent(&self, v: Var) -> &[f64] {
        &self.tangents[v.0]
    }

    /// sum of weight x loss.
    pub fn total_loss(&self, tape: &Tape) -> f64 {
        tape.losses().iter().zip(&self.losses).map(|(l, v)| l.weight as f64 * v).sum()
    }
}

/// Gradients of the weighted total loss.
#[derive(Clone, Debug)]
pub struct Grads {
    /// The full parameter vector's gradient (zero for frozen and unused parameters).
    pub params: Vec<f64>,
    /// Per node (empty where the node gets none).
    pub nodes: Vec<Vec<f64>>,
}

fn pick<'p>(params: &'p [f64], ema: &'p [f64], w: Weights) -> &'p [f64] {
    match w {
        Weights::Live => params,
        Weights::Ema => ema,
    }
}

/// Parameter `id`'s slice of a flat vector.
pub fn slice(p: &[f64], id: ParamId) -> &[f64] {
    &p[id.offset..id.offset + id.len]
}

pub fn add_into(dst: &mut [f64], src: &[f64]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d += s;
    }
}

/// What an op's f64 forward sees: its node, the values and tangents of the nodes before it,
/// the parameters, the feed and the frozen run.
pub struct CpuForward<'a> {
    pub node: &'a Node,
    /// This node.
    pub var: Var,
    nodes: &'a [Node],
    values: &'a [Vec<f64>],
    tangents: &'a [Vec<f64>],
    params: &'a [f64],
    ema: &'a [f64],
    feed: &'a Feed,
    frozen: Option<&'a Forward>,
}

impl<'a> CpuForward<'a> {
    pub fn value(&self, v: Var) -> &'a [f64] {
        &self.values[v.0]
    }

    /// v's tangent, when v carries one.
    pub fn tangent(&self, v: Var) -> Option<&'a [f64]> {
        self.nodes[v.0].tangent.then(|| self.tangents[v.0].as_slice())
    }

    /// v's tangent when this node carries one too (else empty): what a view passes on.
    pub fn passed_tangent(&self, v: Var) -> Vec<f64> {
        if self.node.tangent { self.tangents[v.0].clone() } else { Vec::new() }
    }

    pub fn node_of(&self, v: Var) -> &'a Node {
        &self.nodes[v.0]
    }

    pub fn weights(&self, w: Weights) -> &'a [f64] {
        pick(self.params, self.ema, w)
    }

    /// This node's value in the frozen run, when the forward holds stop-gradient values fixed.
    pub fn frozen(&self) -> Option<&'a [f64]> {
        self.frozen.map(|f| f.values[self.var.0].as_slice())
    }

    pub fn feed(&self) -> &'a Feed {
        self.feed
    }
}

/// What an op's f64 backward sees: its node's gradient `dy`, the forward, and the gradients it
/// adds into.
pub struct CpuBackward<'a> {
    pub node: &'a Node,
    pub dy: &'a [f64],
    nodes: &'a [Node],
    fwd: &'a Forward,
    saved: &'a Saved,
    params: &'a [f64],
    ema: &'a [f64],
    needs: &'a [bool],
    trainable: &'a dyn Fn(ParamId) -> bool,
    grads: &'a mut [Vec<f64>],
    param_grads: &'a mut [f64],
    frozen: &'a mut [f64],
}

impl<'a> CpuBackward<'a> {
    pub fn value(&self, v: Var) -> &'a [f64] {
        &self.fwd.values[v.0]
    }

    pub fn node_of(&self, v: Var) -> &'a Node {
        &self.nodes[v.0]
    }

    pub fn saved(&self) -> &'a Saved {
        self.saved
    }

    pub fn weights(&self, w: Weights) -> &'a [f64] {
        pick(self.params, self.ema, w)
    }

    /// Whether parameter `id` read from `w` is learned (live and trainable).
    pub fn learns(&self, w: Weights, id: ParamId) -> bool {
        w == Weights::Live && (self.trainable)(id)
    }

    /// Whether v gets a gradient.
    pub fn needs(&self, v: Var) -> bool {
        self.needs[v.0]
    }

    /// v's gradient to add into, when v gets one.
    pub fn grad_mut(&mut self, v: Var) -> Option<&mut [f64]> {
        if self.needs[v.0] { Some(&mut self.grads[v.0]) } else { None }
    }

    /// Adds `d` into v's gradient, when v gets one.
    pub fn add_grad(&mut self, v: Var, d: &[f64]) {
        if let Some(g) = self.grad_mut(v) {
            add_into(g, d);
        }
    }

    /// Where parameter gradients go: the parameters' when `learn`, else a sink nobody reads.
    pub fn param_grads(&mut self, learn: bool) -> &mut [f64] {
        if learn { self.param_grads } else { self.frozen }
    }

    /// Adds `d` into parameter `id`'s gradient.
    pub fn add_param_grad(&mut self, id: ParamId, d: &[f64]) {
        add_into(&mut self.param_grads[id.offset..id.offset + id.len], d);
    }
}

/// What a loss reads in f64.
pub struct CpuLoss<'a> {
    pub name: &'a str,
    tape: &'a Tape,
    values: &'a [Vec<f64>],
    tangents: &'a [Vec<f64>],
    frozen: Option<&'a Forward>,
}

impl<'a> CpuLoss<'a> {
    pub fn value(&self, v: Var) -> &'a [f64] {
        &self.values[v.0]
    }

    pub fn shape(&self, v: Var) -> (usize, usize) {
        self.tape.shape(v)
    }

    /// v's value, or its value in the frozen run (a stop-gradient operand).
    pub fn held(&self, v: Var) -> &'a [f64] {
        self.frozen.map_or(&self.values[v.0], |f| &f.values[v.0])
    }

    /// v's tangent, or its tangent in the frozen run (part of a stop-gradient target).
    pub fn held_tangent(&self, v: Var) -> &'a [f64] {
        self.frozen.map_or(&self.tangents[v.0], |f| &f.tangents[v.0])
    }
}

impl<'a> CpuLoss<'a> {
    /// A loss context over these values and tangents (no frozen run): the native executor's
    /// losses run their f64 rule through it.
    pub fn over(tape: &'a Tape, values: &'a [Vec<f64>], tangents: &'a [Vec<f64>]) -> Self {
        Self { name: "", tape, values, tangents, frozen: None }
    }
}

/// Every node's f32 value and tangent widened to f64 where the node is one of `inputs` (empty
/// elsewhere).
pub fn widen_for(tape: &Tape, inputs: &[Var], vals: &[Vec<f32>], tans: &[Vec<f32>]) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let n = tape.nodes().len();
    let (mut values, mut tangents) = (vec![Vec::new(); n], vec![Vec::new(); n]);
    for v in inputs {
        values[v.0] = vals[v.0].iter().map(|&x| x as f64).collect();
        tangents[v.0] = tans[v.0].iter().map(|&x| x as f64).collect();
    }
    (values, tangents)
}

pub struct CpuTape<'a> {
    pub tape: &'a Tape,
}

impl<'a> CpuTape<'a> {
    pub fn new(tape: &'a Tape) -> Self {
        Self { tape }
    }

    /// Runs the forward. `params` and `ema` are the flat parameter vector and its EMA copy (pass
    /// `params` again when the tape reads no EMA weights).
    pub fn forward(
        &self,
        params: &[f64],
        ema: &[f64],
        feed: &Feed,
        frozen: Option<&Forward>,
    ) -> Result<Forward, NnError> {
        let nodes = self.tape.nodes();
        let mut values: Vec<Vec<f64>> = Vec::with_capacity(nodes.len());
        let mut tangents: Vec<Vec<f64>> = Vec::with_capacity(nodes.len());
        let mut saved: Vec<Saved> = Vec::with_capacity(nodes.len());
        for (i, node) in nodes.iter().enumerate() {
            let cx = CpuForward {
                node,
                var: Var(i),
                nodes,
                values: &values,
                tangents: &tangents,
                params,
                ema,
                feed,
                frozen,
            };
            let out = node.op.cpu_forward(&cx)?;
            debug_assert_eq!(out.value.len(), node.len(), "{}", node.label);
            values.push(out.value);
            tangents.push(out.tangent);
            saved.push(out.saved);
        }
        let mut losses = Vec::new();
        let mut seeds = Vec::new();
        for l in self.tape.losses() {
            let cx = CpuLoss { name: &l.name, tape: self.tape, values: &values, tangents: &tangents, frozen };
            let (value, grad) = l.kind.cpu(&cx)?;
            losses.push(value);
            seeds.push(grad.into_iter().map(|g| g * l.weight as f64).collect());
        }
        Ok(Forward { values, tangents, losses, saved, seeds })
    }

    /// Gradients of the weighted total loss of `fwd`, for the parameters `trainable` accepts.
    pub fn backward(&self, params: &[f64], ema: &[f64], fwd: &Forward, trainable: &dyn Fn(ParamId) -> bool) -> Grads {
        let seeds: Vec<(Var, Vec<f64>)> =
            self.tape.losses().iter().zip(&fwd.seeds).map(|(l, s)| (l.kind.differentiated(), s.clone())).collect();
        let needs = self.tape.gradient_flags(trainable);
        self.pull_back(params, ema, fwd, trainable, &seeds, needs)
    }

    /// The vector-Jacobian product: gradients of sum_k <u_k, value(v_k)> for `cotangents`
    /// (v_k, u_k), with respect to the trainable parameters and every input.
    pub fn vjp(
        &self,
        params: &[f64],
        ema: &[f64],
        fwd: &Forward,
        trainable: &dyn Fn(ParamId) -> bool,
        cotangents: &[(Var, Vec<f64>)],
    ) -> Grads {
        let at: Vec<Var> = cotangents.iter().map(|c| c.0).collect();
        let needs = self.tape.gradient_flags_from(trainable, &at, true);
        self.pull_back(params, ema, fwd, trainable, cotangents, needs)
    }

    fn pull_back(
        &self,
        params: &[f64],
        ema: &[f64],
        fwd: &Forward,
        trainable: &dyn Fn(ParamId) -> bool,
        seeds: &[(Var, Vec<f64>)],
        needs: Vec<bool>,
    ) -> Grads {
        let nodes = self.tape.nodes();
        let mut g: Vec<Vec<f64>> =
            nodes.iter().zip(&needs).map(|(n, &need)| if need { vec![0.0; n.len()] } else { Vec::new() }).collect();
        let mut pg = vec![0.0; params.len()];
        let mut frozen = vec![0.0; params.len()];
        for (v, seed) in seeds {
            if needs[v.0] {
                add_into(&mut g[v.0], seed);
            }
        }
        for i in (0..nodes.len()).rev().filter(|&i| needs[i]) {
            let dy = std::mem::take(&mut g[i]);
            let mut cx = CpuBackward {
                node: &nodes[i],
                dy: &dy,
                nodes,
                fwd,
                saved: &fwd.saved[i],
                params,
                ema,
                needs: &needs,
                trainable,
                grads: &mut g,
                param_grads: &mut pg,
                frozen: &mut frozen,
            };
            nodes[i].op.cpu_backward(&mut cx);
            g[i] = dy;
        }
        Grads { params: pg, nodes: g }
    }
}
