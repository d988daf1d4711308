//! What a run of the study is, so that one found under `--out` is reused only when it is the
//! job's: `identity.toml` in every run directory, and `ablation.toml` at the top of the folder,
//! which marks it as an ablation's (ablate trains into no other non-empty folder).
//!
//! A run's identity is its variant and training seed, the digests of the training and the test
//! set (`util::shard::JobId` of each file's bytes), the source seeds it was tested with and the
//! digest of its full resolved configuration (the text of its config.toml). Training depends on
//! the first, configuration and training set; the test tables on the test set and source seeds
//! too. The names of the sets and the test set's size are recorded beside them, not compared.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::error::{StudyError, write_atomic};
use super::jobs::parse_run_name;
use super::spec::Sets;
use crate::model::config::Variant;

/// A run's identity file.
pub const FILE: &str = "identity.toml";
/// The file that marks a folder as an ablation's.
pub const MARKER: &str = "ablation.toml";
/// The folder's own tables: the collecting run's results.md, pdms.png and the baselines'
/// scores.
pub const RESULTS: &str = "results.md";
pub const PLOT: &str = "pdms.png";
pub const BASELINES: &str = "baselines.csv";
/// The identity files' format.
const FORMAT: u32 = 1;

#[derive(Clone, Debug, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Identity {
    pub format: u32,
    pub variant: String,
    pub seed: u64,
    /// Digest of the training set's file.
    pub train_set: String,
    /// Digest of the test set's file.
    pub test_set: String,
    pub source_seeds: Vec<u64>,
    /// Digest of the run's config.toml text (`config_digest`).
    pub config: String,
    pub train_name: String,
    pub test_name: String,
    pub test_scenes: usize,
}

/// The digest of a configuration's TOML text.
pub fn config_digest(text: &str) -> String {
    crate::util::shard::JobId::new("config").option("config.toml", text).hex()
}

fn seeds_text(s: &[u64]) -> String {
    s.iter().map(|x| x.to_string()).collect::<Vec<_>>().join(", ")
}

impl Identity {
    /// The identity of run (`v`, `seed`) of a study on `sets` tested with `source_seeds`, whose
    /// configuration's TOML is `config`.
    pub fn of_job(sets: &Sets, v: Variant, seed: u64, source_seeds: &[u64], config: &str) -> Self {
        Self {
            format: FORMAT,
            variant: v.name().to_owned(),
            seed,
            train_set: sets.train_digest.clone(),
            test_set: sets.test_digest.clone(),
            source_seeds: source_seeds.to_vec(),
            config: config_digest(config),
            train_name: sets.train_name.clone(),
            test_name: sets.test_name.clone(),
            test_scenes: sets.test.len(),
        }
    }

    pub fn path(run: &Path) -> PathBuf {
        run.join(FILE)
    }

    /// The identity recorded in run directory `run`: `None` when it has none, `Err` (why) when
    /// the file does not read as one.
    pub fn read(run: &Path) -> Result<Option<Self>, String> {
        let path = Self::path(run);
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(e) => return Err(format!("has an {FILE} that cannot be read ({e})")),
        };
        let id: Self = toml::from_str(&text)
            .map_err(|e| format!("has an {FILE} that is not one ({})", crate::util::one_line(e.message())))?;
        if id.format != FORMAT {
            return Err(format!("has an {FILE} of format {} (this version reads {FORMAT})", id.format));
        }
        Ok(Some(id))
    }

    /// The file's text: what is compared, then what is only recorded.
    pub fn text(&self) -> String {
        let q = |s: &str| toml::Value::String(s.to_owned()).to_string();
        format!(
            "# The job this run belongs to (feasibleflow ablate): a later ablate reuses the run only\n\
             # while the fields above the blank line are its job's.\n\
             format = {}\nvariant = {}\nseed = {}\n\
             # Digests (util::shard::JobId) of the sets' files and of config.toml's text.\n\
             train_set = {}\ntest_set = {}\nsource_seeds = [{}]\nconfig = {}\n\n\
             # Recorded, not compared.\ntrain_name = {}\ntest_name = {}\ntest_scenes = {}\n",
            self.format,
            q(&self.variant),
            self.seed,
            q(&self.train_set),
            q(&self.test_set),
            seeds_text(&self.source_seeds),
            q(&self.config),
            q(&self.train_name),
            q(&self.test_name),
            self.test_scenes
        )
    }

    pub fn write(&self, run: &Path) -> Result<(), StudyError> {
        write_atomic(&Self::path(run), self.text().as_bytes())
    }

    /// Why a run of this identity was not trained as `job` (whose configuration's text is
    /// `job_config`; the run's own is `run_config`, its config.toml, to name the setting that
    /// differs); `None` when it was.
    pub fn training_differs(&self, job: &Self, run_config: &Path, job_config: &str) -> Option<String> {
        if (self.variant.as_str(), self.seed) != (job.variant.as_str(), job.seed) {
            return Some(format!("is variant {} seed {} by its {FILE}", self.variant, self.seed));
        }
        if self.train_set != job.train_set {
            return Some(format!(
                "was trained on another training set (digest {}, {}; this job's {}, {})",
                self.train_set, self.train_name, job.train_set, job.train_name
            ));
        }
        if self.config != job.config {
            let own = std::fs::read_to_string(run_config).unwrap_or_default();
            let what = first_difference(&own, job_config)
                .unwrap_or_else(|| format!("configuration digest {} vs {}", self.config, job.config));
            return Some(format!("was trained with another configuration ({what})"));
        }
        None
    }

    /// Why a run of this identity's test tables are not `job`'s; `None` when they are.
    pub fn test_differs(&self, job: &Self) -> Option<String> {
        if self.test_set != job.test_set {
            return Some(format!(
                "was tested on another test set (digest {}, {}; this job's {}, {})",
                self.test_set, self.test_name, job.test_set, job.test_name
            ));
        }
        if self.source_seeds != job.source_seeds {
            return Some(format!(
                "was tested with source seeds {} (this job's: {})",
                seeds_text(&self.source_seeds),
                seeds_text(&job.source_seeds)
            ));
        }
        None
    }
}

