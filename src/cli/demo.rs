//! `feasibleflow demo`: the main job on the embedded default, with no data files: generate a
//! synthetic set, label the paper's queries around every expert trajectory, render the fields;
//! then train a small planner on other generated scenes, plan the set with it, score it beside
//! log replay, constant velocity and PDM-Closed (the paper's table), and draw its predicted
//! fields beside the exact ones for a few scenes.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use super::plan::{PlanArgs, Select, means, plan_all};
use super::render_model::{PlannedOptions, PlannedRenderer, render_planned};
use super::{CliResult, Fail, GpuArgs, progress};
use crate::eval::batch::constant_velocity_plan;
use crate::eval::slate::score_slates_with;
use crate::feasibility::gpu::ClearanceKernel;
use crate::feasibility::labeler::Labeler;
use crate::feasibility::{NUM_CLASSES, Query, class_of, queries};
use crate::gpu::GpuContext;
use crate::model::Model;
use crate::model::config::Config;
use crate::model::plan::PlanOptions;
use crate::nn::Nn;
use crate::render::View;
use crate::render::bulk::{RenderOptions, render_set};
use crate::scene::{Sample, SceneReader, SceneWriter, synth};
use crate::train::{self, Event};
use crate::util::AtomicFile;
use crate::util::output::OutputDir;

/// What a demo directory holds.
const OUTPUTS: [&str; 6] = ["scenes.mcap", "labels.csv", "fields", "model", "planned", "table.md"];
/// Scenes drawn with the planner's predicted field.
const PLANNED_PICTURES: usize = 4;

/// Generate a synthetic scene set, label the nine-pose queries around each expert pose
/// (the decoder's supervision), and render every scene's feasibility field as a strip of the
/// eight plan steps. Then train a small planner on --train-scenes other generated scenes
/// (seed + 1), plan the set with it (one step, imitation selection) and print the PDM score
/// table of the planner beside log replay, constant velocity and PDM-Closed on the same scenes.
/// Writes OUT/scenes.mcap, OUT/labels.csv, OUT/fields/*.png, OUT/model/ (the training run:
/// checkpoint, config.toml, metrics.csv, losses.png), OUT/planned/*.png (the predicted field
/// under the exact one with the candidates, for the first scenes) and OUT/table.md, all into a
/// fresh directory that replaces OUT when the run succeeds.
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
    /// Generated scenes to train the planner on (0: skip training, planning and the table).
    #[arg(long, default_value_t = 800)]
    pub train_scenes: u64,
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

    let mut labeler = Labeler::gpu(&ctx);
    let mut rows: Vec<(usize, Query)> = Vec::new();
    let mut out = Vec::new();
    for (k, s) in SceneReader::open(&set)?.enumerate() {
        let s = s?;
        let base = rows.len();
        let qs: Vec<(usize, Query)> = s
            .expert_plan()
            .iter()
            .enumerate()
            .flat_map(|(i, p)| queries::around(*p).map(move |q| (i + 1, q)))
            .enumerate()
            .map(|(j, (step, q))| {
                (
                    base + j,
                    Query {
                        scene: k as u32,
                        step: step as u8,
                        x: q.x as f32,
                        y: q.y as f32,
                        heading: q.heading as f32,
                    },
                )
            })
            .collect();
        out.resize(base + qs.len(), 0.0);
        rows.extend(qs.iter().copied());
        labeler.push(&s, qs, &mut out)?;
    }
    labeler.flush(&mut out)?;
    let mut hist = [0usize; NUM_CLASSES];
    let mut f = AtomicFile::create(dir.path().join("labels.csv"))?;
    writeln!(f, "scene,step,x,y,heading,clearance,class")?;
    for ((_, q), d) in rows.iter().zip(&out) {
        hist[class_of(*d) as usize] += 1;
        writeln!(f, "{},{},{},{},{},{:.6},{}", q.scene, q.step, q.x, q.y, q.heading, d, class_of(*d))?;
    }
    f.commit()?;
    eprintln!("labelled {} expert-neighbourhood queries; classes 0..4: {hist:?}", rows.len());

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
    if let Some(cfg) = &cfg {
        planner(args, cfg, ctx, dir.path(), &set)?;
        written.extend(["model/", "planned/", "table.md"]);
    }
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

