//! The planner's configuration: presets (`tiny` for tests, `demo` for the main job, `cpu` for
//! a 2-core machine, `paper` for a GPU), a TOML file over a preset, and `--set key=value`
//! overrides (dotted keys, TOML values). Every field has a default; unknown keys are errors.
//! docs/MODEL.md says why each default is what it is.

use serde::{Deserialize, Serialize};

/// The ablation variants of the paper (section V-C), and the endpoint-aware joint variants
/// beside them (`e`: the action reads h(F̂_0(F_t)) instead of h(F_t); docs/MODEL.md).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    /// Action MeanFlow only (no field), GMM source, imitation ranker.
    M0,
    /// Field reconstruction and field MeanFlow kept; the action conditioned on h of the one-step
    /// predicted field endpoint with zero tangent (no cross-JVP).
    Static,
    /// Asymmetric Joint MeanFlow (the default): the action reads h(F_t), the cross-JVP term
    /// through it.
    #[default]
    M1,
    /// M1 with the endpoint-aware condition h(F̂_0(F_t)), F̂_0(F_t) = F_t - t u_F(F_t, 0, t): a
    /// function of the field state alone (the cross-JVP and one-step inference stay), but at t = 1
    /// the action reads a predicted field instead of noise. Not the paper's; beside it.
    M1e,
    /// M1 with the anchor-relative ranker (outcome ranker and ARR selection).
    M2,
    /// M1e with the anchor-relative ranker.
    M2e,
    /// M2 post-trained by Pareto-ReinFlow (`feasibleflow posttrain`; never by `train`).
    M3,
    /// M2e post-trained by Pareto-ReinFlow.
    M3e,
}

impl Variant {
    pub const ALL: [Variant; 8] =
        [Variant::M0, Variant::Static, Variant::M1, Variant::M1e, Variant::M2, Variant::M2e, Variant::M3, Variant::M3e];

    pub fn name(self) -> &'static str {
        match self {
            Variant::M0 => "m0",
            Variant::Static => "static",
            Variant::M1 => "m1",
            Variant::M1e => "m1e",
            Variant::M2 => "m2",
            Variant::M2e => "m2e",
            Variant::M3 => "m3",
            Variant::M3e => "m3e",
        }
    }

    /// Whether the variant has the field codec and the field MeanFlow.
    pub fn has_field(self) -> bool {
        self != Variant::M0
    }

    /// Whether the action velocity reads the field state with its tangent (the cross-JVP term).
    pub fn joint(self) -> bool {
        !matches!(self, Variant::M0 | Variant::Static)
    }

    /// Whether the action's condition is the endpoint-aware h(F̂_0(F_t)).
    pub fn endpoint(self) -> bool {
        matches!(self, Variant::M1e | Variant::M2e | Variant::M3e)
    }

    /// Whether the variant trains the outcome ranker.
    pub fn has_outcome_ranker(self) -> bool {
        matches!(self, Variant::M2 | Variant::M2e | Variant::M3 | Variant::M3e)
    }

    /// Whether the variant is the output of post-training (never of `train`).
    pub fn post_trained(self) -> bool {
        matches!(self, Variant::M3 | Variant::M3e)
    }

    /// The post-trained variant of an ARR variant (m2 -> m3, m2e -> m3e).
    pub fn post_target(self) -> Option<Variant> {
        match self {
            Variant::M2 => Some(Variant::M3),
            Variant::M2e => Some(Variant::M3e),
            _ => None,
        }
    }

    /// The variant a post-trained one starts from (m3 -> m2, m3e -> m2e).
    pub fn post_source(self) -> Option<Variant> {
        match self {
            Variant::M3 => Some(Variant::M2),
            Variant::M3e => Some(Variant::M2e),
            _ => None,
        }
    }
}

impl std::str::FromStr for Variant {
    type Err = ConfigError;
    fn from_str(s: &str) -> Result<Self, ConfigError> {
        Variant::ALL
            .into_iter()
            .find(|v| v.name() == s.to_ascii_lowercase())
            .ok_or_else(|| ConfigError::UnknownVariant(s.to_owned()))
    }
}

