//! `feasibleflow train`: supervised training of the planner on a scene set.

use std::path::{Path, PathBuf};

use super::{CliResult, Fail, GpuArgs};
use crate::fail;
use crate::model::config::{Config, PRESETS, Variant};
use crate::nn::Nn;
use crate::train::{self, Event};

/// Train the FeasibleFlow planner (supervised: field codec, joint MeanFlow, imitation ranker).
///
/// Writes into --out: config.toml (the resolved configuration), checkpoint.safetensors (weights,
/// EMA, optimizer state, action mixture; rewritten atomically after every epoch), metrics.csv
/// (losses every --set train.log_every steps, a validation PDMS on held-out training scenes
/// every epoch) and losses.png. The last `train.val_scenes` scenes of the set (at most a fifth)
/// are held out for the validation. `--resume` continues a run from its last checkpoint exactly
/// as the uninterrupted run would have gone on (on the same adapter).
///
/// Configuration: a preset (`--preset`, default cpu: minutes on a 2-core machine; `paper`:
/// the paper's sizes, for a GPU), then --config FILE (TOML, same keys as config.toml), then
/// every --set key=value (e.g. --set train.epochs=5 --set model.field=64). docs/MODEL.md lists
/// the keys.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(flatten)]
    pub gpu: GpuArgs,
    /// Training scene set (MCAP, from `gen` or `import`).
    #[arg(long, value_name = "FILE")]
    pub scenes: PathBuf,
    /// Run directory (created; must be new or empty unless --resume).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Base preset: tiny, demo, cpu (default) or paper.
    #[arg(long)]
    pub preset: Option<String>,
    /// TOML configuration over the preset.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Override one setting (dotted key = TOML value); repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Ablation variant: m0 (no field), static (field as a static condition), m1 (joint, the
    /// default), m2 (m1 with the outcome ranker for ARR; m3 is m2 post-trained by `posttrain`).
    #[arg(long)]
    pub variant: Option<Variant>,
    /// Seed of the initialisation, the mixture and every draw.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Continue the run in --out from its last checkpoint (its config.toml is used).
    #[arg(long)]
    pub resume: bool,
    /// Stop after this epoch (for time-limited jobs: a later --resume goes on exactly as the
    /// uninterrupted run would).
    #[arg(long, value_name = "EPOCH")]
    pub stop_after: Option<u64>,
}

pub const CONFIG_FILE: &str = "config.toml";

/// The configuration of the arguments (preset, file, sets, then --variant and --seed).
pub fn resolve(
    preset: Option<&str>,
    config: Option<&Path>,
    sets: &[String],
    variant: Option<Variant>,
    seed: Option<u64>,
) -> Result<Config, Fail> {
    let text = match config {
        Some(p) => Some(std::fs::read_to_string(p).map_err(|e| fail!("{}: {e}", p.display()))?),
        None => None,
    };
    let mut sets = sets.to_vec();
    if let Some(v) = variant {
        sets.push(format!("variant=\"{}\"", v.name()));
    }
    if let Some(s) = seed {
        sets.push(format!("seed={s}"));
    }
    Config::resolve(preset, text.as_deref(), &sets).map_err(Fail)
}

pub fn run(a: &Args) -> CliResult {
    if let Some(p) = &a.preset {
        if !PRESETS.contains(&p.as_str()) {
            return Err(fail!("unknown preset '{p}' ({})", PRESETS.join(", ")));
        }
    }
    let cfg = if a.resume {
        let path = a.out.join(CONFIG_FILE);
        let text = std::fs::read_to_string(&path).map_err(|e| fail!("--resume: {}: {e}", path.display()))?;
        let own = Config::resolve(None, Some(&text), &[]).map_err(|e| fail!("{}: {e}", path.display()))?;
        let asked =
            a.preset.is_some() || a.config.is_some() || !a.sets.is_empty() || a.variant.is_some() || a.seed.is_some();
        if asked {
            let cfg =
                resolve(a.preset.as_deref().or(Some(&own.preset)), a.config.as_deref(), &a.sets, a.variant, a.seed)?;
            if cfg != own {
                return Err(fail!("--resume uses the run's own {}; the options given would change it", path.display()));
            }
        }
        if !train::checkpoint_path(&a.out).exists() {
            return Err(fail!("--resume: {} has no checkpoint yet", a.out.display()));
        }
        own
    } else {
        let cfg = resolve(a.preset.as_deref(), a.config.as_deref(), &a.sets, a.variant, a.seed)?;
        if a.out.is_file() {
            return Err(fail!("--out {} is a file, not a run directory", a.out.display()));
        }
        if a.out.is_dir() && std::fs::read_dir(&a.out).map_err(|e| fail!("{}: {e}", a.out.display()))?.next().is_some()
        {
            return Err(fail!(
                "{} is not empty (use --resume to continue the run there, or another --out)",
                a.out.display()
            ));
        }
        cfg
    };
    let (samples, nn) = open_run(&a.scenes, &a.gpu, &a.out, a.resume, &cfg)?;
    let bar = training_bar("train");
    let prefix = cfg.variant.name();
    let what = |train: usize, val: usize, steps: u64| {
        format!(
            "training {prefix} on {train} scenes ({val} held out), {} epochs x {steps} steps of {}",
            cfg.train.epochs, cfg.train.batch
        )
    };
    let mut on = events(&bar, prefix, what, "steps", "");
    let summary = train::run(&nn, &samples, &cfg, &a.out, a.resume, a.stop_after, &mut on).map_err(Fail)?;
    bar.finish_and_clear();
    eprintln!(
        "trained {} steps in {:.1} s; last validation PDMS {:.1}; checkpoint {}",
        summary.steps,
        summary.seconds,
        summary.last.pdms,
        train::checkpoint_path(&a.out).display()
    );
    Ok(())
}

/// The scenes, the device, and (for a new run) the run directory with its config.toml: what a
/// training command does once its options are checked.
pub fn open_run(
    scenes: &Path,
    gpu: &GpuArgs,
    out: &Path,
    resume: bool,
    cfg: &Config,
) -> Result<(Vec<crate::scene::Sample>, Nn), Fail> {
    let samples = crate::scene::io::read_all(scenes).map_err(|e| fail!("{}: {e}", scenes.display()))?;
    if samples.is_empty() {
        return Err(fail!("{} holds no scenes", scenes.display()));
    }
    let nn = Nn::new(gpu.context()?);
    if !resume {
        std::fs::create_dir_all(out).map_err(|e| fail!("{}: {e}", out.display()))?;
        write_atomic(&out.join(CONFIG_FILE), cfg.to_toml().as_bytes())?;
    }
    Ok((samples, nn))
}

/// The progress bar of a training command.
pub fn training_bar(name: &str) -> indicatif::ProgressBar {
    let bar = super::bar(1, name);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{prefix} [{bar:30}] {pos}/{len} {msg}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar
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

pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), Fail> {
    use std::io::Write;
    let mut f = crate::util::AtomicFile::create(path).map_err(|e| fail!("{}: {e}", path.display()))?;
    f.write_all(bytes).map_err(|e| fail!("{}: {e}", path.display()))?;
    f.commit().map_err(|e| fail!("{}: {e}", path.display()))
}
