//! The tape in f32 on the CPU: the native executor, third beside the wgpu kernels
//! ([`super::gpu`]) and the f64 twin ([`super::cpu`]). It walks the same compiled graph: each
//! node's op computes its value and tangent ([`TapeOp::native_forward`](super::TapeOp)) into
//! buffers this file owns, the losses seed the gradients, and the backward runs in reverse
//! order, every backward adding into its gradient buffer (all cleared at the start of a step).
//! Parameters live in the store's host vectors ([`ParamStore::host`]), shared with the
//! optimizer. The matrix products and row loops are nn::native's: a fixed partition and a fixed
//! order of summation, so the bytes do not depend on the thread count.

use std::sync::{Arc, Mutex, MutexGuard, RwLock};

use super::gpu::Mode;
use super::{Node, Tape, Var, Weights, not_input};
use crate::nn::params::{host_read, host_write};
use crate::nn::{Executor, NnError, ParamId, ParamStore};

/// With `FEASIBLEFLOW_PROFILE` set, every native run adds its ops' seconds here, by
/// "forward NAME" / "loss NAME" / "backward NAME" ([`take_profile`]).
static PROFILE: Mutex<Vec<(String, f64)>> = Mutex::new(Vec::new());

fn profiling() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| std::env::var_os("FEASIBLEFLOW_PROFILE").is_some())
}

/// The seconds every op took in the native runs since the last call (`FEASIBLEFLOW_PROFILE`),
/// largest first.
pub fn take_profile() -> Vec<(String, f64)> {
    let mut v = std::mem::take(&mut *PROFILE.lock().unwrap_or_else(|e| e.into_inner()));
    v.sort_by(|a, b| b.1.total_cmp(&a.1));
    v
}

/// What a node saved for its backward (reused from step to step).
#[derive(Clone, Debug, Default)]
pub struct Saved {
    pub values: Vec<f32>,
    pub indices: Vec<u32>,
}

/// An op's native outputs: its value (sized to the node, previous contents arbitrary: the op
/// writes every element), its tangent when the node carries one, and what its backward reads.
pub struct NativeOut<'a> {
    pub value: &'a mut [f32],
    pub tangent: Option<&'a mut [f32]>,
    pub saved: &'a mut Saved,
}

/// What an op's native forward sees: its node, the values and tangents of the nodes before it,
/// the parameters.
pub struct NativeForward<'a> {
    pub node: &'a Node,
    nodes: &'a [Node],
    vals: &'a [Vec<f32>],
    tans: &'a [Vec<f32>],
    params: &'a [f32],
    ema: &'a [f32],
}

impl<'a> NativeForward<'a> {
    pub fn value(&self, v: Var) -> &'a [f32] {
        &self.vals[v.0]
    }

    /// v's tangent, when v carries one.
    pub fn tangent(&self, v: Var) -> Option<&'a [f32]> {
        self.nodes[v.0].tangent.then(|| self.tans[v.0].as_slice())
    }

    pub fn node_of(&self, v: Var) -> &'a Node {
        &self.nodes[v.0]
    }

    pub fn weights(&self, w: Weights) -> &'a [f32] {
        match w {
            Weights::Live => self.params,
            Weights::Ema => self.ema,
        }
    }
}

/// What an op's native backward sees: its node's gradient `dy`, the forward's buffers, and the
/// gradients it adds into.
pub struct NativeBackward<'a> {
    pub node: &'a Node,
    pub dy: &'a [f32],
    nodes: &'a [Node],
    vals: &'a [Vec<f32>],
    saved: &'a Saved,
    params: &'a [f32],
    ema: &'a [f32],
    needs: &'a [bool],
    trainable: &'a [ParamId],
    grads: &'a mut [Vec<f32>],
    param_grads: &'a mut [f32],
}

impl<'a> NativeBackward<'a> {
    pub fn value(&self, v: Var) -> &'a [f32] {
        &self.vals[v.0]
    }

    pub fn node_of(&self, v: Var) -> &'a Node {
        &self.nodes[v.0]
    }

    pub fn saved(&self) -> &'a Saved {
        self.saved
    }

    pub fn weights(&self, w: Weights) -> &'a [f32] {
        match w {
            Weights::Live => self.params,
            Weights::Ema => self.ema,
        }
    }

    /// Whether parameter `id` read from `w` is learned (live and trainable).
    pub fn learns(&self, w: Weights, id: ParamId) -> bool {
        w == Weights::Live && self.trainable.contains(&id)
    }

    /// Whether v gets a gradient.
    pub fn needs(&self, v: Var) -> bool {
        self.needs[v.0]
    }

    /// v's gradient to add into, when v gets one.
    pub fn grad_mut(&mut self, v: Var) -> Option<&mut [f32]> {
        if self.needs[v.0] { Some(&mut self.grads[v.0]) } else { None }
    }

    /// Adds `d` into v's gradient, when v gets one.
    pub fn add_grad(&mut self, v: Var, d: &[f32]) {
        if let Some(g) = self.grad_mut(v) {
            crate::nn::native::add_into(g, d);
        }
    }

    /// v's gradient (when it gets one) and the parameter gradients, together.
    pub fn grad_and_params(&mut self, v: Var) -> (Option<&mut [f32]>, &mut [f32]) {
        let g = if self.needs[v.0] { Some(self.grads[v.0].as_mut_slice()) } else { None };
        (g, &mut *self.param_grads)
    }

    /// Parameter `id`'s gradient slice.
    pub fn param_grad(&mut self, id: ParamId) -> &mut [f32] {
        &mut self.param_grads[id.offset..id.offset + id.len]
    }
}