impl std::fmt::Display for Variant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// A configuration that cannot be built: each one line, naming the setting.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ConfigError {
    #[error("unknown preset '{0}' ({presets})", presets = PRESETS.join(", "))]
    UnknownPreset(String),
    #[error("unknown variant '{0}' (m0, static, m1, m1e, m2, m2e, m3, m3e)")]
    UnknownVariant(String),
    /// TOML that does not parse or does not fit the settings (the parser's message, one line).
    #[error("config: {0}")]
    Toml(String),
    #[error("--set {0}: expected key=value")]
    NotKeyValue(String),
    #[error("--set {0}: no such setting")]
    NoSuchSetting(String),
    #[error("--set {0}: empty key")]
    EmptyKey(String),
    /// A configuration file that cannot be read (its path and why).
    #[error("{0}")]
    File(String),
    /// A setting outside the range its consumers rely on: which, and the range.
    #[error("config: {0}")]
    OutOfRange(String),
}

/// What the observation holds (model/obs.rs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ObsConfig {
    /// Nearest agents present at t = 0.
    pub agents: usize,
    /// Nearest lane centreline pieces.
    pub lanes: usize,
    /// Points each lane piece is resampled to.
    pub lane_points: usize,
    /// Drivable-boundary points.
    pub boundary_points: usize,
    /// Spacing of the boundary samples (m).
    pub boundary_spacing: f64,
    /// Map elements and agents farther than this from the ego are left out (m).
    pub radius: f64,
}

impl Default for ObsConfig {
    fn default() -> Self {
        Self { agents: 16, lanes: 12, lane_points: 10, boundary_points: 48, boundary_spacing: 2.0, radius: 50.0 }
    }
}

/// The largest network width any setting may ask for (the paper's preset: 512).
pub const MAX_WIDTH: usize = 2048;
/// The most hidden layers of the velocity networks (the paper's preset: 3).
pub const MAX_LAYERS: usize = 8;
/// The largest batch (and semantic points per scene).
pub const MAX_BATCH: usize = 4096;
/// The most observed agents, lanes and points per element.
pub const MAX_OBS: usize = 1024;

/// Network sizes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ModelConfig {
    /// Scene-context width.
    pub context: usize,
    /// Field slice width D (F_0 is 8 x D).
    pub field: usize,
    /// Width of the field condition h(F).
    pub field_cond: usize,
    /// Hidden width of the set encoders and heads.
    pub hidden: usize,
    /// Hidden width and depth (hidden layers) of the two velocity networks.
    pub flow_hidden: usize,
    pub flow_layers: usize,
    /// Hidden width of the codec encoder and decoder.
    pub codec_hidden: usize,
    /// Sinusoidal embedding size of t and t - r (half of it: sines, half cosines).
    pub time_embed: usize,
    /// Behaviour modes K (GMM components).
    pub modes: usize,
    /// The field velocity reads the scene context detached (the field losses then do not reach
    /// the shared context encoders). A study option (docs/RESULTS.md), off in every preset.
    pub detach_field_context: bool,
}

impl Default for ModelConfig {
    fn default() -> Self {
        Self {
            context: 128,
            field: 32,
            field_cond: 32,
            hidden: 128,
            flow_hidden: 256,
            flow_layers: 2,
            codec_hidden: 64,
            time_embed: 16,
            modes: 8,
            detach_field_context: false,
        }
    }
}

/// Loss weights of the supervised objective.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Lambdas {
    pub action: f32,
    pub field: f32,
    pub codec: f32,
    pub sem: f32,
    pub rank: f32,
}

impl Default for Lambdas {
    fn default() -> Self {
        Self { action: 1.0, field: 1.0, codec: 1.0, sem: 0.5, rank: 0.5 }
    }
}

