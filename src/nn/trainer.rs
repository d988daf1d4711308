//! A training step on the tape: the compiled tape (clear gradients, forward with tangents, loss
//! kernels, backward) and the optimizer (global norm, AdamW per group, EMA) in one command
//! buffer per update. Losses stay on the device in a ring of `history` slots until read.

use super::optim::{OptimConfig, Optimizer};
use super::tape::Tape;
use super::tape::gpu::{GpuTape, Mode};
use super::{Nn, NnError, ParamStore, Program};

pub struct Trainer {
    pub tape: GpuTape,
    pub optim: Optimizer,
    opt_prog: Program,
    /// Updates done so far; the next submit is update `step + 1`.
    pub step: u64,
}

impl Trainer {
    /// Compiles `tape` for training against `store` with `cfg`'s groups (frozen groups get no
    /// gradients). Groups with an EMA decay need `store.enable_ema` first.
    pub fn new(nn: &Nn, tape: &Tape, store: &ParamStore, cfg: OptimConfig, history: usize) -> Result<Self, NnError> {
        let trainable = |id| cfg.trainable(store, id);
        let tape = GpuTape::compile(nn, tape, store, Mode::Train, &trainable, history)?;
        let mut opt_prog = Program::new();
        let optim = Optimizer::record(nn, &mut opt_prog, store, cfg)?;
        Ok(Self { tape, optim, opt_prog, step: 0 })
    }

    /// Submits update `step + 1` at base rate `lr` as one command buffer (inputs written
    /// beforehand); does not wait.
    pub fn submit(&mut self, nn: &Nn, lr: f32) {
        self.optim.set_step(nn, self.step + 1, lr);
        let mut enc =
            nn.ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("train step") });
        self.tape.encode(nn, &mut enc, self.step);
        self.opt_prog.encode(&mut enc);
        nn.ctx.queue.submit([enc.finish()]);
        self.step += 1;
    }

    /// Loss rows of the last min(step, history) updates, oldest first, as (update number,
    /// values in tape loss order); a non-finite value is an error naming the loss and update.
    pub fn read_losses(&self, nn: &Nn) -> Result<Vec<(u64, Vec<f32>)>, NnError> {
        let rows = self.tape.read_losses(nn, 0..self.step)?;
        let names: Vec<&str> = self.tape.tape.losses().iter().map(|l| l.name.as_str()).collect();
        let mut out = Vec::with_capacity(rows.len());
        for (s, v) in rows {
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(NnError::NonFinite { what: format!("loss {}", names[i]), step: s + 1 });
            }
            out.push((s + 1, v));
        }
        let g = self.optim.gnorm2.read(&nn.ctx)?;
        if !g[0].is_finite() {
            return Err(NnError::NonFinite { what: "gradient norm".into(), step: self.step });
        }
        Ok(out)
    }

    /// The step's programs in order: tape forward, tape backward, optimizer (one command buffer).
    pub fn programs(&self) -> [&Program; 3] {
        let [f, b] = self.tape.programs();
        [f, b, &self.opt_prog]
    }

    /// Dispatches per update (tape forward, tape backward).
    pub fn dispatches(&self) -> (usize, usize) {
        self.tape.dispatches()
    }
}
