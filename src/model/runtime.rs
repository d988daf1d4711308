//! A planner with its weights on the device: the networks, the parameter store (with the EMA
//! copy), the action mixture and normalisation, and the configuration they were built from.
//! One checkpoint file holds all of it (nn::checkpoint: PyTorch names; the mixture and
//! normalisation as `extra.*` tensors; config, variant, step and epoch as metadata).

use std::path::Path;

use super::action::{ACTION_DIM, ActionNorm};
use super::config::Config;
use super::gmm::Gmm;
use super::net::Planner;
use crate::nn::checkpoint::{self, ExtraTensor};
use crate::nn::{Nn, NnError, ParamLayout, ParamStore};
use crate::util::Rng;

/// The metadata value that marks a planner checkpoint. Format 2 keeps an EMA of every network
/// (warmed-up decays) and plans with it; format 1 kept one of the field encoder and the rankers
/// only.
pub const FORMAT: &str = "feasibleflow-planner-2";
/// The format before the generator EMA: still loads for inference (its generator plans with its
/// live weights), but cannot be resumed.
pub const FORMAT_1: &str = "feasibleflow-planner-1";
/// The groups whose EMA a format-1 checkpoint kept.
const FORMAT_1_EMA_GROUPS: [&str; 2] = [super::net::groups::ENCODER, super::net::groups::RANKER];

pub struct Model {
    pub planner: Planner,
    pub store: ParamStore,
    pub gmm: Gmm,
    pub norm: ActionNorm,
}

/// Where training stands when a checkpoint is written.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Progress {
    pub step: u64,
    pub epoch: u64,
}

fn bad(path: &Path, msg: impl Into<String>) -> NnError {
    NnError::Checkpoint { path: path.display().to_string(), msg: msg.into() }
}

impl Model {
    /// Fresh weights for `cfg` (seeded by `cfg.seed`), with the EMA copy enabled.
    pub fn new(nn: &Nn, cfg: &Config, gmm: Gmm, norm: ActionNorm) -> Result<Self, NnError> {
        let mut layout = ParamLayout::new();
        let planner = Planner::new(cfg, &mut layout, &mut Rng::stream(cfg.seed, 0x1a1d));
        fits_adapter(nn, &layout)?;
        fits_memory(nn, &planner, &layout)?;
        let mut store = ParamStore::new(nn, &layout)?;
        store.enable_ema(&nn.ctx);
        Ok(Self { planner, store, gmm, norm })
    }

    pub fn cfg(&self) -> &Config {
        &self.planner.cfg
    }

    /// The mixture and normalisation, as the checkpoint's extra tensors.
    fn extras(&self) -> [ExtraTensor; 4] {
        let [means, spread, weights] = self.gmm.to_flat();
        let k = self.gmm.k;
        [
            ExtraTensor { name: "gmm.means".into(), shape: vec![k, ACTION_DIM], data: means },
            ExtraTensor { name: "gmm.spread".into(), shape: vec![k, ACTION_DIM], data: spread },
            ExtraTensor { name: "gmm.weights".into(), shape: vec![k], data: weights },
            ExtraTensor { name: "action.norm".into(), shape: vec![2, ACTION_DIM], data: self.norm.to_flat() },
        ]
    }

    /// Writes the full checkpoint (weights, EMA, moments, mixture, normalisation, config).
    pub fn save(&self, nn: &Nn, progress: Progress, path: &Path) -> Result<(), NnError> {
        let meta = [
            ("model", FORMAT.to_owned()),
            ("config", self.cfg().to_toml()),
            ("variant", self.cfg().variant.name().to_owned()),
            ("epoch", progress.epoch.to_string()),
            ("executor", nn.executor.name().to_owned()),
        ];
        checkpoint::save(&nn.ctx, &self.store, progress.step, &meta, &self.extras(), path)
    }

    /// The executor a checkpoint's last epoch was trained on (`wgpu` or `cpu`; None for a file
    /// written before checkpoints recorded it).
    pub fn trained_on(path: &Path) -> Result<Option<String>, NnError> {
        Ok(checkpoint::read_meta(path)?.get("executor").cloned())
    }

    /// Writes the weights the planner plans with (its EMA copy) as a weights-only file: no
    /// moments, no live weights, with the mixture, normalisation and config, and `notes` (e.g.
    /// the commit and command that made it) as metadata. `plan`, `eval`, `render --model` and
    /// `demo --model` read it like a run; it cannot be resumed.
    pub fn export(&self, nn: &Nn, progress: Progress, notes: &[(String, String)], path: &Path) -> Result<(), NnError> {
        let mut meta = vec![
            ("model", FORMAT.to_owned()),
            ("config", self.cfg().to_toml()),
            ("variant", self.cfg().variant.name().to_owned()),
            ("epoch", progress.epoch.to_string()),
            ("step", progress.step.to_string()),
        ];
        let reserved = ["model", "config", "variant", "epoch", "step", "format"];
        for (k, v) in notes {
            if reserved.contains(&k.as_str()) {
                return Err(bad(path, format!("note key '{k}' is reserved")));
            }
            meta.push((k.as_str(), v.clone()));
        }
        checkpoint::save_weights_with(&nn.ctx, &self.store, checkpoint::Source::Ema, &meta, &self.extras(), path)
    }

    /// Whether `path` is a weights-only file (`export`), not a resumable checkpoint.
    pub fn is_weights_file(path: &Path) -> Result<bool, NnError> {
        Ok(checkpoint::read_meta(path)?.get("format").map(String::as_str) == Some(checkpoint::WEIGHTS_FORMAT))
    }

