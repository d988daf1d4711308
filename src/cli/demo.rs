//! `feasibleflow demo`: the main job on the embedded default, with no data files: generate a
//! synthetic set, label the paper's queries around every expert trajectory, render the fields;
//! then plan the set with the shipped planner (`model::shipped`) and with a small planner
//! trained here on other generated scenes, score both beside log replay, constant velocity and
//! PDM-Closed (the paper's table), and draw the shipped planner's predicted fields under the
//! exact ones for a few scenes.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::{CliResult, Fail, GpuArgs, progress};
use crate::feasibility::gpu::ClearanceKernel;
use crate::feasibility::labeler::Labeler;
use crate::feasibility::{NUM_CLASSES, class_of};
use crate::gpu::GpuContext;
use crate::model::Model;
use crate::model::config::Config;
use crate::model::shipped;
use crate::nn::Nn;
use crate::render::View;
use crate::render::bulk::{RenderOptions, render_set};
use crate::scene::{Sample, SceneReader, SceneWriter, synth};
use crate::train::run_dir::write_atomic;
use crate::train::{self, Event, RunDir, demo};
use crate::util::AtomicFile;
use crate::util::output::OutputDir;

/// What a demo directory holds.
const OUTPUTS: [&str; 7] = ["scenes.mcap", "labels.csv", "fields", "model", "planned", "table.md", shipped::FILE];
/// Scenes drawn with the planner's predicted field.
const PLANNED_PICTURES: usize = 4;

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
}

