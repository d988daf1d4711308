//! A run directory: the one place that names its files. `train` and `posttrain` write
//! config.toml (the resolved configuration), checkpoint.safetensors (after every epoch),
//! metrics.csv and losses.png; `ablate` adds its test tables to each run it trains.

use std::path::{Path, PathBuf};

use crate::model::config::{Config, ConfigError, Variant};
use crate::nn::NnError;
use crate::scene::io::SceneIoError;

/// What the run directory's checks report, in the words of the options of the commands that
/// name a run (`train` and `posttrain`'s `--out`, `--resume`, `--scenes`; `--model` elsewhere).
#[derive(Debug, thiserror::Error)]
pub enum RunDirError {
    #[error(transparent)]
    Config(#[from] ConfigError),
    #[error(transparent)]
    SceneIo(#[from] SceneIoError),
    #[error(transparent)]
    Nn(#[from] NnError),
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// A configuration file of a run (or given to one) that does not resolve.
    #[error("{}: {source}", path.display())]
    RunConfig { path: PathBuf, source: ConfigError },
    #[error("--out {} is a file, not a run directory", .0.display())]
    OutIsFile(PathBuf),
    #[error("{} is not empty (use --resume to continue the run there, or another --out)", .0.display())]
    NotEmpty(PathBuf),
    #[error(
        "--resume: {} is not the scene set {} was trained on ({recorded}); resume with that set, or train a new run",
        given.display(),
        run.display()
    )]
    OtherScenes { run: PathBuf, given: PathBuf, recorded: String },
    #[error(
        "--scenes {} is not the set {} was trained on ({recorded}); post-training holds out the source's validation scenes, so give it that set",
        given.display(),
        source_run.display()
    )]
    NotSourceScenes { source_run: PathBuf, given: PathBuf, recorded: String },
    #[error("{} holds no scenes", .0.display())]
    NoScenes(PathBuf),
    #[error("{}: no planner checkpoint there (train one with `feasibleflow train`)", .0.display())]
    NoPlanner(PathBuf),
    #[error(
        "--resume: {} has no checkpoint yet (its run stopped before its first epoch ended); start it again without --resume, which replaces what it left",
        .0.display()
    )]
    NoCheckpointYet(PathBuf),
    #[error("{}: one of a run directory's own files; write the output elsewhere", .0.display())]
    RunsOwnFile(PathBuf),
    #[error("{}: another process is writing this run now (train or posttrain); wait for it, or use another --out", .0.display())]
    Busy(PathBuf),
    #[error("--out {}: its folder {} does not exist (create it first)", out.display(), parent.display())]
    NoParent { out: PathBuf, parent: PathBuf },
    #[error("--resume: {}: {source}", path.display())]
    NoRunConfig { path: PathBuf, source: std::io::Error },
    #[error("--resume uses the run's own {}; {why}", path.display())]
    ResumeChanges { path: PathBuf, why: &'static str },
}

impl RunDirError {
    /// An I/O failure on `path`.
    pub fn io(path: &Path) -> impl FnOnce(std::io::Error) -> Self + '_ {
        move |source| RunDirError::Io { path: path.to_path_buf(), source }
    }
}

/// Writes `bytes` to `path` whole or not at all (the run directory's own files).
fn write_whole(path: &Path, bytes: &[u8]) -> Result<(), RunDirError> {
    crate::util::atomic::write_whole(path, bytes).map_err(RunDirError::io(path))
}

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunDir {
    dir: PathBuf,
}

impl RunDir {
    /// One line when the run's checkpoint was trained on another executor than `now` (a
    /// missing or unreadable checkpoint is the resume's own error to report).
    pub fn other_executor(&self, now: crate::nn::Executor) -> Option<String> {
        let before = crate::model::runtime::Model::trained_on(&self.checkpoint()).ok().flatten()?;
        (before != now.name()).then(|| {
            format!("resuming a run trained on the {before} executor on the {now} executor: it goes on from the checkpoint (the two differ by float rounding)")
        })
    }

    const CONFIG: &'static str = "config.toml";
    const CHECKPOINT: &'static str = "checkpoint.safetensors";
    const METRICS: &'static str = "metrics.csv";
    const PLOT: &'static str = "losses.png";
    const EVAL: &'static str = "eval.csv";
    const SELECTORS: &'static str = "selectors.csv";
    const RANKER: &'static str = "ranker.csv";
    const FIELD: &'static str = "field.csv";
    const TIMING: &'static str = "timing.csv";
    const SCENES: &'static str = "scenes.digest";

    pub fn new(dir: impl Into<PathBuf>) -> Self {
        Self { dir: dir.into() }
    }

