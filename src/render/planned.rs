//! A trained planner's predicted feasibility field beside the exact one (`render --model`),
//! with its K candidates and the selected plan drawn on both, per scene and step; optionally
//! both fields as `foxglove.Grid` messages and the candidates as a `foxglove.SceneUpdate`
//! beside the scene's own topics.
//!
//! The GPU labels the exact field, plans (one MeanFlow step at (r, t) = (0, 1), imitation
//! selection, as `plan` does) and decodes the one-step field endpoint over the pixel poses for
//! a batch of scenes while a second thread draws, encodes and writes the previous batch.

use std::path::PathBuf;
use std::sync::mpsc;

use super::Canvas;
use super::bulk::{PIXELS_PER_BATCH, RENDER_CAP, RenderStats, file_name, write_index};
use super::field::{self, Field, draw_planned, expected_class, lane_headings, pixel_poses};
use crate::feasibility::SceneGeometry;
use crate::feasibility::gpu::ClearanceKernel;
use crate::feasibility::grid::PackedScenes;
use crate::gpu::GpuError;
use crate::model::Model;
use crate::model::error::ModelError;
use crate::model::field_grid::FieldGrid;
use crate::model::obs::Observation;
use crate::model::plan::{Candidates, PlanOptions};
use crate::model::select::{SelectOptions, Selection, Selector};
use crate::model::tails::tails;
use crate::nn::{Nn, NnError};
use crate::render::bulk::RenderOptions;
use crate::scene::io::{SAMPLE_SPACING_NS, SceneIoError};
use crate::scene::overlay::{ExtraTopic, OverlayWriter};
use crate::scene::{Sample, foxglove};

