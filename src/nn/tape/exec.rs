//! A compiled tape on either executor: the GPU's ([`GpuTape`]) or the native one
//! ([`NativeTape`]), chosen by where the store's parameters live. Model and training code
//! hold a [`Compiled`] and never name an executor: write inputs, submit, read values.
//!
//! Errors follow the GPU's rule: a submit does not report; the first error of a native run is
//! kept and returned by the next read.

use std::sync::Mutex;
use std::sync::atomic::{AtomicU64, Ordering};

/// Nanoseconds spent in compiled tapes' runs (native) or submits (GPU), summed over the process:
/// `bench plan` reads it to say which share of planning the networks take.
static RUN_NANOS: AtomicU64 = AtomicU64::new(0);

/// Seconds spent in tape runs so far (see [`RUN_NANOS`]).
pub fn run_seconds() -> f64 {
    RUN_NANOS.load(Ordering::Relaxed) as f64 * 1e-9
}

use super::Tape;
use super::Var;
use super::gpu::{GpuTape, Mode};
use super::native::NativeTape;
use crate::nn::{Executor, Nn, NnError, ParamId, ParamStore};

pub enum Compiled {
    Gpu(GpuTape),
    Native { tape: NativeTape, error: Mutex<Option<NnError>> },
}

impl Compiled {
    /// Compiles `tape` for the executor of `store` (wgpu for a device store, native for a host
    /// one); `trainable` and `history` as [`GpuTape::compile`].
    pub fn compile(
        nn: &Nn,
        tape: &Tape,
        store: &ParamStore,
        mode: Mode,
        trainable: &dyn Fn(ParamId) -> bool,
        history: usize,
    ) -> Result<Self, NnError> {
        Ok(match store.executor() {
            Executor::Wgpu => Compiled::Gpu(GpuTape::compile(nn, tape, store, mode, trainable, history)?),
            Executor::Native => Compiled::Native {
                tape: NativeTape::compile(tape, store, mode, trainable, history)?,
                error: Mutex::new(None),
            },
        })
    }

    /// Compiles for inference (no gradients, one loss slot).
    pub fn forward(nn: &Nn, tape: &Tape, store: &ParamStore) -> Result<Self, NnError> {
        Self::compile(nn, tape, store, Mode::Forward, &|_| false, 1)
    }

    pub fn tape(&self) -> &Tape {
        match self {
            Compiled::Gpu(g) => &g.tape,
            Compiled::Native { tape, .. } => &tape.tape,
        }
    }

    /// The GPU tape (profiling and benchmarks time its dispatches).
    pub fn gpu(&self) -> Option<&GpuTape> {
        match self {
            Compiled::Gpu(g) => Some(g),
            Compiled::Native { .. } => None,
        }
    }

    pub fn executor(&self) -> Executor {
        match self {
            Compiled::Gpu(_) => Executor::Wgpu,
            Compiled::Native { .. } => Executor::Native,
        }
    }

    /// The first error of a native run since the last read, if any.
    fn pending(&self) -> Result<(), NnError> {
        match self {
            Compiled::Gpu(_) => Ok(()),
            Compiled::Native { error, .. } => match error.lock().unwrap_or_else(|e| e.into_inner()).take() {
                Some(e) => Err(e),
                None => Ok(()),
            },
        }
    }

    /// Queues (GPU) or sets (native) the host values of input `v`.
    pub fn write(&self, nn: &Nn, v: Var, data: &[f32]) -> Result<(), NnError> {
        match self {
            Compiled::Gpu(g) => g.write(nn, v, data),
            Compiled::Native { tape, .. } => tape.write(v, data),
        }
    }

    /// The host tangent of input `v` (declared with a tangent).
    pub fn write_tangent(&self, nn: &Nn, v: Var, data: &[f32]) -> Result<(), NnError> {
        match self {
            Compiled::Gpu(g) => g.write_tangent(nn, v, data),
            Compiled::Native { tape, .. } => tape.write_tangent(v, data),
        }
    }

    /// One run (inference, validation or a training step without the optimizer); losses go to
    /// slot `step % history`. The GPU's does not wait; the native one runs now.
    pub fn submit(&self, nn: &Nn, step: u64) {
        let t = std::time::Instant::now();
        self.submit_untimed(nn, step);
        RUN_NANOS.fetch_add(t.elapsed().as_nanos() as u64, Ordering::Relaxed);
    }

    fn submit_untimed(&self, nn: &Nn, step: u64) {
        match self {
            Compiled::Gpu(g) => g.submit(nn, step),
            Compiled::Native { tape, error } => {
                if let Err(e) = tape.run(step) {
                    error.lock().unwrap_or_else(|e| e.into_inner()).get_or_insert(e);
                }
            }
        }
    }

    pub fn read(&self, nn: &Nn, v: Var) -> Result<Vec<f32>, NnError> {
        self.pending()?;
        match self {
            Compiled::Gpu(g) => g.read(nn, v),
            Compiled::Native { tape, .. } => Ok(tape.read(v)),
        }
    }

    pub fn read_tangent(&self, nn: &Nn, v: Var) -> Result<Option<Vec<f32>>, NnError> {
        self.pending()?;
        match self {
            Compiled::Gpu(g) => g.read_tangent(nn, v),
            Compiled::Native { tape, .. } => Ok(tape.read_tangent(v)),
        }
    }

    /// The gradient of `v` after a training run, when it gets one.
    pub fn read_grad(&self, nn: &Nn, v: Var) -> Result<Option<Vec<f32>>, NnError> {
        self.pending()?;
        match self {
            Compiled::Gpu(g) => g.read_grad(nn, v),
            Compiled::Native { tape, .. } => Ok(tape.read_grad(v)),
        }
    }

    /// Loss values of the runs `steps`, one row of `losses().len()` values each.
    pub fn read_losses(&self, nn: &Nn, steps: std::ops::Range<u64>) -> Result<Vec<(u64, Vec<f32>)>, NnError> {
        self.pending()?;
        match self {
            Compiled::Gpu(g) => g.read_losses(nn, steps),
            Compiled::Native { tape, .. } => Ok(tape.read_losses(steps)),
        }
    }

    /// Dispatches per run (forward, backward) on the GPU; (0, 0) on the native executor.
    pub fn dispatches(&self) -> (usize, usize) {
        self.gpu().map_or((0, 0), GpuTape::dispatches)
    }
}
