//! The one training loop: epochs over a shuffled training split, a log row every few steps,
//! a validation and an atomic checkpoint at every epoch end, and exact resumption from such a
//! checkpoint. What one step does is the `Step`'s: supervised training (`supervised`) and
//! Pareto-ReinFlow (`post`) are its two implementations.

use std::time::Instant;

use super::data::salt;
use super::error::TrainError;
use super::metrics::Log;
use super::report::{Event, Summary, Validation, validate};
use super::run_dir::RunDir;
use crate::model::Model;
use crate::model::runtime::Progress;
use crate::model::select::{SelectOptions, Selection};
use crate::nn::Nn;
use crate::scene::Sample;
use crate::util::Rng;

/// One kind of training, as the loop drives it.
pub trait Step {
    /// The model the steps update: validated and saved by the loop.
    fn model(&self) -> &Model;
    /// Optimizer steps taken so far (the checkpoint's step).
    fn position(&self) -> u64;
    /// The columns of metrics.csv this step reports (the loop adds "total").
    fn columns(&self) -> Vec<String>;
    /// losses.png's title and whether its y axis is logarithmic.
    fn plot(&self) -> (&'static str, bool) {
        ("training losses", true)
    }
    /// The epoch's data, before its first step.
    fn begin_epoch(&mut self, _nn: &Nn, _epoch: u64, _events: &mut dyn FnMut(Event)) -> Result<(), TrainError> {
        Ok(())
    }
    /// One update on the training scenes `batch` (indices into the training split); returns
    /// the learning rate it used.
    fn step(&mut self, nn: &Nn, epoch: u64, batch: &[usize], events: &mut dyn FnMut(Event)) -> Result<f32, TrainError>;
    /// Diagnostics measured after the epoch's validation (`probe.csv`), if the step has any.
    fn probe(&mut self, _nn: &Nn) -> Result<Option<Vec<(String, f64)>>, TrainError> {
        Ok(None)
    }
    /// The means since step `since` of `columns()`, then "total": a row of metrics.csv.
    fn report(&mut self, nn: &Nn, since: u64) -> Result<Vec<(String, f32)>, TrainError>;
}

/// What the loop needs besides the step: the data, the run and its schedule.
pub struct Schedule<'a> {
    pub train: &'a [Sample],
    pub val: &'a [Sample],
    /// Scenes per step.
    pub batch: usize,
    pub epochs: u64,
    pub log_every: u64,
    /// Seed of the epoch's shuffle (`Rng::stream(order_seed, epoch)`).
    pub order_seed: u64,
    /// The run's seed (validation's sources come from it).
    pub seed: u64,
    /// Where the run started from (step 0, or the checkpoint resumed).
    pub progress: Progress,
    pub resume: bool,
    /// Stop after this epoch (a later resume goes on as if it had not).
    pub stop_after: Option<u64>,
    pub started: Instant,
}

/// Runs `step` for the epochs of `s` that are left, into `run`.
pub fn run(
    nn: &Nn,
    step: &mut dyn Step,
    s: Schedule,
    run: &RunDir,
    events: &mut dyn FnMut(Event),
) -> Result<Summary, TrainError> {
    let steps_per_epoch = (s.train.len() / s.batch) as u64;
    let total = steps_per_epoch * s.epochs;
    let first = s.progress.step;
    if first % steps_per_epoch != 0 || first > total {
        return Err(TrainError::NotAtEpochBoundary(first));
    }
    let variant = step.model().cfg().variant;
    let selection = Selection::new(nn, step.model(), SelectOptions::of(variant, s.seed ^ salt::VALIDATION, s.batch))?;
    let (title, log_y) = step.plot();
    let mut log = Log::open(run, s.resume, step.columns())?.plot_as(title, log_y);
    events(Event::Start {
        train: s.train.len(),
        val: s.val.len(),
        steps_per_epoch,
        total_steps: total,
        first_step: first,
    });
    let mut last = Validation::default();
    let mut probes = if s.resume { read_probes(run, first / steps_per_epoch)? } else { String::new() };
    let end = s.stop_after.map_or(s.epochs, |e| e.min(s.epochs));
    for epoch in first / steps_per_epoch..end {
        step.begin_epoch(nn, epoch, events)?;
        let mut order: Vec<usize> = (0..s.train.len()).collect();
        let mut orng = Rng::stream(s.order_seed, epoch);
        for i in (1..order.len()).rev() {
            order.swap(i, orng.below(i + 1));
        }
        let mut since = (step.position(), Instant::now());
        for k in 0..steps_per_epoch as usize {
            let lr = step.step(nn, epoch, &order[k * s.batch..(k + 1) * s.batch], events)?;
            let at = step.position();
            if at % s.log_every == 0 || at % steps_per_epoch == 0 {
                let means = step.report(nn, since.0).map_err(|e| stopped(e, run))?;
                let rate = (at - since.0) as f64 / since.1.elapsed().as_secs_f64().max(1e-9);
                log.step(at, epoch + 1, lr, &means, rate);
                events(Event::Step { step: at, total, losses: &means, steps_per_s: rate });
                since = (at, Instant::now());
            }
        }
        events(Event::Phase("validating"));
        last = validate(nn, step.model(), &selection, s.val)?;
        log.validation(step.position(), epoch + 1, &last);
        events(Event::Epoch { epoch: epoch + 1, validation: &last });
        if let Some(rows) = step.probe(nn)? {
            if probes.is_empty() {
                probes.push_str("epoch,key,value\n");
            }
            for (k, v) in rows {
                probes.push_str(&format!("{},{k},{v}\n", epoch + 1));
            }
            let path = run.probes();
            crate::util::atomic::write_whole(&path, probes.as_bytes()).map_err(TrainError::io(&path))?;
        }
        step.model().save(nn, Progress { step: step.position(), epoch: epoch + 1 }, &run.checkpoint())?;
        log.write(run)?;
    }
    Ok(Summary { first, steps: step.position(), seconds: s.started.elapsed().as_secs_f64(), last })
}

/// The rows of the run's probe.csv up to epoch `upto` (a resumed run rewrites the rest).
fn read_probes(run: &RunDir, upto: u64) -> Result<String, TrainError> {
    let path = run.probes();
    if !path.exists() {
        return Ok(String::new());
    }
    let bytes = crate::util::read_bounded(&path, 64 << 20).map_err(TrainError::io(&path))?;
    let text = String::from_utf8_lossy(&bytes);
    let mut out = String::new();
    for (i, line) in text.lines().enumerate() {
        let keep = i == 0 || line.split(',').next().and_then(|e| e.parse::<u64>().ok()).is_some_and(|e| e <= upto);
        if keep {
            out.push_str(line);
            out.push('\n');
        }
    }
    Ok(out)
}

/// A device failure while reading the losses back: the run stops, its last checkpoint whole.
fn stopped(e: TrainError, run: &RunDir) -> TrainError {
    match e {
        TrainError::Nn(source) => {
            let ckpt = run.checkpoint();
            TrainError::Stopped { source, checkpoint: ckpt.exists().then_some(ckpt) }
        }
        e => e,
    }
}