pub fn run(args: &Args) -> CliResult {
    if args.scenes == 0 {
        return Err(crate::fail!("--scenes must be at least 1"));
    }
    let cfg = if args.train_scenes > 0 { Some(training_config(args)?) } else { None };
    let given = args.model.as_ref().map(|m| RunDir::checkpoint_of(m));
    if let Some(m) = &given {
        if !m.is_file() {
            return Err(crate::fail!("--model {}: no planner checkpoint or weights file there", m.display()));
        }
        Model::read_config(m)?;
    }
    let t = Instant::now();
    // The adapter first: without one, nothing is written.
    let ctx = args.gpu.context()?;
    let dir = OutputDir::create(&args.out, &[], args.force, |n| OUTPUTS.contains(&n))?;
    let fields = dir.path().join("fields");
    std::fs::create_dir(&fields).map_err(|e| crate::fail!("cannot create {}: {e}", fields.display()))?;
    let set = dir.path().join("scenes.mcap");
    let meta = [("generator", "feasibleflow demo"), ("seed", &args.seed.to_string())]
        .into_iter()
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect();
    let mut w = SceneWriter::create(&set, &meta)?;
    let bar = progress(args.scenes, "generated");
    for i in 0..args.scenes {
        w.write(&synth::generate(args.seed, i))?;
        bar.inc(1);
    }
    w.finish()?;
    bar.finish_and_clear();
    eprintln!("generated {} scenes", args.scenes);

    let samples: Vec<Sample> = SceneReader::open(&set)?.collect::<Result<_, _>>()?;
    let labels = Labeler::gpu(&ctx).expert_neighbourhoods(&samples)?;
    let mut hist = [0usize; NUM_CLASSES];
    let mut f = AtomicFile::create(dir.path().join("labels.csv"))?;
    writeln!(f, "scene,step,x,y,heading,clearance,class")?;
    for (q, d) in &labels {
        hist[class_of(*d) as usize] += 1;
        writeln!(f, "{},{},{},{},{},{:.6},{}", q.scene, q.step, q.x, q.y, q.heading, d, class_of(*d))?;
    }
    f.commit()?;
    eprintln!("labelled {} expert-neighbourhood queries; classes 0..4: {hist:?}", labels.len());

    let kernel = ClearanceKernel::new(&ctx);
    let opts = RenderOptions {
        steps: (1..=8).collect(),
        view: View::new(256, 64.0),
        lane_heading: false,
        strip: true,
        out_dir: fields,
        first_index: 0,
    };
    let bar = progress(args.scenes, "rendered");
    let stats =
        render_set(&ctx, &kernel, SceneReader::open(&set)?, &opts, |n| bar.inc(n as u64)).map_err(super::Fail)?;
    bar.finish_and_clear();
    eprintln!("rendered {} field strips", stats.images);
    let mut written: Vec<&str> = vec!["scenes.mcap", "labels.csv", "fields/"];
    if given.is_none() {
        written.push(shipped::FILE);
    }
    if cfg.is_some() {
        written.push("model/");
    }
    planners(args, cfg.as_ref(), given.as_deref(), ctx, dir.path(), samples)?;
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

/// Plans the demo's set `samples` with the shipped planner (or `given`) and, with `cfg`, a small
/// planner trained here on generated scenes of seed + 1; prints and writes the table, and draws
/// the first scenes' predicted fields of the shipped planner.
fn planners(
    args: &Args,
    cfg: Option<&Config>,
    given: Option<&Path>,
    ctx: GpuContext,
    dir: &Path,
    samples: Vec<Sample>,
) -> Result<(), Fail> {
    let started = Instant::now();
    let nn = Nn::new(ctx);
    let path = match given {
        Some(p) => p.to_path_buf(),
        None => {
            let p = dir.join(shipped::FILE);
            write_atomic(&p, shipped::BYTES)?;
            p
        }
    };
    let (main, at) = Model::load(&nn, &path, None)?;
    let c = main.cfg();
    let main_name = match given {
        Some(_) => format!("FeasibleFlow {} (--model, {} preset, {} steps)", c.variant.name(), c.preset, at.step),
        None => format!("FeasibleFlow {}, shipped ({} preset, {} steps)", c.variant.name(), c.preset, at.step),
    };
    let mut title = format!(
        "PDM score on {} generated scenes (seed {}); NAVSIM v1.1, x100. {main_name}: {}",
        samples.len(),
        args.seed,
        match given {
            Some(p) => p.display().to_string(),
            None => "trained on `gen --scenes 2000 --seed 1` (assets/planner/README.md)".into(),
        }
    );
    let trained = match cfg {
        Some(cfg) => {
            let (model, steps) = train_small(args, cfg, &nn, dir)?;
            title += &format!(
                "; the small planner trained here on {} other scenes (seed {}, {} preset, {steps} steps)",
                args.train_scenes,
                args.seed.wrapping_add(1),
                cfg.preset
            );
            let name = format!("FeasibleFlow {}, trained here ({} preset)", cfg.variant.name(), cfg.preset);
            Some((name, model))
        }
        None => None,
    };
    let mut rows: Vec<(&str, &Model)> = vec![(main_name.as_str(), &main)];
    if let Some((name, model)) = &trained {
        rows.push((name.as_str(), model));
    }
    let table = demo::table(&nn, &rows, &samples, args.seed, &title)?;
    print!("{table}");
    write_atomic(&dir.join("table.md"), table.as_bytes())?;
    eprintln!("planned and scored {} scenes", samples.len());
    let pictures = dir.join("planned");
    std::fs::create_dir(&pictures).map_err(|e| crate::fail!("cannot create {}: {e}", pictures.display()))?;
    let first = &samples[..samples.len().min(PLANNED_PICTURES)];
    let images = demo::planned_strips(&nn, &main, first, args.seed, &pictures)?;
    eprintln!(
        "rendered {images} planned strips (the {} planner's predicted field under the exact one); planner part {:.1} s",
        if given.is_some() { "given" } else { "shipped" },
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// Trains the small planner on generated scenes of seed + 1 into `dir/model`; it and its steps.
fn train_small(args: &Args, cfg: &Config, nn: &Nn, dir: &Path) -> Result<(Model, u64), Fail> {
    let train_seed = args.seed.wrapping_add(1);
    let train_set: Vec<Sample> = (0..args.train_scenes).map(|i| synth::generate(train_seed, i)).collect();
    eprintln!("generated {} training scenes (seed {train_seed})", train_set.len());
    let run = RunDir::new(dir.join("model"));
    let bar = progress(1, "train");
    let mut on = |e: Event| match e {
        Event::Start { train, val, steps_per_epoch, total_steps, .. } => {
            bar.set_length(total_steps);
            eprintln!(
                "training {} ({} preset) on {train} scenes ({val} held out), {} epochs x {steps_per_epoch} steps",
                cfg.variant.name(),
                cfg.preset,
                cfg.train.epochs
            );
        }
        Event::Step { step, .. } => bar.set_position(step),
        Event::Epoch { epoch, validation: v } => {
            bar.suspend(|| eprintln!("epoch {epoch}: validation PDMS {:.1}", v.pdms))
        }
        Event::Phase(_) => {}
    };
    run.create(cfg)?;
    let summary = train::run(nn, &train_set, cfg, run.path(), false, None, &mut on)?;
    bar.finish_and_clear();
    eprintln!("trained {} steps in {:.1} s", summary.steps, summary.seconds);
    let (model, _) = Model::load(nn, &run.checkpoint(), Some(cfg))?;
    Ok((model, summary.steps))
}