/// Trains on generated scenes of seed + 1, plans the demo's set, prints and writes the table,
/// and draws the first scenes' predicted fields.
fn planner(args: &Args, cfg: &Config, ctx: GpuContext, dir: &Path, set: &Path) -> Result<(), Fail> {
    let train_seed = args.seed.wrapping_add(1);
    let started = Instant::now();
    let train_set: Vec<Sample> = (0..args.train_scenes).map(|i| synth::generate(train_seed, i)).collect();
    eprintln!("generated {} training scenes (seed {train_seed})", train_set.len());
    let run = dir.join("model");
    std::fs::create_dir(&run).map_err(|e| crate::fail!("cannot create {}: {e}", run.display()))?;
    crate::train::run_dir::write_atomic(&crate::train::RunDir::new(&run).config(), cfg.to_toml().as_bytes())?;
    let nn = Nn::new(ctx);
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
    let summary = train::run(&nn, &train_set, cfg, &run, false, None, &mut on)?;
    bar.finish_and_clear();
    eprintln!("trained {} steps in {:.1} s", summary.steps, summary.seconds);
    drop(train_set);

    let (model, _) = Model::load(&nn, &crate::train::RunDir::new(&run).checkpoint(), Some(cfg))?;
    let samples = crate::scene::io::read_all(set)?;
    let plan_args = PlanArgs {
        gpu: args.gpu.clone(),
        model: run.clone(),
        scenes: set.to_path_buf(),
        steps: 1,
        source_mean: false,
        seed: args.seed,
        select: Select::Imitation,
        batch: 64,
        threads: 0,
    };
    let planned = plan_all(&nn, &model, samples, &plan_args)?;
    let refs: Vec<&Sample> = planned.samples.iter().collect();
    // Per scene: the planner's pick, log replay, constant velocity, PDM-Closed.
    let scores = score_slates_with(&refs, 0, |i, scorer| {
        let c = &planned.candidates[i];
        vec![
            c.plans[planned.chosen[i]],
            refs[i].expert_plan(),
            constant_velocity_plan(&scorer.scene),
            scorer.reference.plan,
        ]
    })?;
    let name = format!("FeasibleFlow {} ({} preset)", cfg.variant.name(), cfg.preset);
    let rows: Vec<(String, [f64; 6])> = [name.as_str(), "log replay", "constant velocity", "PDM-Closed"]
        .iter()
        .enumerate()
        .map(|(k, n)| (n.to_string(), means(&scores.iter().map(|s| s[k]).collect::<Vec<_>>())))
        .collect();
    let table = table_text(&rows, scores.len(), args, cfg, summary.steps);
    print!("{table}");
    let path = dir.join("table.md");
    let mut f = AtomicFile::create(&path).map_err(|e| crate::fail!("{}: {e}", path.display()))?;
    f.write_all(table.as_bytes()).and_then(|_| f.commit()).map_err(|e| crate::fail!("{}: {e}", path.display()))?;
    eprintln!("planned and scored {} scenes", scores.len());

    let pictures = dir.join("planned");
    std::fs::create_dir(&pictures).map_err(|e| crate::fail!("cannot create {}: {e}", pictures.display()))?;
    let opts = PlannedOptions {
        steps: (1..=8).collect(),
        view: View::new(256, 64.0),
        lane_heading: false,
        strip: true,
        out_dir: pictures,
        first_index: 0,
        plan: PlanOptions { steps: 1, source_mean: false, seed: args.seed },
    };
    let mut renderer = PlannedRenderer::new(&nn, &model, &opts)?;
    let first: Vec<Result<Sample, Fail>> = planned.samples.into_iter().take(PLANNED_PICTURES).map(Ok).collect();
    let stats = render_planned(&mut renderer, first.into_iter(), None, |_| {})?;
    eprintln!(
        "rendered {} planned strips (predicted field under the exact one); planner part {:.1} s",
        stats.images,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

/// The paper's table (x100, NAVSIM v1.1 PDM score) as Markdown.
fn table_text(rows: &[(String, [f64; 6])], scenes: usize, args: &Args, cfg: &Config, steps: u64) -> String {
    let mut t = format!(
        "PDM score on {scenes} generated scenes (seed {}), the planner trained on {} others (seed {}, {} preset, {steps} steps); NAVSIM v1.1, x100\n\n",
        args.seed,
        args.train_scenes,
        args.seed.wrapping_add(1),
        cfg.preset
    );
    let w = rows.iter().map(|r| r.0.len()).max().unwrap_or(0).max(7);
    t += &format!("| {:w$} |    NC |   DAC |   TTC | Comf. |    EP |  PDMS |\n", "planner");
    t += &format!("|{}|-------|-------|-------|-------|-------|-------|\n", "-".repeat(w + 2));
    for (name, m) in rows {
        t += &format!(
            "| {name:w$} | {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} | {:>5.1} |\n",
            m[0], m[1], m[2], m[3], m[4], m[5]
        );
    }
    t
}