/// Per-step state: every node's buffers and the loss ring.
struct State {
    vals: Vec<Vec<f32>>,
    tans: Vec<Vec<f32>>,
    grads: Vec<Vec<f32>>,
    saved: Vec<Saved>,
    /// [history, losses] loss values by step slot.
    ring: Vec<f32>,
}

pub struct NativeTape {
    pub tape: Tape,
    pub mode: Mode,
    needs: Vec<bool>,
    /// The trainable live parameters the tape reads.
    trainable: Vec<ParamId>,
    params: Arc<RwLock<Vec<f32>>>,
    ema: Option<Arc<RwLock<Vec<f32>>>>,
    param_grads: Arc<RwLock<Vec<f32>>>,
    history: usize,
    state: Mutex<State>,
}

impl NativeTape {
    /// Sizes every buffer; `trainable` says which live parameters get gradients (Train mode);
    /// `history` is the number of loss slots kept.
    pub fn compile(
        tape: &Tape,
        store: &ParamStore,
        mode: Mode,
        trainable: &dyn Fn(ParamId) -> bool,
        history: usize,
    ) -> Result<Self, NnError> {
        tape.check_store(store, Executor::Native)?;
        let nodes = tape.nodes();
        let needs = if mode == Mode::Train { tape.gradient_flags(trainable) } else { vec![false; nodes.len()] };
        let mut ids: Vec<ParamId> = nodes.iter().flat_map(|n| n.op.live_params()).filter(|&id| trainable(id)).collect();
        ids.sort_by_key(|id| id.offset);
        ids.dedup();
        let history = history.max(1);
        let state = State {
            vals: nodes.iter().map(|n| vec![0.0; n.len()]).collect(),
            tans: nodes.iter().map(|n| if n.tangent { vec![0.0; n.len()] } else { Vec::new() }).collect(),
            grads: nodes.iter().zip(&needs).map(|(n, &g)| if g { vec![0.0; n.len()] } else { Vec::new() }).collect(),
            saved: vec![Saved::default(); nodes.len()],
            ring: vec![0.0; history * tape.losses().len().max(1)],
        };
        Ok(Self {
            tape: tape.clone(),
            mode,
            needs,
            trainable: ids,
            params: store.params.host().clone(),
            ema: store.ema.as_ref().map(|e| e.host().clone()),
            param_grads: store.grads.host().clone(),
            history,
            state: Mutex::new(state),
        })
    }