/// Training.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    pub batch: usize,
    pub epochs: usize,
    pub lr: f64,
    /// Linear warm-up, in epochs (fractions allowed), then cosine to `lr_floor` x lr.
    pub warmup_epochs: f64,
    pub lr_floor: f64,
    pub weight_decay: f32,
    /// Global gradient-norm clip (0: none).
    pub clip: f32,
    /// EMA decays of the field encoder (the stop-gradient endpoint F_0), of the rankers, and of
    /// the generator (context encoders, field and action velocities, field condition, decoder:
    /// the weights every command plans with).
    pub ema_encoder: f32,
    pub ema_ranker: f32,
    pub ema_generator: f32,
    /// Warm every EMA's decay up as min(decay, (1 + n) / (10 + n)) at update n.
    pub ema_warmup: bool,
    pub lambda: Lambdas,
    /// Logit-normal sampler of t and r (MeanFlow), and the share of rows with r != t.
    pub time_mean: f64,
    pub time_std: f64,
    pub r_neq_t: f64,
    /// Share of rows placed at (r, t) = (0, 1), the point one-step inference evaluates.
    pub boundary_share: f64,
    /// Of the rows with r != t, the share whose r is drawn uniformly from [0, t] instead of the
    /// lesser of the two logit-normal draws: intervals as long as the one-step map's [0, 1]
    /// (docs/MODEL.md). Every preset: 0.5; a run's config.toml from before the option has none
    /// and means 0, what it was trained with (`Config::written`).
    pub r_uniform: f64,
    /// Focal BCE of the imitation ranker.
    pub focal_alpha: f32,
    pub focal_gamma: f32,
    /// Encoder queries per sample and step (at most 216 = 24 trajectories x 9 poses; fewer are
    /// drawn at random each epoch).
    pub queries_per_step: usize,
    /// Of those, how many (drawn at random each epoch) the decoder also reconstructs, beside the
    /// expert's 9 (0: all of them).
    pub decoder_queries: usize,
    /// BEV semantic points per sample and step.
    pub sem_points: usize,
    /// Training scenes held out for the per-epoch validation PDMS.
    pub val_scenes: usize,
    /// Steps between progress-bar and metrics rows.
    pub log_every: usize,
    /// Training batches the joint-transport probe (`train::probe`) measures at every epoch
    /// end, into the run's `probe.csv` (0: none; a study option, written only when set).
    #[serde(skip_serializing_if = "is_zero")]
    pub probe_batches: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl TrainConfig {
    /// Encoder queries the decoder reconstructs per step (besides the expert's).
    pub fn decoder_subset(&self) -> usize {
        if self.decoder_queries == 0 { self.queries_per_step } else { self.decoder_queries }
    }

    /// Decoder queries per step: the subset and the expert's 9.
    pub fn decoder_per_step(&self) -> usize {
        self.decoder_subset() + crate::feasibility::constructor::POSES_PER_POSE
    }
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            batch: 16,
            epochs: 20,
            lr: 1e-3,
            warmup_epochs: 1.0,
            lr_floor: 0.01,
            weight_decay: 0.0,
            clip: 1.0,
            ema_encoder: 0.999,
            ema_ranker: 0.999,
            ema_generator: 0.999,
            ema_warmup: true,
            lambda: Lambdas::default(),
            time_mean: 1.0,
            time_std: 1.0,
            r_neq_t: 0.25,
            boundary_share: 0.0,
            r_uniform: 0.5,
            focal_alpha: 0.5,
            focal_gamma: 2.0,
            queries_per_step: 216,
            decoder_queries: 32,
            sem_points: 32,
            val_scenes: 64,
            log_every: 20,
            probe_batches: 0,
        }
    }
}

/// Pareto-ReinFlow post-training (`feasibleflow posttrain`, variant m3 from an m2 run).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PostConfig {
    pub epochs: usize,
    /// Scenes per update (each with 2K exploratory trajectories and the reference).
    pub batch: usize,
    /// Learning rates of the action MeanFlow and of the exploration scale.
    pub lr: f64,
    pub scale_lr: f64,
    /// The exploration standard deviation of the behaviour policy, in normalised action units
    /// (the online scale starts there and stays inside (0.01, 0.3)).
    pub sigma0: f64,
    /// Independent sources per mode (2: the paper's 2K exploratory trajectories).
    pub sources: usize,
    pub log_every: usize,
}

