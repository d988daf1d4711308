//! What an ablation study is: its variants, training seeds, source seeds and the configuration
//! of every run (`Study`), and the two scene sets it trains and tests on (`Sets`), with the
//! digests a run's identity records.

use std::collections::BTreeMap;
use std::path::Path;

use super::error::StudyError;
use super::jobs::run_name;
use crate::model::config::{Config, Variant};
use crate::scene::Sample;
use crate::train::{RunDir, post};

/// Every variant's configuration for the study: `preset`, then the TOML `config`, then each
/// `--set`: `KEY=VALUE` for every variant, `VARIANT:KEY=VALUE` for that variant only (after the
/// shared ones). A variant prefix must name one of `variants`.
pub fn variant_configs(
    preset: &str,
    config: Option<&Path>,
    sets: &[String],
    variants: &[Variant],
) -> Result<BTreeMap<Variant, Config>, StudyError> {
    let mut shared = Vec::new();
    let mut own: Vec<(Variant, String)> = Vec::new();
    for s in sets {
        match s.split_once(':') {
            Some((v, kv)) if !v.contains('=') => own.push((v.parse::<Variant>()?, kv.to_owned())),
            _ => shared.push(s.clone()),
        }
    }
    if let Some((v, _)) = own.iter().find(|(v, _)| !variants.contains(v)) {
        return Err(StudyError::SetForOtherVariant(v.name()));
    }
    let mut configs = BTreeMap::new();
    for &v in variants {
        let mut sets = shared.clone();
        sets.extend(own.iter().filter(|(w, _)| *w == v).map(|(_, kv)| kv.clone()));
        configs.insert(v, Config::from_options(Some(preset), config, &sets, Some(v), None)?);
    }
    Ok(configs)
}

/// What the study trains and tests.
pub struct Study<'a> {
    /// One run directory per variant and seed (`m1-s0/` ...), results.md and pdms.png.
    pub out: &'a Path,
    /// In table order; a post-trained variant needs its source before it.
    pub variants: &'a [Variant],
    /// Training seeds 0 .. seeds - 1 per variant.
    pub seeds: u64,
    /// The configuration of each variant's runs (its seed set per run); a post-trained variant
    /// takes its source's, with its own `post.*` settings.
    pub configs: BTreeMap<Variant, Config>,
    /// The source seeds every run is tested with (the test figures are their mean).
    pub source_seeds: &'a [u64],
}

impl Study<'_> {
    pub fn run_dir(&self, v: Variant, seed: u64) -> RunDir {
        RunDir::new(self.out.join(run_name(v, seed)))
    }

    /// A post-trained variant needs its source earlier in the list, and every run a source
    /// seed.
    pub fn check(&self) -> Result<(), StudyError> {
        if self.source_seeds.is_empty() {
            return Err(StudyError::NoSourceSeeds);
        }
        for (i, v) in self.variants.iter().enumerate() {
            if let Some(src) = v.post_source() {
                if !self.variants[..i].contains(&src) {
                    return Err(StudyError::PostBeforeSource { variant: v.name(), from: src.name() });
                }
            }
        }
        Ok(())
    }

    pub fn config_of(&self, v: Variant) -> Config {
        let mut cfg =
            self.configs.get(&v).cloned().unwrap_or_else(|| self.configs.values().next().cloned().unwrap_or_default());
        cfg.variant = v;
        cfg
    }

    /// The full configuration run (v, seed) trains with: its variant's with the seed; a
    /// post-trained variant's is its source run's with its own `post.*` settings (what
    /// `posttrain` resolves from the source's checkpoint).
    pub fn job_config(&self, v: Variant, seed: u64) -> Result<Config, StudyError> {
        let mut cfg = self.config_of(v);
        cfg.seed = seed;
        if let Some(src) = v.post_source() {
            let mut source = self.config_of(src);
            source.seed = seed;
            cfg = post::resolve(&source, &post_sets(&self.config_of(v)))?;
        }
        Ok(cfg)
    }
}

/// The `post.*` settings of `cfg` as `--set` overrides (a post-trained variant's own, over its
/// source's configuration).
pub fn post_sets(cfg: &Config) -> Vec<String> {
    let p = &cfg.post;
    vec![
        format!("post.epochs={}", p.epochs),
        format!("post.batch={}", p.batch),
        format!("post.lr={:e}", p.lr),
        format!("post.scale_lr={:e}", p.scale_lr),
        format!("post.sigma0={}", p.sigma0),
        format!("post.sources={}", p.sources),
        format!("post.log_every={}", p.log_every),
    ]
}

/// The study's training and test sets, read whole, with their digests (`util::shard::JobId` of
/// the file's bytes: the one `train` records in a run's scenes.digest) and names.
pub struct Sets {
    pub train: Vec<Sample>,
    pub test: Vec<Sample>,
    pub train_digest: String,
    pub test_digest: String,
    /// The training set's file name (not its folder).
    pub train_name: String,
    /// The test set as given (the tables' title names it so).
    pub test_name: String,
}

/// A scene file's digest: `util::shard::JobId` of its bytes.
pub fn set_digest(path: &Path) -> Result<String, StudyError> {
    Ok(crate::util::shard::JobId::new("scenes").input(path).map_err(StudyError::io(path))?.hex())
}

impl Sets {
    /// Reads both sets (`None`: not given), refusing one set given as both, or an empty one.
    pub fn read(train: Option<&Path>, test: Option<&Path>) -> Result<Self, StudyError> {
        let (Some(train), Some(test)) = (train, test) else { return Err(StudyError::NoSets) };
        if crate::util::output::same_file(train, test) {
            return Err(StudyError::SameSet { train: train.to_path_buf(), test: test.to_path_buf() });
        }
        let read =
            |p: &Path| crate::scene::io::read_all(p).map_err(|error| StudyError::Set { path: p.to_path_buf(), error });
        let (train_set, test_set) = (read(train)?, read(test)?);
        if train_set.is_empty() || test_set.is_empty() {
            return Err(StudyError::EmptySet);
        }
        let name = train.file_name().map_or_else(|| train.display().to_string(), |n| n.to_string_lossy().into_owned());
        Ok(Self {
            train: train_set,
            test: test_set,
            train_digest: set_digest(train)?,
            test_digest: set_digest(test)?,
            train_name: name,
            test_name: test.display().to_string(),
        })
    }
}