    /// The checkpoint a `--model` argument names: a run directory's, or the file itself.
    pub fn checkpoint_of(model: &Path) -> PathBuf {
        if model.is_dir() { Self::new(model).checkpoint() } else { model.to_path_buf() }
    }

    /// The training set `scenes` of a run here and its digest (`util::shard::JobId` of its
    /// bytes); on `resume`, checked against the set the run recorded.
    pub fn scenes(&self, scenes: &Path, resume: bool) -> Result<(Vec<crate::scene::Sample>, String), RunDirError> {
        let samples = crate::scene::io::read_all(scenes)?;
        if samples.is_empty() {
            return Err(RunDirError::NoScenes(scenes.to_path_buf()));
        }
        let digest = crate::util::shard::JobId::new("scenes").input(scenes).map_err(RunDirError::io(scenes))?.hex();
        if resume {
            self.check_scenes(&digest, scenes)?;
        }
        Ok((samples, digest))
    }

    /// Starts a new run in its claimed directory (`claim`): config.toml and the digest of its
    /// set `scenes` (on failure the claim removes them again).
    pub fn start(&self, _claim: &RunClaim, cfg: &Config, digest: &str, scenes: &Path) -> Result<(), RunDirError> {
        write_whole(&self.config(), cfg.to_toml().as_bytes())?;
        self.record_scenes(digest, scenes)
    }

    /// The planner file a `--model` argument names (`checkpoint_of`) and its configuration,
    /// read without touching the device: what a planning command checks first.
    pub fn planner(model: &Path) -> Result<(PathBuf, Config), RunDirError> {
        let ckpt = Self::checkpoint_of(model);
        if !ckpt.exists() {
            return Err(RunDirError::NoPlanner(ckpt));
        }
        Self::check_regular(&ckpt)?;
        let cfg = crate::model::Model::read_config(&ckpt)?;
        Ok((ckpt, cfg))
    }

    pub fn path(&self) -> &Path {
        &self.dir
    }

    pub fn config(&self) -> PathBuf {
        self.dir.join(Self::CONFIG)
    }

    pub fn checkpoint(&self) -> PathBuf {
        self.dir.join(Self::CHECKPOINT)
    }

    pub fn metrics(&self) -> PathBuf {
        self.dir.join(Self::METRICS)
    }

    pub fn plot(&self) -> PathBuf {
        self.dir.join(Self::PLOT)
    }

    /// `ablate`: the test scores of the run's plans under its own selector.
    pub fn eval(&self) -> PathBuf {
        self.dir.join(Self::EVAL)
    }

    /// `ablate`: the mean test scores under each selector on the run's one slate.
    pub fn selectors(&self) -> PathBuf {
        self.dir.join(Self::SELECTORS)
    }

    /// `ablate`: the outcome ranker against the exact values on the test slates.
    pub fn ranker(&self) -> PathBuf {
        self.dir.join(Self::RANKER)
    }

    /// `ablate`: the field's accuracy and AUC on the test set per source seed.
    pub fn field(&self) -> PathBuf {
        self.dir.join(Self::FIELD)
    }

    /// The per-epoch probe (`train.probe_batches`).
    pub fn probes(&self) -> PathBuf {
        self.dir.join("probe.csv")
    }

    /// `ablate`: the training's wall time and load average.
    pub fn timing(&self) -> PathBuf {
        self.dir.join(Self::TIMING)
    }

    /// The digest of the scene set the run trains on (`train`, `posttrain`), so that
    /// `--resume` refuses another set.
    pub fn scenes_digest(&self) -> PathBuf {
        self.dir.join(Self::SCENES)
    }

    /// Records `digest` (of the scene file `scenes`) as the run's training set, with the file's
    /// name (not its folder, so the record does not depend on where the run was made).
    pub fn record_scenes(&self, digest: &str, scenes: &Path) -> Result<(), RunDirError> {
        let name =
            scenes.file_name().map_or_else(|| scenes.display().to_string(), |n| n.to_string_lossy().into_owned());
        write_whole(&self.scenes_digest(), format!("{digest}  {name}\n").as_bytes())
    }

    /// `--resume`: the scene set must be the one the run recorded (a run from before the record
    /// existed is not checked).
    pub fn check_scenes(&self, digest: &str, scenes: &Path) -> Result<(), RunDirError> {
        let path = self.scenes_digest();
        let Ok(text) = std::fs::read_to_string(&path) else { return Ok(()) };
        let (own, named) = text.trim_end().split_once("  ").unwrap_or((text.trim_end(), "?"));
        if own != digest {
            return Err(RunDirError::OtherScenes {
                run: self.dir.clone(),
                given: scenes.to_path_buf(),
                recorded: named.to_owned(),
            });
        }
        Ok(())
    }