impl Default for PostConfig {
    fn default() -> Self {
        // The paper's rates (section V-A). A cpu run makes a few hundred updates, not the
        // paper's tens of thousands, but a larger rate mostly buys clipped ratios: with
        // sigma0 = 0.05 one AdamW step at 1e-4 already moves most ratios outside 1 +- 0.2.
        Self { epochs: 3, batch: 16, lr: 1e-5, scale_lr: 3e-4, sigma0: 0.05, sources: 2, log_every: 10 }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub preset: String,
    pub variant: Variant,
    pub seed: u64,
    pub obs: ObsConfig,
    pub model: ModelConfig,
    pub train: TrainConfig,
    pub post: PostConfig,
}

impl Default for Config {
    fn default() -> Self {
        Self::preset("cpu").expect("the cpu preset exists")
    }
}

/// The presets' names, in the order `--help` lists them.
pub const PRESETS: [&str; 4] = ["tiny", "demo", "cpu", "paper"];

impl Config {
    /// A named preset.
    pub fn preset(name: &str) -> Result<Self, ConfigError> {
        let base = Config {
            preset: name.to_owned(),
            variant: Variant::M1,
            seed: 0,
            obs: ObsConfig::default(),
            model: ModelConfig::default(),
            train: TrainConfig::default(),
            post: PostConfig::default(),
        };
        Ok(match name {
            // Sized for this project's 2-core CI machine: a training run in minutes.
            "cpu" => base,
            // The README's main job: a model trained in about two minutes.
            "demo" => Config { train: TrainConfig { epochs: 6, val_scenes: 32, log_every: 10, ..base.train }, ..base },
            // Unit tests: every network at its smallest.
            "tiny" => Config {
                obs: ObsConfig { agents: 3, lanes: 3, lane_points: 4, boundary_points: 6, ..base.obs },
                model: ModelConfig {
                    context: 8,
                    field: 4,
                    field_cond: 4,
                    hidden: 8,
                    flow_hidden: 12,
                    flow_layers: 1,
                    codec_hidden: 8,
                    time_embed: 4,
                    modes: 3,
                    ..base.model
                },
                train: TrainConfig {
                    batch: 3,
                    epochs: 2,
                    queries_per_step: 5,
                    decoder_queries: 3,
                    sem_points: 4,
                    val_scenes: 2,
                    log_every: 1,
                    ..base.train
                },
                post: PostConfig { epochs: 2, batch: 3, log_every: 1, ..base.post },
                ..base
            },
            // The paper's sizes (D = 128, batch 32, 100 epochs, 3 warm-up epochs): for a GPU.
            "paper" => Config {
                model: ModelConfig {
                    context: 256,
                    field: 128,
                    field_cond: 128,
                    hidden: 256,
                    flow_hidden: 512,
                    flow_layers: 3,
                    codec_hidden: 256,
                    time_embed: 32,
                    modes: 8,
                    ..base.model
                },
                train: TrainConfig {
                    batch: 32,
                    epochs: 100,
                    lr: 2e-4,
                    warmup_epochs: 3.0,
                    queries_per_step: 216,
                    decoder_queries: 0,
                    sem_points: 128,
                    val_scenes: 256,
                    log_every: 50,
                    ..base.train
                },
                // Section V-A: 10 epochs at 1e-5 (action head) and 3e-4 (exploration scale).
                post: PostConfig { epochs: 10, batch: 32, ..base.post },
                ..base
            },
            _ => return Err(ConfigError::UnknownPreset(name.to_owned())),
        })
    }

