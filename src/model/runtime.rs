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

/// The metadata value that marks a planner checkpoint.
pub const FORMAT: &str = "feasibleflow-planner-1";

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
        let mut store = ParamStore::upload(&nn.ctx, &layout)?;
        store.enable_ema(&nn.ctx);
        Ok(Self { planner, store, gmm, norm })
    }

    pub fn cfg(&self) -> &Config {
        &self.planner.cfg
    }

    /// Writes the full checkpoint (weights, EMA, moments, mixture, normalisation, config).
    pub fn save(&self, nn: &Nn, progress: Progress, path: &Path) -> Result<(), NnError> {
        let [means, spread, weights] = self.gmm.to_flat();
        let k = self.gmm.k;
        let extras = [
            ExtraTensor { name: "gmm.means".into(), shape: vec![k, ACTION_DIM], data: means },
            ExtraTensor { name: "gmm.spread".into(), shape: vec![k, ACTION_DIM], data: spread },
            ExtraTensor { name: "gmm.weights".into(), shape: vec![k], data: weights },
            ExtraTensor { name: "action.norm".into(), shape: vec![2, ACTION_DIM], data: self.norm.to_flat() },
        ];
        let meta = [
            ("model", FORMAT.to_owned()),
            ("config", self.cfg().to_toml()),
            ("variant", self.cfg().variant.name().to_owned()),
            ("epoch", progress.epoch.to_string()),
        ];
        checkpoint::save(&nn.ctx, &self.store, progress.step, &meta, &extras, path)
    }

    /// Reads the configuration a checkpoint was trained with (without building anything).
    pub fn read_config(path: &Path) -> Result<Config, NnError> {
        let meta = checkpoint::read_meta(path)?;
        if meta.get("model").map(String::as_str) != Some(FORMAT) {
            return Err(bad(path, "not a feasibleflow planner checkpoint"));
        }
        let text = meta.get("config").ok_or_else(|| bad(path, "metadata has no config"))?;
        Config::resolve(None, Some(text), &[]).map_err(|e| bad(path, e.to_string()))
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
        let mut store = ParamStore::upload(&nn.ctx, &layout)?;
        store.enable_ema(&nn.ctx);
        let loaded = checkpoint::load(&nn.ctx, &mut store, path)?;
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