    /// `posttrain`: the scene set must be the one the source run (this directory) trained on,
    /// when it recorded one.
    pub fn check_source_scenes(&self, scenes: &Path) -> Result<(), RunDirError> {
        let Ok(text) = std::fs::read_to_string(self.scenes_digest()) else { return Ok(()) };
        let digest = crate::util::shard::JobId::new("scenes").input(scenes).map_err(RunDirError::io(scenes))?.hex();
        let (own, named) = text.trim_end().split_once("  ").unwrap_or((text.trim_end(), "?"));
        if own != digest {
            return Err(RunDirError::NotSourceScenes {
                source_run: self.dir.clone(),
                given: scenes.to_path_buf(),
                recorded: named.to_owned(),
            });
        }
        Ok(())
    }

    /// After a failure before the run's first checkpoint: removes what the run wrote (its
    /// config.toml, scene digest, metrics.csv and losses.png), and the directory itself when
    /// `created` and then empty, so that a retry finds it as it was. A run with a checkpoint
    /// is kept whole for `--resume`.
    pub fn discard_unstarted(&self, created: bool) {
        if self.checkpoint().exists() {
            return;
        }
        for f in [Self::CONFIG, Self::SCENES, Self::METRICS, Self::PLOT] {
            let _ = std::fs::remove_file(self.dir.join(f));
        }
        if created {
            let _ = std::fs::remove_dir(&self.dir);
        }
    }

    /// Makes this process the run's one writer, before anything in it is read or written: an
    /// exclusive lock on the directory (`flock`, which the kernel releases when the process ends,
    /// however it ends), so that a second `train` or `posttrain` into it is refused at once. A
    /// new run (`resume` false) needs a missing directory in an existing folder (as every
    /// output), an empty one, or one holding only what a run that died before its first
    /// checkpoint left (config.toml, scenes.digest, metrics.csv, losses.png), which is removed,
    /// saying so. A resumed run needs its checkpoint. Dropping the claim of a new run that never
    /// wrote a checkpoint removes what it wrote ([`RunDir::discard_unstarted`]).
    pub fn claim(&self, resume: bool) -> Result<RunClaim, RunDirError> {
        self.check_not_file()?;
        let mut created = false;
        if !resume {
            let parent = match self.dir.parent() {
                Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
                _ => PathBuf::from("."),
            };
            if !parent.is_dir() {
                return Err(RunDirError::NoParent { out: self.dir.clone(), parent });
            }
            match std::fs::create_dir(&self.dir) {
                Ok(()) => created = true,
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
                Err(e) => return Err(RunDirError::io(&self.dir)(e)),
            }
        }
        let dir = std::fs::File::open(&self.dir).map_err(RunDirError::io(&self.dir))?;
        match dir.try_lock() {
            Ok(()) => {}
            Err(std::fs::TryLockError::WouldBlock) => return Err(RunDirError::Busy(self.dir.clone())),
            Err(std::fs::TryLockError::Error(e)) => return Err(RunDirError::io(&self.dir)(e)),
        }
        // Cleans up only once the directory is known to be this run's (set at the end).
        let mut claim = RunClaim { _lock: dir, run: self.clone(), created, new: false };
        if resume {
            if !self.checkpoint().exists() {
                return Err(RunDirError::NoCheckpointYet(self.dir.clone()));
            }
            return Ok(claim);
        }
        let mut names: Vec<String> = std::fs::read_dir(&self.dir)
            .map_err(RunDirError::io(&self.dir))?
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        let leftover = |n: &String| [Self::CONFIG, Self::SCENES, Self::METRICS, Self::PLOT].contains(&n.as_str());
        if !names.iter().all(leftover) {
            // Not ours to drop: the claim of a directory this run did not make removes nothing.
            return Err(RunDirError::NotEmpty(self.dir.clone()));
        }
        if !names.is_empty() {
            eprintln!(
                "note: {} holds what a run that stopped before its first checkpoint left ({}); replacing it",
                self.dir.display(),
                names.join(", ")
            );
            for n in &names {
                std::fs::remove_file(self.dir.join(n)).map_err(RunDirError::io(&self.dir.join(n)))?;
            }
        }
        claim.new = true;
        Ok(claim)
    }