    /// A preset, then the TOML text over it (its `preset` key, if any, picks the base), then
    /// the `key=value` overrides.
    pub fn resolve(preset: Option<&str>, toml_text: Option<&str>, sets: &[String]) -> Result<Self, ConfigError> {
        let mut value = match toml_text {
            Some(text) => {
                let v: toml::Table = toml::from_str(text).map_err(|e| ConfigError::Toml(one_line(&e.to_string())))?;
                let base = preset.or(v.get("preset").and_then(|p| p.as_str())).unwrap_or("cpu");
                let mut b = to_table(&Config::preset(base)?);
                merge(&mut b, v);
                if let Some(p) = preset {
                    b.insert("preset".into(), toml::Value::String(p.to_owned()));
                }
                b
            }
            None => to_table(&Config::preset(preset.unwrap_or("cpu"))?),
        };
        for s in sets {
            let (key, val) = s.split_once('=').ok_or_else(|| ConfigError::NotKeyValue(s.clone()))?;
            set_dotted(&mut value, key.trim(), parse_value(val.trim()))?;
        }
        let cfg: Config = value.try_into().map_err(|e: toml::de::Error| ConfigError::Toml(one_line(&e.to_string())))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// A configuration the program wrote (a run's config.toml, a checkpoint's metadata): complete
    /// when written, so a setting it lacks is one added since, and takes the value the run was
    /// trained with before it existed (`BEFORE_ITS_TIME`), not the preset's.
    pub fn written(text: &str) -> Result<Self, ConfigError> {
        let mut v: toml::Table = toml::from_str(text).map_err(|e| ConfigError::Toml(one_line(&e.to_string())))?;
        for (key, old) in BEFORE_ITS_TIME {
            let (table, name) = key.split_once('.').expect("a dotted key");
            if let Some(toml::Value::Table(t)) = v.get_mut(table) {
                t.entry(name).or_insert(toml::Value::Float(old));
            }
        }
        Self::resolve(None, Some(&toml::to_string(&v).expect("a table serialises")), &[])
    }

    /// A command's configuration: `preset`, then the TOML file `config`, then `sets`, then
    /// `--variant` and `--seed` when given.
    pub fn from_options(
        preset: Option<&str>,
        config: Option<&std::path::Path>,
        sets: &[String],
        variant: Option<Variant>,
        seed: Option<u64>,
    ) -> Result<Self, ConfigError> {
        let text = match config {
            Some(p) => Some(
                crate::util::read_bounded(p, 1 << 20)
                    .and_then(|b| String::from_utf8(b).map_err(|_| std::io::Error::other("not UTF-8 text")))
                    .map_err(|e| ConfigError::File(format!("{}: {e}", p.display())))?,
            ),
            None => None,
        };
        let mut sets = sets.to_vec();
        sets.extend(variant.map(|v| format!("variant=\"{}\"", v.name())));
        sets.extend(seed.map(|s| format!("seed={s}")));
        Self::resolve(preset, text.as_deref(), &sets)
    }

    /// The resolved configuration as TOML (written beside every run).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a config serialises")
    }

