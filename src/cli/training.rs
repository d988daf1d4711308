//! What `train` and `posttrain` share: opening the run (scenes, device, config.toml), the
//! progress bar and the handler of the training loop's events.

use std::path::Path;

use super::{CliResult, ExecutorArgs, Fail, GpuArgs};
use crate::model::config::Config;
use crate::nn::Nn;
use crate::scene::Sample;
use crate::train::{Event, RunClaim, RunDir, Summary, TrainError};

/// The run's claim (`RunDir::claim`: this process its one writer), the scenes, the device, and
/// (for a new run) config.toml and the scene set's digest (checked on `--resume`): what a
/// training command does once its options are checked. The claim is held until the command
/// ends; a new run that ends without a checkpoint is removed when it is dropped.
pub fn open_run(
    scenes: &Path,
    gpu: &GpuArgs,
    exec: &ExecutorArgs,
    run: &RunDir,
    resume: bool,
    cfg: &Config,
) -> Result<(Vec<Sample>, Nn, RunClaim), Fail> {
    let claim = run.claim(resume)?;
    let (samples, digest) = run.scenes(scenes, resume)?;
    // The device before the run's files: without one, nothing is written.
    let nn = exec.engine(gpu.context()?)?;
    let notes =
        [crate::train::report::held_out_note(&samples, cfg), resume.then(|| run.other_executor(nn.executor)).flatten()];
    notes.iter().flatten().for_each(|line| eprintln!("{line}"));
    if !resume {
        run.start(&claim, cfg, &digest, scenes)?;
    }
    Ok((samples, nn, claim))
}

/// The end of a training command: a run that trained says what it did (`done` and `unit`:
/// "trained", "steps"), one that was already complete says nothing more.
pub fn finish(run: &RunDir, summary: Result<Summary, TrainError>, done: &str, unit: &str) -> CliResult {
    let summary = summary?;
    if summary.steps > summary.first {
        eprintln!(
            "{done} {} {unit} in {:.1} s; last validation PDMS {:.1}; checkpoint {}",
            summary.steps - summary.first,
            summary.seconds,
            summary.last.pdms,
            run.checkpoint().display()
        );
    }
    Ok(())
}

/// The handler of a training run's events on `bar`: `what` (train scenes, held out, steps per
/// epoch) opens the run, steps are counted in `unit`, `after` follows each validation line.
/// Headless (no terminal) the bar is hidden, so progress goes out as lines: a step line every
/// `plain_interval()` and at the last step.
pub fn events<'a>(
    bar: &'a indicatif::ProgressBar,
    prefix: &'a str,
    what: impl Fn(usize, usize, u64) -> String + 'a,
    unit: &'a str,
    after: &'a str,
) -> impl FnMut(Event) + 'a {
    let mut last_line: Option<std::time::Instant> = None;
    move |e: Event| match e {
        Event::Start { train, val, steps_per_epoch, total_steps, first_step } => {
            bar.set_length(total_steps);
            bar.set_position(first_step);
            bar.set_prefix(prefix.to_owned());
            eprintln!("{}", what(train, val, steps_per_epoch));
            if first_step > 0 {
                let epoch = first_step / steps_per_epoch.max(1);
                let epochs = total_steps / steps_per_epoch.max(1);
                match first_step >= total_steps {
                    true => eprintln!("resuming: the run is complete ({epoch} of {epochs} epochs); nothing to train"),
                    false => eprintln!("resuming after epoch {epoch} of {epochs} (step {first_step} of {total_steps})"),
                }
            }
        }
        Event::Phase(p) => bar.set_message(p.to_owned()),
        Event::Step { step, total, losses, steps_per_s } => {
            bar.set_position(step);
            let l: Vec<String> = losses.iter().map(|(n, v)| format!("{n} {v:.3}")).collect();
            let msg = format!("{} | {steps_per_s:.2} {unit}/s", l.join(" "));
            let due = last_line.is_none_or(|t| t.elapsed() >= super::plain_interval());
            if bar.is_hidden() && (due || step == total) {
                last_line = Some(std::time::Instant::now());
                eprintln!("{} {step}/{total}: {msg}", unit.trim_end_matches('s'));
            }
            bar.set_message(msg);
        }
        Event::Epoch { epoch, validation: v } => {
            let line = format!(
                "epoch {epoch}: validation PDMS {:.1} (NC {:.1} DAC {:.1} TTC {:.1} Comf {:.1} EP {:.1}) on {} scenes{after}",
                v.pdms, v.nc, v.dac, v.ttc, v.comfort, v.ep, v.scenes
            );
            if bar.is_hidden() { eprintln!("{line}") } else { bar.println(line) }
        }
    }
}