/// The first line where two config.toml texts differ, with its [section]: "its config.toml has
/// [train] `epochs = 1` where the job's has `epochs = 2`".
pub fn first_difference(own: &str, job: &str) -> Option<String> {
    let (a, b): (Vec<&str>, Vec<&str>) = (own.lines().collect(), job.lines().collect());
    let mut section = String::new();
    for i in 0..a.len().max(b.len()) {
        let (x, y) = (a.get(i).copied(), b.get(i).copied());
        if x == y {
            if let Some(s) = x.filter(|l| l.starts_with('[')) {
                section = format!("{s} ");
            }
            continue;
        }
        let show = |l: Option<&str>| l.map_or("nothing".to_owned(), |l| format!("`{l}`"));
        return Some(format!("its config.toml has {section}{} where the job's has {}", show(x), show(y)));
    }
    None
}

/// What `--out` is before a study writes into it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Folder {
    /// Not there yet.
    New,
    Empty,
    /// Marked by `ablation.toml`.
    Marked,
    /// An ablation from before the marker: only run directories (at least one with a
    /// config.toml) and the study's tables.
    Legacy,
}

/// What `out` is; a file, or a non-empty folder that is not an ablation's, is refused.
pub fn folder(out: &Path) -> Result<Folder, StudyError> {
    if out.is_file() {
        return Err(StudyError::OutIsFile(out.to_path_buf()));
    }
    if !out.exists() {
        return Ok(Folder::New);
    }
    if out.join(MARKER).is_file() {
        return Ok(Folder::Marked);
    }
    let mut names: Vec<(String, bool)> = std::fs::read_dir(out)
        .map_err(StudyError::io(out))?
        .filter_map(|e| e.ok())
        .map(|e| (e.file_name().to_string_lossy().into_owned(), e.path().is_dir()))
        .collect();
    names.sort();
    let Some(first) = names.first() else { return Ok(Folder::Empty) };
    let is_run = |(n, dir): &(String, bool)| *dir && parse_run_name(n).is_some();
    let own = |e: &(String, bool)| is_run(e) || (!e.1 && [RESULTS, PLOT, BASELINES].contains(&e.0.as_str()));
    let refuse =
        |entry: &str| StudyError::NotAnAblation { out: out.to_path_buf(), entry: entry.to_owned(), marker: MARKER };
    if let Some(foreign) = names.iter().find(|e| !own(e)) {
        return Err(refuse(&foreign.0));
    }
    if !names.iter().any(|e| is_run(e) && out.join(&e.0).join("config.toml").is_file()) {
        return Err(refuse(&first.0));
    }
    Ok(Folder::Legacy)
}

/// Creates `out` (with its parents) and marks it as an ablation folder.
pub fn mark(out: &Path) -> Result<(), StudyError> {
    std::fs::create_dir_all(out).map_err(StudyError::io(out))?;
    let marker = out.join(MARKER);
    if marker.is_file() {
        return Ok(());
    }
    write_atomic(
        &marker,
        format!(
            "# feasibleflow ablate: an ablation folder (one run directory per variant and training seed,\n\
             # each with its {FILE}, and the tables). ablate trains into, and tabulates, such a folder.\n\
             format = {FORMAT}\n"
        )
        .as_bytes(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_difference_names_its_section() {
        let own = "preset = \"tiny\"\n\n[train]\nbatch = 4\nepochs = 1\n\n[post]\nepochs = 1\n";
        let job = "preset = \"tiny\"\n\n[train]\nbatch = 4\nepochs = 2\n\n[post]\nepochs = 1\n";
        assert_eq!(
            first_difference(own, job).unwrap(),
            "its config.toml has [train] `epochs = 1` where the job's has `epochs = 2`"
        );
        assert_eq!(first_difference(own, own), None);
        assert_eq!(first_difference("", "a = 1").unwrap(), "its config.toml has nothing where the job's has `a = 1`");
    }
}
