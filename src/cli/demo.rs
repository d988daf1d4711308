//! `feasibleflow demo`: the main job on the embedded default, with no data files: generate a
//! synthetic set, label the paper's queries around every expert trajectory, render the fields;
//! then plan the set with the shipped planner (`model::shipped`) and with a small planner
//! trained here on other generated scenes, score both beside log replay, constant velocity and
//! PDM-Closed (the paper's table), and draw the shipped planner's predicted fields under the
//! exact ones for a few scenes.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::{CliResult, ExecutorArgs, Fail, GpuArgs, progress};
use crate::gpu::GpuContext;
use crate::model::config::Config;
use crate::model::shipped;
use crate::scene::Sample;
use crate::study::demo::{self, Planners};
use crate::train::{Event, RunDir};
use crate::util::output::OutputDir;

/// What a demo directory holds.
const OUTPUTS: [&str; 7] = ["scenes.mcap", "labels.csv", "fields", "model", "planned", "table.md", shipped::FILE];

/// Generate a synthetic scene set, label the nine-pose queries around each expert pose
/// (the decoder's supervision), and render every scene's feasibility field as a strip of the
/// eight plan steps. Then plan the set with the shipped planner (embedded in the program:
/// weights trained on 2,000 generated scenes, docs/RESULTS.md) and with a small planner trained
/// here on --train-scenes other generated scenes (seed + 1), one step from seeded sources, each
/// with its variant's selector, and print the PDM score table of both beside log replay,
/// constant velocity and PDM-Closed on the same scenes. Writes OUT/scenes.mcap, OUT/labels.csv,
/// OUT/fields/*.png, OUT/planner.safetensors (the shipped planner, for `eval --model`),
/// OUT/model/ (the training run: checkpoint, config.toml, metrics.csv, losses.png),
/// OUT/planned/*.png (the shipped planner's predicted field under the exact one with its
/// candidates, for the first scenes) and OUT/table.md, all into a fresh directory that replaces
/// OUT when the run succeeds.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output directory (replaced as a whole on success).
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
    /// Replace OUT even when it holds files that are not a previous demo's.
    #[arg(long)]
    pub force: bool,
    /// Scenes to generate (the set labelled, rendered and planned; the planner never sees them).
    #[arg(long, default_value_t = 48)]
    pub scenes: u64,
    /// Seed of the generated set (scene i depends only on the seed and i); the training scenes
    /// use seed + 1.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Generated scenes to train the small planner on (0: no training; the shipped planner
    /// still plans).
    #[arg(long, default_value_t = 800)]
    pub train_scenes: u64,
    /// Plan with this planner (a run directory, checkpoint or weights file) in place of the
    /// shipped one.
    #[arg(long, value_name = "RUN")]
    pub model: Option<PathBuf>,
    /// Training preset: demo (the default: minutes), tiny (seconds, for tests), cpu or paper.
    #[arg(long, default_value = "demo")]
    pub preset: String,
    #[command(flatten)]
    pub gpu: GpuArgs,
    #[command(flatten)]
    pub exec: ExecutorArgs,
}

pub fn run(args: &Args) -> CliResult {
    if args.scenes == 0 {
        return Err(crate::fail!("--scenes must be at least 1"));
    }
    let cfg = if args.train_scenes > 0 { Some(training_config(args)?) } else { None };
    // The planner file checked before anything is written.
    let given = args.model.as_deref().map(RunDir::planner).transpose()?.map(|(ckpt, _)| ckpt);
    let t = Instant::now();
    // The adapter first: without one, nothing is written.
    let ctx = args.gpu.context()?;
    let dir = OutputDir::create(&args.out, &[], args.force, |n| OUTPUTS.contains(&n))?;
    let say = &mut |line: String| eprintln!("{line}");
    let samples = demo::exact_part(&ctx, dir.path(), args.scenes, args.seed, say)?;
    let mut written: Vec<&str> = vec!["scenes.mcap", "labels.csv", "fields/"];
    if given.is_none() {
        written.push(shipped::FILE);
    }
    if cfg.is_some() {
        written.push("model/");
    }
    planners(args, cfg.as_ref(), given.as_deref(), ctx, dir.path(), &samples)?;
    written.extend(["planned/", "table.md"]);
    dir.commit()?;
    eprintln!(
        "wrote {} ({:.1} s in all)",
        written.iter().map(|n| args.out.join(n).display().to_string()).collect::<Vec<_>>().join(", "),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The preset with the demo's seed, refused before any work when the training set would be too
/// small for it.
fn training_config(args: &Args) -> Result<Config, Fail> {
    let mut cfg = Config::preset(&args.preset).map_err(|e| crate::fail!("--preset: {e}"))?;
    cfg.seed = args.seed;
    let n = args.train_scenes as usize;
    let need = cfg.train.batch.max(cfg.model.modes);
    if n - cfg.train.val_scenes.min(n / 5) < need {
        return Err(crate::fail!(
            "--train-scenes {n}: the {} preset needs at least {need} training scenes besides its validation scenes",
            args.preset
        ));
    }
    Ok(cfg)
}

/// The planner part (`study::demo::planners`): the shipped (or given) planner and, with `cfg`,
/// the small planner trained here; prints the table.
fn planners(
    args: &Args,
    cfg: Option<&Config>,
    given: Option<&Path>,
    ctx: GpuContext,
    dir: &Path,
    samples: &[Sample],
) -> CliResult {
    let nn = args.exec.engine(ctx)?;
    let bar = progress(1, "train");
    let mut on = |e: Event| match e {
        Event::Start { train, val, steps_per_epoch, total_steps, .. } => {
            bar.set_length(total_steps);
            if let Some(c) = cfg {
                let (v, preset, epochs) = (c.variant.name(), &c.preset, c.train.epochs);
                eprintln!(
                    "training {v} ({preset} preset) on {train} scenes ({val} held out), {epochs} epochs x {steps_per_epoch} steps"
                );
            }
        }
        Event::Step { step, .. } => bar.set_position(step),
        Event::Epoch { epoch, validation: v } => {
            bar.suspend(|| eprintln!("epoch {epoch}: validation PDMS {:.1}", v.pdms))
        }
        Event::Phase(_) => {}
    };
    let p = Planners { given, small: cfg.map(|c| (c, args.train_scenes)), seed: args.seed };
    let table = demo::planners(&nn, &p, samples, dir, &mut |line| bar.suspend(|| eprintln!("{line}")), &mut on)?;
    bar.finish_and_clear();
    crate::out!("{table}");
    Ok(())
}