    /// The checkpoint's format number (1 or 2), or an error for anything else.
    pub fn format_of(path: &Path) -> Result<u32, NnError> {
        match checkpoint::read_meta(path)?.get("model").map(String::as_str) {
            Some(FORMAT) => Ok(2),
            Some(FORMAT_1) => Ok(1),
            _ => Err(bad(path, "not a feasibleflow planner checkpoint")),
        }
    }

    /// Reads the configuration a checkpoint was trained with (without building anything).
    pub fn read_config(path: &Path) -> Result<Config, NnError> {
        Self::format_of(path)?;
        let meta = checkpoint::read_meta(path)?;
        let text = meta.get("config").ok_or_else(|| bad(path, "metadata has no config"))?;
        Config::written(text).map_err(|e| bad(path, e.to_string()))
    }

    /// Loads a checkpoint: the networks of its config, every tensor checked by name and shape.
    /// `expect`, when given, must match the checkpoint's config (the variant and every size).
    pub fn load(nn: &Nn, path: &Path, expect: Option<&Config>) -> Result<(Self, Progress), NnError> {
        let cfg = Self::read_config(path)?;
        if let Some(want) = expect {
            if want.variant != cfg.variant {
                return Err(bad(
                    path,
                    format!("trained as variant {}, asked for {}", cfg.variant.name(), want.variant.name()),
                ));
            }
            if want.model != cfg.model || want.obs != cfg.obs {
                return Err(bad(path, "its network sizes differ from the configuration given"));
            }
        }
        let mut layout = ParamLayout::new();
        let planner = Planner::new(&cfg, &mut layout, &mut Rng::new(0));
        let mut store = ParamStore::new(nn, &layout)?;
        store.enable_ema(&nn.ctx);
        let loaded = if Self::is_weights_file(path)? {
            // EMA weights only: they load as the live weights, and the EMA restarts from them.
            checkpoint::load_weights(&nn.ctx, &mut store, path)?
        } else {
            checkpoint::load(&nn.ctx, &mut store, path)?
        };
        if Self::format_of(path)? == 1 {
            // Format 1 never updated the generator's EMA (it holds the initial weights): its
            // generator plans with the live weights.
            let keep: Vec<&str> = FORMAT_1_EMA_GROUPS.to_vec();
            copy_live_to_ema(nn, &store, &|g| !keep.contains(&g))?;
        }
        let find = |name: &str| {
            loaded
                .extras
                .iter()
                .find(|x| x.name == name)
                .ok_or_else(|| bad(path, format!("missing tensor extra.{name}")))
        };
        let k = cfg.model.modes;
        let gmm = Gmm::from_flat(
            k,
            ACTION_DIM,
            &find("gmm.means")?.data,
            &find("gmm.spread")?.data,
            &find("gmm.weights")?.data,
        )
        .ok_or_else(|| bad(path, "its action mixture does not match the config"))?;
        let norm =
            ActionNorm::from_flat(&find("action.norm")?.data).ok_or_else(|| bad(path, "bad action normalisation"))?;
        let epoch = loaded.meta.get("epoch").and_then(|e| e.parse().ok()).unwrap_or(0);
        Ok((Self { planner, store, gmm, norm }, Progress { step: loaded.step, epoch }))
    }
}

/// Refuses, before anything is uploaded, parameters that one of the adapter's buffers cannot
/// hold (the store keeps the weights, their EMA and two moments in buffers of this size).
fn fits_adapter(nn: &Nn, layout: &ParamLayout) -> Result<(), NnError> {
    if nn.executor == crate::nn::Executor::Native {
        return Ok(()); // host vectors: the model-size bounds of the config apply, no buffer limit
    }
    let bytes = layout.len() as u64 * 4;
    let most = nn.ctx.limits.max_buffer_size.min(nn.ctx.limits.max_storage_buffer_binding_size as u64);
    if bytes > most {
        return Err(NnError::Checkpoint {
            path: "the configuration".into(),
            msg: format!(
                "its {} parameters need {bytes} bytes per copy, more than the adapter's largest buffer ({most} bytes); choose smaller model.* sizes",
                layout.len()
            ),
        });
    }
    Ok(())
}

/// Refuses, before the store and the training tape are allocated, a model this machine's
/// memory cannot hold while it trains (`memory`): where they live in host memory (the native
/// executor, a software adapter) and the available memory can be read.
fn fits_memory(nn: &Nn, planner: &Planner, layout: &ParamLayout) -> Result<(), NnError> {
    let host = nn.executor == crate::nn::Executor::Native || nn.ctx.adapter.device_type == wgpu::DeviceType::Cpu;
    if !host {
        return Ok(());
    }
    let need = super::memory::training_bytes(planner, layout.len());
    super::memory::check(&planner.cfg, need, crate::util::process::available_memory_bytes()).map_err(NnError::TooLarge)
}

/// Copies the live weights over the EMA copy for the groups `which` selects.
pub fn copy_live_to_ema(nn: &Nn, store: &ParamStore, which: &dyn Fn(&str) -> bool) -> Result<(), NnError> {
    let ema = store.ema.as_ref().expect("planner stores keep an EMA");
    let (p, mut e) = (store.params.read(&nn.ctx)?, ema.read(&nn.ctx)?);
    for r in store.group_runs().iter().filter(|r| which(&r.group)) {
        e[r.offset..r.offset + r.len].copy_from_slice(&p[r.offset..r.offset + r.len]);
    }
    ema.write(&nn.ctx, &e)
}

/// Copies the EMA weights over the live ones (every group): post-training starts its online and
/// behaviour policies from the weights the source plans with.
pub fn copy_ema_to_live(nn: &Nn, store: &ParamStore) -> Result<(), NnError> {
    let ema = store.ema.as_ref().expect("planner stores keep an EMA");
    store.params.write(&nn.ctx, &ema.read(&nn.ctx)?)
}