    fn state(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn check_input(&self, v: Var, data: &[f32]) -> Result<(), NnError> {
        let node = self.tape.node(v);
        if node.input().is_none() {
            return Err(not_input(&node.label));
        }
        if data.len() != node.len() {
            return Err(NnError::Shape {
                what: "tensor write".into(),
                expected: format!("{} values ({}x{})", node.len(), node.rows, node.cols),
                got: data.len().to_string(),
            });
        }
        Ok(())
    }

    /// Sets the host values of input `v`.
    pub fn write(&self, v: Var, data: &[f32]) -> Result<(), NnError> {
        self.check_input(v, data)?;
        self.state().vals[v.0].copy_from_slice(data);
        Ok(())
    }

    /// Sets the host tangent of input `v` (declared with a tangent).
    pub fn write_tangent(&self, v: Var, data: &[f32]) -> Result<(), NnError> {
        self.check_input(v, data)?;
        if !self.tape.node(v).tangent {
            return Err(NnError::Shape {
                what: format!("tangent of input '{}'", self.tape.node(v).label),
                expected: "an input declared with a tangent".into(),
                got: "none".into(),
            });
        }
        self.state().tans[v.0].copy_from_slice(data);
        Ok(())
    }

    pub fn read(&self, v: Var) -> Vec<f32> {
        self.state().vals[v.0].clone()
    }

    pub fn read_tangent(&self, v: Var) -> Option<Vec<f32>> {
        self.tape.node(v).tangent.then(|| self.state().tans[v.0].clone())
    }

    /// The gradient of `v` after a training step, when it gets one.
    pub fn read_grad(&self, v: Var) -> Option<Vec<f32>> {
        self.needs[v.0].then(|| self.state().grads[v.0].clone())
    }

    /// Runs the tape once (forward; with Eval and Train the losses; with Train the cleared
    /// gradients and the backward); the losses go to ring slot `step % history`.
    pub fn run(&self, step: u64) -> Result<(), NnError> {
        if !profiling() {
            return self.run_timed(step, None);
        }
        let mut times = Vec::new();
        self.run_timed(step, Some(&mut times))?;
        let mut all = PROFILE.lock().unwrap_or_else(|e| e.into_inner());
        for (name, s) in times {
            match all.iter_mut().find(|x| x.0 == name) {
                Some(x) => x.1 += s,
                None => all.push((name, s)),
            }
        }
        Ok(())
    }

    /// One run with the seconds of every op's forward, every loss and every op's backward
    /// pushed to `times` as ("forward NAME" / "loss NAME" / "backward NAME", s): where a native
    /// step goes (`bench mlp --profile`).
    pub fn profile(&self, step: u64) -> Result<Vec<(String, f64)>, NnError> {
        let mut times = Vec::new();
        self.run_timed(step, Some(&mut times))?;
        Ok(times)
    }

    fn run_timed(&self, step: u64, mut times: Option<&mut Vec<(String, f64)>>) -> Result<(), NnError> {
        let timing = times.is_some();
        let mut clock = |what: &str, name: &str, t: Option<std::time::Instant>| {
            if let (Some(v), Some(t)) = (times.as_deref_mut(), t) {
                v.push((format!("{what} {name}"), t.elapsed().as_secs_f64()));
            }
        };
        let start = |on: bool| on.then(std::time::Instant::now);
        let mut guard = self.state();
        let st = &mut *guard;
        let params = host_read(&self.params);
        let ema_guard = self.ema.as_ref().map(|e| host_read(e));
        let ema: &[f32] = ema_guard.as_deref().map_or(&params, |e| e.as_slice());
        let nodes = self.tape.nodes();
        for (i, node) in nodes.iter().enumerate() {
            if node.input().is_some() {
                continue;
            }
            let (vals_before, vals_rest) = st.vals.split_at_mut(i);
            let (tans_before, tans_rest) = st.tans.split_at_mut(i);
            let cx = NativeForward { node, nodes, vals: vals_before, tans: tans_before, params: &params, ema };
            let tangent = if node.tangent { Some(tans_rest[0].as_mut_slice()) } else { None };
            let out = NativeOut { value: &mut vals_rest[0], tangent, saved: &mut st.saved[i] };
            let t = start(timing);
            node.op.native_forward(&cx, out)?;
            clock("forward", node.op.name(), t);
        }
        if self.mode == Mode::Forward {
            return Ok(());
        }
        let train = self.mode == Mode::Train;
        if train {
            for g in &mut st.grads {
                g.fill(0.0);
            }
        }
        let nl = self.tape.losses().len();
        let slot = (step % self.history as u64) as usize;
        for (li, l) in self.tape.losses().iter().enumerate() {
            let t = start(timing);
            let (value, grad) = l.kind.native(&self.tape, &st.vals, &st.tans)?;
            clock("loss", &l.name, t);
            st.ring[slot * nl + li] = value;
            let v = l.kind.differentiated();
            if train && self.needs[v.0] {
                let w = l.weight;
                st.grads[v.0].iter_mut().zip(&grad).for_each(|(g, d)| *g += w * d);
            }
        }
        if !train {
            return Ok(());
        }
        let mut pg = host_write(&self.param_grads);
        pg.fill(0.0);
        for i in (0..nodes.len()).rev().filter(|&i| self.needs[i]) {
            let dy = std::mem::take(&mut st.grads[i]);
            let mut cx = NativeBackward {
                node: &nodes[i],
                dy: &dy,
                nodes,
                vals: &st.vals,
                saved: &st.saved[i],
                params: &params,
                ema,
                needs: &self.needs,
                trainable: &self.trainable,
                grads: &mut st.grads,
                param_grads: &mut pg,
            };
            let t = start(timing);
            nodes[i].op.native_backward(&mut cx);
            clock("backward", nodes[i].op.name(), t);
            st.grads[i] = dy;
        }
        Ok(())
    }

    /// Loss values of the runs `steps` (by the step numbers given to `run`), one row of
    /// `losses().len()` values each; runs older than the ring are gone.
    pub fn read_losses(&self, steps: std::ops::Range<u64>) -> Vec<(u64, Vec<f32>)> {
        super::ring_rows(&self.state().ring, self.tape.losses().len(), self.history, steps)
    }
}