    /// The settings a training step's memory grows with (network widths and depth, the batch,
    /// the queries and points per sample, the observation's sizes), by key.
    pub fn sizes(&self) -> [(&'static str, usize); 17] {
        let (m, t, o) = (&self.model, &self.train, &self.obs);
        [
            ("model.context", m.context),
            ("model.field", m.field),
            ("model.field_cond", m.field_cond),
            ("model.hidden", m.hidden),
            ("model.flow_hidden", m.flow_hidden),
            ("model.flow_layers", m.flow_layers),
            ("model.codec_hidden", m.codec_hidden),
            ("model.time_embed", m.time_embed),
            ("model.modes", m.modes),
            ("train.batch", t.batch),
            ("train.queries_per_step", t.queries_per_step),
            ("train.decoder_queries", t.decoder_queries),
            ("train.sem_points", t.sem_points),
            ("obs.agents", o.agents),
            ("obs.lanes", o.lanes),
            ("obs.lane_points", o.lane_points),
            ("obs.boundary_points", o.boundary_points),
        ]
    }

    /// Ranges every consumer relies on.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let range = |what: String| Err(ConfigError::OutOfRange(what));
        let m = &self.model;
        let t = &self.train;
        let o = &self.obs;
        let positive = [
            ("model.context", m.context),
            ("model.field", m.field),
            ("model.field_cond", m.field_cond),
            ("model.hidden", m.hidden),
            ("model.flow_hidden", m.flow_hidden),
            ("model.codec_hidden", m.codec_hidden),
            ("model.modes", m.modes),
            ("train.batch", t.batch),
            ("train.epochs", t.epochs),
            ("train.queries_per_step", t.queries_per_step),
            ("train.sem_points", t.sem_points),
            ("train.log_every", t.log_every),
            ("post.epochs", self.post.epochs),
            ("post.batch", self.post.batch),
            ("post.sources", self.post.sources),
            ("post.log_every", self.post.log_every),
            ("obs.agents", o.agents),
            ("obs.lanes", o.lanes),
            ("obs.lane_points", o.lane_points),
            ("obs.boundary_points", o.boundary_points),
        ];
        if let Some((k, _)) = positive.iter().find(|(_, v)| *v == 0) {
            return range(format!("{k} must be at least 1"));
        }
        // Sizes beyond these would allocate gigabytes (a width of 10⁶ asks for 4 TB) or run for
        // hours; the paper's preset uses at most 512 and 3 layers.
        let at_most = [
            ("model.context", m.context, MAX_WIDTH),
            ("model.field", m.field, MAX_WIDTH),
            ("model.field_cond", m.field_cond, MAX_WIDTH),
            ("model.hidden", m.hidden, MAX_WIDTH),
            ("model.flow_hidden", m.flow_hidden, MAX_WIDTH),
            ("model.codec_hidden", m.codec_hidden, MAX_WIDTH),
            ("model.time_embed", m.time_embed, MAX_WIDTH),
            ("model.flow_layers", m.flow_layers, MAX_LAYERS),
            ("train.batch", t.batch, MAX_BATCH),
            ("post.batch", self.post.batch, MAX_BATCH),
            ("post.sources", self.post.sources, 64),
            ("train.sem_points", t.sem_points, MAX_BATCH),
            ("obs.agents", o.agents, MAX_OBS),
            ("obs.lanes", o.lanes, MAX_OBS),
            ("obs.lane_points", o.lane_points, MAX_OBS),
            ("obs.boundary_points", o.boundary_points, MAX_OBS),
        ];
        if let Some((k, v, most)) = at_most.iter().find(|(_, v, most)| v > most) {
            return range(format!("{k} = {v}: at most {most}"));
        }
        if m.time_embed == 0 || m.time_embed % 2 != 0 {
            return range("model.time_embed must be a positive even number".into());
        }
        if m.modes > 64 {
            return range("model.modes must be at most 64".into());
        }
        if t.decoder_queries > t.queries_per_step {
            return range("train.decoder_queries must be at most train.queries_per_step".into());
        }
        let most = crate::feasibility::constructor::queries_per_step(m.modes);
        if t.queries_per_step > most {
            return range(format!("train.queries_per_step must be at most {most} (27 per mode)"));
        }
        let finite =
            [t.lr, t.warmup_epochs, t.lr_floor, t.time_mean, t.time_std, t.r_neq_t, o.radius, o.boundary_spacing];
        if finite.iter().any(|v| !v.is_finite()) || !(t.lr > 0.0) || t.time_std <= 0.0 {
            return range("train.lr and train.time_std must be positive and finite".into());
        }
        if !(0.0..=1.0).contains(&t.r_neq_t)
            || !(0.0..=1.0).contains(&t.boundary_share)
            || !(0.0..=1.0).contains(&t.r_uniform)
            || !(0.0..1.0).contains(&(t.ema_encoder as f64))
        {
            return range(
                "train.r_neq_t, train.boundary_share and train.r_uniform in [0, 1], train.ema_encoder in [0, 1)".into(),
            );
        }
        if !(0.0..1.0).contains(&(t.ema_ranker as f64))
            || !(0.0..1.0).contains(&(t.ema_generator as f64))
            || o.radius <= 0.0
            || o.boundary_spacing <= 0.0
        {
            return range(
                "train.ema_ranker and train.ema_generator in [0, 1), obs.radius and obs.boundary_spacing positive"
                    .into(),
            );
        }
        if t.probe_batches > 64 {
            return range("train.probe_batches must be at most 64".into());
        }
        let p = &self.post;
        let (lo, hi) =
            (crate::nn::ops::policy::GaussianBounds::DEFAULT.min, crate::nn::ops::policy::GaussianBounds::DEFAULT.max);
        if !(p.lr > 0.0 && p.lr.is_finite() && p.scale_lr >= 0.0 && p.scale_lr.is_finite()) {
            return range("post.lr must be positive and post.scale_lr non-negative, both finite".into());
        }
        if !(p.sigma0 > lo as f64 && p.sigma0 < hi as f64) {
            return range(format!("post.sigma0 must lie strictly inside the scale's bounds ({lo}, {hi})"));
        }
        Ok(())
    }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn to_table(c: &Config) -> toml::Table {
    toml::Table::try_from(c).expect("a config serialises")
}

/// Overlays `over` onto `base`, table by table.
fn merge(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// A TOML value, or the text as a string when it is not one (so `variant=m0` works unquoted).
fn parse_value(text: &str) -> toml::Value {
    toml::from_str::<toml::Table>(&format!("v = {text}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(text.to_owned()))
}

/// Settings added after runs were written without them, with the value those runs had.
const BEFORE_ITS_TIME: [(&str, f64); 1] = [("train.r_uniform", 0.0)];

/// Settings a config.toml carries only when they are set (study options off by default, so
/// every other run's config.toml stays as it was).
const WRITTEN_WHEN_SET: [&str; 1] = ["train.probe_batches"];

fn set_dotted(t: &mut toml::Table, key: &str, v: toml::Value) -> Result<(), ConfigError> {
    let mut parts = key.split('.').peekable();
    let mut cur = t;
    while let Some(p) = parts.next() {
        if parts.peek().is_none() {
            if !cur.contains_key(p) && !WRITTEN_WHEN_SET.contains(&key) {
                return Err(ConfigError::NoSuchSetting(key.to_owned()));
            }
            cur.insert(p.to_owned(), v);
            return Ok(());
        }
        cur = match cur.get_mut(p) {
            Some(toml::Value::Table(next)) => next,
            _ => return Err(ConfigError::NoSuchSetting(key.to_owned())),
        };
    }
    Err(ConfigError::EmptyKey(key.to_owned()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn presets_resolve_and_overrides_apply() {
        for p in PRESETS {
            Config::resolve(Some(p), None, &[]).unwrap();
        }
        let c = Config::resolve(None, Some("preset = \"tiny\"\n[train]\nbatch = 5\n"), &["variant=m0".into()]).unwrap();
        assert_eq!((c.preset.as_str(), c.train.batch, c.variant), ("tiny", 5, Variant::M0));
        assert_eq!(c.model.field, Config::preset("tiny").unwrap().model.field);
        let c = Config::resolve(Some("cpu"), None, &["train.lr=0.001".into(), "model.field=16".into()]).unwrap();
        assert_eq!((c.train.lr, c.model.field), (0.001, 16));
        // The TOML written beside a run reads back to the same config.
        assert_eq!(Config::resolve(None, Some(&c.to_toml()), &[]).unwrap(), c);
    }

    #[test]
    fn bad_settings_are_one_line_errors() {
        for (toml, sets) in [
            (None, vec!["train.nope=1".to_string()]),
            (None, vec!["train.batch=0".into()]),
            (None, vec!["variant=m9".into()]),
            (None, vec!["batch".into()]),
            (Some("[train]\nbatchh = 3\n"), vec![]),
            (Some("[train\n"), vec![]),
        ] {
            let e = Config::resolve(None, toml, &sets).unwrap_err().to_string();
            assert!(!e.contains('\n') && !e.is_empty(), "{e}");
        }
        assert!(Config::resolve(Some("huge"), None, &[]).unwrap_err().to_string().contains("unknown preset"));
    }
}