/// What can stop a planned render: the model, the device, the scene streams or a write.
#[derive(Debug, thiserror::Error)]
pub enum PlannedError {
    #[error(transparent)]
    Model(#[from] ModelError),
    #[error(transparent)]
    Nn(#[from] NnError),
    #[error(transparent)]
    Gpu(#[from] GpuError),
    #[error(transparent)]
    SceneIo(#[from] SceneIoError),
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// A sample the input could not give, or the index that could not be written (their own
    /// messages).
    #[error("{0}")]
    Input(String),
    #[error("image writer panicked")]
    WriterPanicked,
}

/// The exact field: per cell `class` (0..4) and `clearance` (m, saturated a little above 2 m).
pub const EXACT_TOPIC: &str = "/feasibleflow/field/exact";
/// The predicted field: per cell `class` (the expected class E[c]) and `p_feasible` (P(c >= 1)).
pub const PREDICTED_TOPIC: &str = "/feasibleflow/field/predicted";
/// The predicted panel's caption: grey is where the field was not asked (`PREDICTED_REACH_M`).
pub const PREDICTED_CAPTION: &str = "predicted, grey: not predicted";
/// The K candidates and the selected plan.
pub const CANDIDATES_TOPIC: &str = "/feasibleflow/candidates";
/// The grids lie just under the scene's lines (z = 0), the predicted one above the exact one.
const EXACT_Z: f64 = -0.10;
const PREDICTED_Z: f64 = -0.05;
/// Scenes planned per GPU batch, at most.
const MAX_SCENES_PER_BATCH: usize = 64;

/// The topics `--mcap` adds (no predicted field for a model without one).
pub fn extra_topics(has_field: bool) -> Vec<ExtraTopic> {
    let grid = |topic| ExtraTopic { topic, schema: "foxglove.Grid", schema_json: foxglove::GRID_SCHEMA };
    let mut t = vec![grid(EXACT_TOPIC)];
    if has_field {
        t.push(grid(PREDICTED_TOPIC));
    }
    t.push(ExtraTopic {
        topic: CANDIDATES_TOPIC,
        schema: "foxglove.SceneUpdate",
        schema_json: foxglove::SCENE_UPDATE_SCHEMA,
    });
    t
}

/// What `render_planned` draws and writes: the exact field's images (the steps, the view, the
/// folder and the set index of the first sample streamed: file names and the planner's source
/// streams use set indices, so a scene gets the candidates `plan` gives it) and the planning.
#[derive(Clone, Debug)]
pub struct PlannedOptions {
    pub render: RenderOptions,
    pub plan: PlanOptions,
}

/// One scene's planner outputs.
pub struct Planned {
    pub candidates: Candidates,
    pub chosen: usize,
    /// Class probabilities [steps][pixels] of the one-step field endpoint (empty for m0).
    pub predicted: Vec<[f32; 5]>,
}

struct Batch {
    first_index: usize,
    samples: Vec<Sample>,
    clearance: Vec<f32>,
    planned: Vec<Planned>,
}

/// The GPU side: exact fields, candidates and predicted fields of a batch of scenes.
pub struct PlannedRenderer<'a> {
    nn: &'a Nn,
    model: &'a Model,
    kernel: ClearanceKernel,
    selection: Selection,
    grid: Option<FieldGrid>,
    opts: &'a PlannedOptions,
    packed: PackedScenes,
}

impl<'a> PlannedRenderer<'a> {
    /// Scenes per batch for `opts` (about `PIXELS_PER_BATCH` pixels per batch).
    pub fn scenes_per_batch(opts: &PlannedOptions) -> usize {
        let per_scene = (opts.render.view.window.resolution as usize).pow(2) * opts.render.steps.len();
        (PIXELS_PER_BATCH / per_scene.max(1)).clamp(1, MAX_SCENES_PER_BATCH)
    }

    pub fn new(nn: &'a Nn, model: &'a Model, opts: &'a PlannedOptions) -> Result<Self, PlannedError> {
        assert!(
            !opts.render.steps.is_empty() && opts.render.steps.iter().all(|s| (1..=8).contains(s)),
            "plan steps 1..=8"
        );
        let pixels = (opts.render.view.window.resolution as usize).pow(2);
        let grid = match model.cfg().variant.has_field() {
            true => Some(FieldGrid::new(nn, model, opts.render.steps.len(), pixels)?),
            false => None,
        };
        Ok(Self {
            nn,
            model,
            kernel: ClearanceKernel::new(&nn.ctx),
            selection: Selection::new(
                nn,
                model,
                SelectOptions {
                    plan: opts.plan,
                    selector: Selector::of(model.cfg().variant),
                    batch: Self::scenes_per_batch(opts),
                    threads: 0,
                    field_draws: 1,
                },
            )?,
            grid,
            opts,
            packed: PackedScenes::default(),
        })
    }

    /// The planner's outputs for `samples` (at most `scenes_per_batch`), the first at set index
    /// `first_index`.
    pub fn plan(&self, samples: &[Sample], first_index: usize) -> Result<Vec<Planned>, PlannedError> {
        let cfg = &self.model.cfg().obs;
        let obs: Vec<Observation> = samples.iter().map(|s| Observation::new(s, cfg)).collect();
        let scenes: Vec<(&Observation, u64)> = obs.iter().zip(first_index as u64..).collect();
        let (nn, model, sel) = (self.nn, self.model, &self.selection);
        let candidates = sel.slate(nn, model, &scenes, self.opts.plan, &mut |_| {})?;
        let refs: Vec<&Sample> = samples.iter().collect();
        let picks = sel.choose(nn, model, sel.opts.selector, &candidates, &refs)?;
        let view = &self.opts.render.view;
        let mut out = Vec::with_capacity(samples.len());
        for ((s, c), chosen) in samples.iter().zip(candidates).zip(picks.chosen) {
            let predicted = match &self.grid {
                Some(g) => {
                    let headings = self.opts.render.lane_heading.then(|| lane_headings(s, view));
                    g.decode(self.nn, &c.field, &self.opts.render.steps, &pixel_poses(view, headings.as_deref()))?
                }
                None => Vec::new(),
            };
            out.push(Planned { chosen, candidates: c, predicted });
        }
        Ok(out)
    }

    /// Exact clearances of every (scene, step) image of `samples`, image-major.
    fn exact(&mut self, samples: &[Sample]) -> Result<Vec<f32>, PlannedError> {
        let opts = self.opts;
        self.packed.clear();
        let (mut images, mut headings) = (Vec::new(), Vec::new());
        for s in samples {
            let k = self.packed.push(&SceneGeometry::new(s));
            images.extend(opts.render.steps.iter().map(|&st| (k, st)));
            if opts.render.lane_heading {
                headings.extend(lane_headings(s, &opts.render.view));
            }
        }
        let h = opts.render.lane_heading.then_some(&headings[..]);
        Ok(self.kernel.fields(&self.nn.ctx, &self.packed, &images, opts.render.view.window, h, RENDER_CAP)?)
    }
}

/// The images of one scene: per step the exact panel and, for a model with a field, the
/// predicted one beside it; or one strip (exact over predicted).
fn draw_scene(sample: &Sample, clearance: &[f32], p: &Planned, opts: &PlannedOptions) -> Vec<(String, Canvas)> {
    let res = opts.render.view.window.resolution as usize;
    let per = res * res;
    let cands = field::Candidates { plans: &p.candidates.plans, chosen: p.chosen };
    let rows = if p.predicted.is_empty() { 1 } else { 2 };
    let panels: Vec<Vec<Canvas>> = opts
        .render
        .steps
        .iter()
        .enumerate()
        .map(|(j, &step)| {
            let step = step as usize;
            let exact = Field::Exact(&clearance[j * per..(j + 1) * per]);
            let mut v = vec![draw_planned(sample, step, exact, &opts.render.view, cands, "exact")];
            if rows == 2 {
                let pred = Field::Predicted(&p.predicted[j * per..(j + 1) * per]);
                v.push(draw_planned(sample, step, pred, &opts.render.view, cands, PREDICTED_CAPTION));
            }
            v
        })
        .collect();
    if opts.render.strip {
        let mut c = Canvas::new(res * panels.len(), res * rows, [0, 0, 0]);
        for (j, v) in panels.iter().enumerate() {
            for (r, img) in v.iter().enumerate() {
                c.blit(img, j * res, r * res);
            }
        }
        vec![("strip".into(), c)]
    } else {
        panels
            .iter()
            .zip(&opts.render.steps)
            .map(|(v, step)| {
                let mut c = Canvas::new(res * rows, res, [0, 0, 0]);
                for (r, img) in v.iter().enumerate() {
                    c.blit(img, r * res, 0);
                }
                (format!("s{step}"), c)
            })
            .collect()
    }
}

/// Cells of one image bottom row first (a grid's rows run along +y), `fields` values each.
fn grid_cells(res: usize, fields: usize, value: impl Fn(usize, &mut Vec<f32>)) -> Vec<f32> {
    let mut out = Vec::with_capacity(res * res * fields);
    for r in (0..res).rev() {
        for col in 0..res {
            value(r * res + col, &mut out);
        }
    }
    out
}

/// The scene's messages, its candidates and, per step, its grids.
fn write_mcap(
    o: &mut OverlayWriter,
    index: usize,
    sample: &Sample,
    clearance: &[f32],
    p: &Planned,
    opts: &PlannedOptions,
) -> Result<(), PlannedError> {
    let t = o.copy_sample(index)?;
    let c = &p.candidates;
    let update = foxglove::candidates_update(&sample.token, t, &c.plans, p.chosen, &c.scores);
    o.write(CANDIDATES_TOPIC, t, &serde_json::to_vec(&update).expect("scene updates serialize"))?;
    let w = opts.render.view.window;
    let res = w.resolution as usize;
    let per = res * res;
    let n = opts.render.steps.len() as u64;
    let grid = |t, z, names: &[&'static str], cells: &[f32]| {
        let g = foxglove::grid(t, w.x0 as f64, w.y0 as f64, z, w.pixel_size as f64, w.resolution, names, cells);
        serde_json::to_vec(&g).expect("grids serialize")
    };
    for j in 0..opts.render.steps.len() {
        // The steps share the second up to the next sample, in order.
        let tj = t + j as u64 * SAMPLE_SPACING_NS / n;
        let exact = &clearance[j * per..(j + 1) * per];
        let cells = grid_cells(res, 2, |i, out| {
            out.extend([crate::feasibility::class_of(exact[i]) as f32, exact[i]]);
        });
        o.write(EXACT_TOPIC, tj, &grid(tj, EXACT_Z, &["class", "clearance"], &cells))?;
        if !p.predicted.is_empty() {
            let pred = &p.predicted[j * per..(j + 1) * per];
            let cells = grid_cells(res, 2, |i, out| out.extend([expected_class(&pred[i]), tails(&pred[i])[0]]));
            o.write(PREDICTED_TOPIC, tj, &grid(tj, PREDICTED_Z, &["class", "p_feasible"], &cells))?;
        }
    }
    Ok(())
}

/// Renders every sample of `samples` with the planner into `opts.render.out_dir` (and `overlay`, when
/// given; the caller finishes it); `on_batch` hears how many scenes each batch held.
pub fn render_planned<E: std::fmt::Display>(
    renderer: &mut PlannedRenderer,
    samples: impl Iterator<Item = Result<Sample, E>>,
    mut overlay: Option<&mut OverlayWriter>,
    mut on_batch: impl FnMut(usize),
) -> Result<RenderStats, PlannedError> {
    let opts = renderer.opts;
    let per_batch = PlannedRenderer::scenes_per_batch(opts);
    let mut tokens: Vec<String> = Vec::new();
    let images = std::thread::scope(|scope| -> Result<usize, PlannedError> {
        let (tx, rx) = mpsc::sync_channel::<Batch>(1);
        let writer = scope.spawn(move || -> Result<usize, PlannedError> {
            let mut n = 0;
            for b in rx {
                for (k, (s, p)) in b.samples.iter().zip(&b.planned).enumerate() {
                    let index = b.first_index + k;
                    let per_scene = opts.render.steps.len() * (opts.render.view.window.resolution as usize).pow(2);
                    let clearance = &b.clearance[k * per_scene..(k + 1) * per_scene];
                    for (what, img) in draw_scene(s, clearance, p, opts) {
                        let path = file_name(&opts.render.out_dir, index, &s.token, &what);
                        img.save_png(&path).map_err(|source| PlannedError::Io { path: path.clone(), source })?;
                        n += 1;
                    }
                    if let Some(o) = overlay.as_deref_mut() {
                        write_mcap(o, index, s, clearance, p, opts)?;
                    }
                }
            }
            Ok(n)
        });
        let mut first_index = opts.render.first_index;
        let mut pending: Vec<Sample> = Vec::with_capacity(per_batch);
        let mut samples = samples.peekable();
        while samples.peek().is_some() {
            pending.clear();
            for s in samples.by_ref().take(per_batch) {
                let s = s.map_err(|e| PlannedError::Input(e.to_string()))?;
                tokens.push(s.token.clone());
                pending.push(s);
            }
            let clearance = renderer.exact(&pending)?;
            let planned = renderer.plan(&pending, first_index)?;
            let n = pending.len();
            let batch = Batch { first_index, samples: std::mem::take(&mut pending), clearance, planned };
            if tx.send(batch).is_err() {
                break; // the writer failed: its error is reported below
            }
            first_index += n;
            on_batch(n);
        }
        drop(tx);
        writer.join().map_err(|_| PlannedError::WriterPanicked)?
    })?;
    write_index(&opts.render.out_dir, opts.render.first_index, &tokens).map_err(PlannedError::Input)?;
    Ok(RenderStats { scenes: tokens.len(), images })
}