    /// Refuses an output `out` that is one of a run directory's own files (its config.toml,
    /// checkpoint, metrics, plot, scene digest or an ablation table, in a folder holding a
    /// config.toml or a checkpoint): `export --out RUN/config.toml` replaced the run's config.
    pub fn refuse_own_file(out: &Path) -> Result<(), RunDirError> {
        let own = [
            Self::CONFIG,
            Self::CHECKPOINT,
            Self::METRICS,
            Self::PLOT,
            Self::SCENES,
            Self::EVAL,
            Self::SELECTORS,
            Self::RANKER,
            Self::FIELD,
            Self::TIMING,
        ];
        let name = out.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let dir = match out.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let run = Self::new(&dir);
        if own.contains(&name.as_str()) && (run.config().is_file() || run.checkpoint().is_file()) {
            return Err(RunDirError::RunsOwnFile(out.to_path_buf()));
        }
        Ok(())
    }

    /// A checkpoint is read whole: it must be a regular file (not /dev/zero, a FIFO, ...).
    pub fn check_regular(ckpt: &Path) -> Result<(), RunDirError> {
        match std::fs::metadata(ckpt) {
            Ok(m) if !m.is_file() => Err(RunDirError::Io {
                path: ckpt.to_path_buf(),
                source: std::io::Error::other("not a regular file (a device, FIFO or socket); give a checkpoint file"),
            }),
            _ => Ok(()),
        }
    }

    /// Refuses a file where the directory should be.
    pub fn check_not_file(&self) -> Result<(), RunDirError> {
        if self.dir.is_file() { Err(RunDirError::OutIsFile(self.dir.clone())) } else { Ok(()) }
    }

    /// A new run needs a new or empty directory.
    pub fn check_new(&self) -> Result<(), RunDirError> {
        self.check_not_file()?;
        if self.dir.is_dir() && std::fs::read_dir(&self.dir).map_err(RunDirError::io(&self.dir))?.next().is_some() {
            return Err(RunDirError::NotEmpty(self.dir.clone()));
        }
        Ok(())
    }

    /// The run's own configuration (its config.toml).
    pub fn own_config(&self) -> Result<Config, RunDirError> {
        let path = self.config();
        let text =
            std::fs::read_to_string(&path).map_err(|source| RunDirError::NoRunConfig { path: path.clone(), source })?;
        Config::written(&text).map_err(|source| RunDirError::RunConfig { path, source })
    }

    /// The configuration `--resume` continues with: the run's own, which `asked` (what the
    /// options give, when any) must equal (`why` says what would change it); the run must
    /// have a checkpoint.
    pub fn resume_config(&self, asked: Option<&Config>, why: &'static str) -> Result<Config, RunDirError> {
        let own = self.own_config()?;
        if asked.is_some_and(|a| *a != own) {
            return Err(RunDirError::ResumeChanges { path: self.config(), why });
        }
        if !self.checkpoint().exists() {
            return Err(RunDirError::NoCheckpointYet(self.dir.clone()));
        }
        Ok(own)
    }

    /// Creates the directory (and its parents) with `cfg` as its config.toml.
    pub fn create(&self, cfg: &Config) -> Result<(), RunDirError> {
        std::fs::create_dir_all(&self.dir).map_err(RunDirError::io(&self.dir))?;
        write_whole(&self.config(), cfg.to_toml().as_bytes())
    }
    /// The configuration of a `train` run here: a new run's from the options (`preset`, the
    /// TOML `config`, the `sets`, `variant`, `seed`; the directory must be new or empty), a
    /// resumed run's own config.toml, refused when options are given that would change it.
    pub fn train_config(
        &self,
        resume: bool,
        preset: Option<&str>,
        config: Option<&Path>,
        sets: &[String],
        variant: Option<Variant>,
        seed: Option<u64>,
    ) -> Result<Config, RunDirError> {
        if !resume {
            // Whether the directory can hold a new run is the claim's to say (`claim`).
            let cfg = Config::from_options(preset, config, sets, variant, seed)?;
            self.check_not_file()?;
            return Ok(cfg);
        }
        let asked = preset.is_some() || config.is_some() || !sets.is_empty() || variant.is_some() || seed.is_some();
        let asked = if asked {
            let own = self.own_config()?;
            Some(Config::from_options(preset.or(Some(&own.preset)), config, sets, variant, seed)?)
        } else {
            None
        };
        self.resume_config(asked.as_ref(), "the options given would change it")
    }
}

/// A run's one writer ([`RunDir::claim`]): held for as long as the process trains it.
pub struct RunClaim {
    _lock: std::fs::File,
    run: RunDir,
    created: bool,
    new: bool,
}

impl Drop for RunClaim {
    fn drop(&mut self) {
        // Before the lock goes (the fields drop after this): no one else can be in it yet.
        if self.new {
            self.run.discard_unstarted(self.created);
        }
    }
}
