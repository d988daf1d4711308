//! A training step on the tape: the compiled tape (clear gradients, forward with tangents, loss
//! kernels, backward) and the optimizer (global norm, AdamW per group, EMA). On the GPU both
//! are one command buffer per update and losses stay on the device in a ring of `history`
//! slots until read; on the native executor the step runs at once on the host store.

use std::sync::Mutex;

use super::optim::{NativeOptimizer, OptimConfig, Optimizer};
use super::tape::Tape;
use super::tape::exec::Compiled;
use super::tape::gpu::Mode;
use super::{Executor, Nn, NnError, ParamStore, Program};

enum Update {
    Gpu { optim: Optimizer, prog: Program },
    Native(Mutex<NativeOptimizer>),
}

pub struct Trainer {
    pub tape: Compiled,
    update: Update,
    /// Updates done so far; the next submit is update `step + 1`.
    pub step: u64,
}

impl Trainer {
    /// Compiles `tape` for training against `store` (on its executor) with `cfg`'s groups
    /// (frozen groups get no gradients). Groups with an EMA decay need `store.enable_ema` first.
    pub fn new(nn: &Nn, tape: &Tape, store: &ParamStore, cfg: OptimConfig, history: usize) -> Result<Self, NnError> {
        let trainable = |id| cfg.trainable(store, id);
        let tape = Compiled::compile(nn, tape, store, Mode::Train, &trainable, history)?;
        let update = match store.executor() {
            Executor::Wgpu => {
                let mut prog = Program::new();
                let optim = Optimizer::record(nn, &mut prog, store, cfg)?;
                Update::Gpu { optim, prog }
            }
            Executor::Native => Update::Native(Mutex::new(NativeOptimizer::new(store, cfg)?)),
        };
        Ok(Self { tape, update, step: 0 })
    }

    /// Update `step + 1` at base rate `lr` (inputs written beforehand): on the GPU one command
    /// buffer, not waited for; on the native executor the whole step, now.
    pub fn submit(&mut self, nn: &Nn, lr: f32) {
        match (&self.update, &self.tape) {
            (Update::Gpu { optim, prog }, Compiled::Gpu(g)) => {
                optim.set_step(nn, self.step + 1, lr);
                let mut enc =
                    nn.ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("train step") });
                g.encode(nn, &mut enc, self.step);
                prog.encode(&mut enc);
                nn.ctx.queue.submit([enc.finish()]);
            }
            (Update::Native(optim), tape) => {
                tape.submit(nn, self.step);
                optim.lock().unwrap_or_else(|e| e.into_inner()).step(self.step + 1, lr);
            }
            (Update::Gpu { .. }, Compiled::Native { .. }) => unreachable!("one store, one executor"),
        }
        self.step += 1;
    }

    /// On the native executor, one update with the seconds of every op's forward, every loss,
    /// every op's backward and the optimizer (None on the GPU, whose dispatches `programs` time).
    pub fn native_profile(&mut self, lr: f32) -> Result<Option<Vec<(String, f64)>>, NnError> {
        let (Update::Native(optim), Compiled::Native { tape, .. }) = (&self.update, &self.tape) else {
            return Ok(None);
        };
        let mut times = tape.profile(self.step)?;
        let t = std::time::Instant::now();
        optim.lock().unwrap_or_else(|e| e.into_inner()).step(self.step + 1, lr);
        times.push(("optimizer adamw+ema".into(), t.elapsed().as_secs_f64()));
        self.step += 1;
        Ok(Some(times))
    }

    /// Loss rows of the last min(step, history) updates, oldest first, as (update number,
    /// values in tape loss order); a non-finite value is an error naming the loss and update.
    pub fn read_losses(&self, nn: &Nn) -> Result<Vec<(u64, Vec<f32>)>, NnError> {
        let rows = self.tape.read_losses(nn, 0..self.step)?;
        let names: Vec<&str> = self.tape.tape().losses().iter().map(|l| l.name.as_str()).collect();
        let mut out = Vec::with_capacity(rows.len());
        for (s, v) in rows {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(NnError::NonFinite { what: format!("loss {}", names[i]), step: s + 1 });
            }
            out.push((s + 1, v));
        }
        let g = match &self.update {
            Update::Gpu { optim, .. } => optim.gnorm2.read(&nn.ctx)?[0],
            Update::Native(o) => o.lock().unwrap_or_else(|e| e.into_inner()).gnorm2,
        };
        if !g.is_finite() {
            return Err(NnError::NonFinite { what: "gradient norm".into(), step: self.step });
        }
        Ok(out)
    }

    /// The step's programs in order on the GPU: tape forward, tape backward, optimizer (one
    /// command buffer); None on the native executor.
    pub fn programs(&self) -> Option<[&Program; 3]> {
        match (&self.update, self.tape.gpu()) {
            (Update::Gpu { prog, .. }, Some(g)) => {
                let [f, b] = g.programs();
                Some([f, b, prog])
            }
            _ => None,
        }
    }

    /// Dispatches per update (tape forward, tape backward); (0, 0) on the native executor.
    pub fn dispatches(&self) -> (usize, usize) {
        self.tape.dispatches()
    }
}
