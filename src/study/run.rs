//! Running the study. First, before any work and without the device, what every run of the
//! study's jobs (or of one `--shard`'s) needs, from what `--out` holds (`Study::prepare`): a
//! run is reused only when its `identity.toml` is its job's; one of another identity, or of
//! none (from before identities), is refused with the reason, or retrained with `--force`; a
//! trained run tested on another test set is retested from its checkpoint, and refused when
//! only its small outputs are there. Then the work (`Study::run`): each run trained (or
//! resumed from its last epoch checkpoint) and tested, its identity written first and its
//! eval.csv last; and, without `--shard`, the baselines and the tables of every run.

use std::time::Instant;

use super::error::{StudyError, write_atomic};
use super::evaluate::test_run;
use super::identity::{self, Identity};
use super::jobs::{Job, jobs, of_shard, run_name};
use super::spec::{Sets, Study, post_sets};
use super::table::{Tabulation, baselines, write_baselines};
use crate::model::Model;
use crate::model::config::Variant;
use crate::nn::Nn;
use crate::scene::Sample;
use crate::train::{Event, RunDir, post, split, time_steps};
use crate::util::shard::Shard;

/// What a run of a job needs, from what its directory under `--out` holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    /// Tested, and its identity is the job's: tabulated as it is (no checkpoint needed).
    Reuse,
    /// Trained (timing.csv and the checkpoint are there) but not tested, or tested on another
    /// test set or source seeds: tested from its checkpoint.
    Test,
    /// Its training stopped after an epoch: resumed from its checkpoint, then tested.
    Resume,
    /// Nothing of it yet (or only what a run that stopped before its first checkpoint left).
    Train,
    /// Of another identity, or of none, with `--force`: its files removed, then trained.
    Retrain,
}

impl Action {
    pub fn trains(self) -> bool {
        matches!(self, Action::Resume | Action::Train | Action::Retrain)
    }
}

/// One run of a job, with what it needs.
pub struct Planned {
    pub variant: Variant,
    pub seed: u64,
    pub action: Action,
    /// Why a run found there is retested or retrained.
    pub note: Option<String>,
    /// The job's configuration (config.toml's text) and identity.
    config: String,
    identity: Identity,
}

/// The jobs a call does, each with its number in the whole list and its runs.
pub struct Plan {
    pub shard: Option<Shard>,
    pub total_jobs: usize,
    pub jobs: Vec<(usize, Job, Vec<Planned>)>,
}

/// What run directory `run` holds, against its job's identity `want` (configuration text
/// `config`): the action, with a note; `Err` is why it cannot be reused (nor retested).
fn classify(run: &RunDir, want: &Identity, config: &str) -> Result<(Action, Option<String>), String> {
    let dir = run.path();
    match std::fs::read_dir(dir).map(|mut entries| entries.next().is_none()) {
        Err(_) if !dir.exists() => return Ok((Action::Train, None)),
        Err(e) => return Err(format!("cannot be read ({e})")),
        Ok(true) => return Ok((Action::Train, None)),
        Ok(false) => {}
    }
    let have = match Identity::read(dir)? {
        Some(id) => id,
        None => {
            return Err(format!(
                "predates run identities (it has no {}), so what it was trained and tested on is unknown",
                identity::FILE
            ));
        }
    };
    if let Some(why) = have.training_differs(want, &run.config(), config) {
        return Err(why);
    }
    let (checkpoint, trained, tested) = (run.checkpoint().exists(), run.timing().exists(), run.eval().exists());
    let other_test = have.test_differs(want);
    match (tested, other_test) {
        (true, None) => Ok((Action::Reuse, None)),
        (_, why) if checkpoint && trained => {
            Ok((Action::Test, why.map(|w| format!("{w}: retesting it from its checkpoint"))))
        }
        (_, _) if checkpoint => Ok((Action::Resume, None)),
        (true, Some(why)) => Err(format!("{why}, and has no checkpoint to retest from")),
        (false, _) if trained => Err("finished training but holds neither its test tables nor its checkpoint".into()),
        (false, _) => Ok((Action::Train, None)),
    }
}

/// Makes this process the one writer of run directory `run` (created if need be) while the
/// returned lock is held: another ablate on the same run (a shard given twice, a collecting run
/// started before its shards ended) is refused at once.
fn claim(run: &RunDir) -> Result<std::fs::File, StudyError> {
    let dir = run.path();
    std::fs::create_dir_all(dir).map_err(StudyError::io(dir))?;
    let lock = std::fs::File::open(dir).map_err(StudyError::io(dir))?;
    match lock.try_lock() {
        Ok(()) => Ok(lock),
        Err(std::fs::TryLockError::WouldBlock) => Err(StudyError::Busy(dir.to_path_buf())),
        Err(std::fs::TryLockError::Error(e)) => Err(StudyError::io(dir)(e)),
    }
}

/// Removes a run's own files (what train, posttrain and the study write there), keeping
/// anything else.
fn remove_run_files(run: &RunDir) -> Result<(), StudyError> {
    let files = [
        run.eval(),
        Identity::path(run.path()),
        run.selectors(),
        run.ranker(),
        run.field(),
        run.timing(),
        run.checkpoint(),
        run.metrics(),
        run.plot(),
        run.config(),
        run.scenes_digest(),
    ];
    for f in files {
        match std::fs::remove_file(&f) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(StudyError::io(&f)(e)),
            _ => {}
        }
    }
    Ok(())
}

impl Study<'_> {
    /// What every run of the jobs of `shard` (all jobs without one) needs, from what `--out`
    /// holds; refuses (one line: the first run, and how many more) a folder that is not an
    /// ablation's, and every run whose identity is not its job's, unless `force`. Reads and
    /// writes nothing else.
    pub fn prepare(&self, sets: &Sets, shard: Option<Shard>, force: bool) -> Result<Plan, StudyError> {
        self.check()?;
        identity::folder(self.out)?;
        let all = jobs(self.variants, self.seeds);
        let total_jobs = all.len();
        let mine = match shard {
            Some(s) => of_shard(all, s),
            None => all.into_iter().enumerate().collect(),
        };
        let mut refused: Vec<StudyError> = Vec::new();
        let mut planned = Vec::new();
        for (j, job) in mine {
            let mut runs = Vec::new();
            for &v in &job.runs {
                let config = self.job_config(v, job.seed)?.to_toml();
                let want = Identity::of_job(sets, v, job.seed, self.source_seeds, &config);
                let (action, note) = match classify(&self.run_dir(v, job.seed), &want, &config) {
                    Ok(a) => a,
                    Err(why) if force => (Action::Retrain, Some(format!("{why}: retraining it (--force)"))),
                    Err(why) => {
                        refused.push(StudyError::OtherRun { run: run_name(v, job.seed), why, more: 0 });
                        (Action::Reuse, None)
                    }
                };
                runs.push(Planned { variant: v, seed: job.seed, action, note, config, identity: want });
            }
            self.check_source(&mut runs, force, &mut refused);
            planned.push((j, job, runs));
        }
        if refused.is_empty() {
            return Ok(Plan { shard, total_jobs, jobs: planned });
        }
        let more = refused.len() - 1;
        let mut first = refused.swap_remove(0);
        if let StudyError::OtherRun { more: m, .. } = &mut first {
            *m = more;
        }
        Err(first)
    }

    /// A post-trained run that trains needs its source's checkpoint: a source that is only
    /// reused may have left it elsewhere (its small outputs alone were carried over).
    fn check_source(&self, runs: &mut [Planned], force: bool, refused: &mut Vec<StudyError>) {
        let Some((source, post)) = runs.split_first_mut() else { return };
        let needed = post.iter().find(|p| p.action.trains());
        let Some(p) = needed else { return };
        if source.action != Action::Reuse || self.run_dir(source.variant, source.seed).checkpoint().exists() {
            return;
        }
        let (run, source_run) = (run_name(p.variant, p.seed), run_name(source.variant, source.seed));
        if force {
            source.action = Action::Retrain;
            source.note =
                Some(format!("its checkpoint is not here and {run} post-trains from it: retraining it (--force)"));
        } else {
            refused.push(StudyError::NoSourceCheckpoint { run, source_run });
        }
    }

    /// Does what `plan` says (the runs in job order), saying so through `say`; without a
    /// shard, then scores the baselines and writes results.md, pdms.png and baselines.csv, and
    /// returns the tables. A shard writes no tables: a later call without `--shard` collects.
    pub fn run(
        &self,
        nn: &Nn,
        sets: &Sets,
        plan: &Plan,
        say: &mut dyn FnMut(String),
    ) -> Result<Option<String>, StudyError> {
        identity::mark(self.out)?;
        let runs: Vec<&Planned> = plan.jobs.iter().flat_map(|j| &j.2).collect();
        let todo: Vec<&Planned> = runs.iter().copied().filter(|r| r.action != Action::Reuse).collect();
        let training: Vec<(Variant, u64)> =
            todo.iter().filter(|r| r.action.trains()).map(|r| (r.variant, r.seed)).collect();
        // Say up front what is left and how long it takes: one timed step per variant.
        let estimate = self.estimate(nn, &sets.train, &training)?;
        let scope = match plan.shard {
            Some(s) => {
                let list: Vec<String> = plan.jobs.iter().map(|(j, job, _)| format!("{j} ({})", job.name())).collect();
                format!("shard {s}: jobs {} of {}; ", list.join(", "), plan.total_jobs)
            }
            None => String::new(),
        };
        say(format!(
            "{scope}{} of {} runs to do; about {:.0} min of training at this machine's current speed (steps only, +15 % for epoch work), then {} test evaluation{} per run",
            todo.len(),
            runs.len(),
            estimate / 60.0,
            self.source_seeds.len(),
            if self.source_seeds.len() == 1 { "" } else { "s" }
        ));
        let started = Instant::now();
        for (i, r) in todo.iter().enumerate() {
            let resume = r.action == Action::Resume;
            let (v, seed) = (r.variant, r.seed);
            say(format!(
                "[{}/{}] {} seed {seed}{}",
                i + 1,
                todo.len(),
                v.name(),
                if resume { " (resuming)" } else { "" }
            ));
            if let Some(note) = &r.note {
                say(format!("  {}: {note}", run_name(v, seed)));
            }
            let run = self.run_dir(v, seed);
            let _one_writer = claim(&run)?;
            let t = Instant::now();
            let steps = self.ready(nn, sets, &run, r, say)?;
            let pdms = test_run(nn, &run, v, &sets.test, self.source_seeds)?;
            say(format!(
                "  trained {steps} steps in {:.0} s; test PDMS {pdms:.1} (mean of {} source seeds; {:.0} min so far)",
                t.elapsed().as_secs_f64(),
                self.source_seeds.len(),
                started.elapsed().as_secs_f64() / 60.0
            ));
        }
        if let Some(s) = plan.shard {
            say(format!(
                "shard {s} done; `feasibleflow ablate` with the same options and no --shard tabulates all {} jobs",
                plan.total_jobs
            ));
            return Ok(None);
        }
        let rows = baselines(&sets.test)?;
        write_baselines(self.out, &sets.test_digest, &rows)?;
        let table = Tabulation {
            out: self.out,
            variants: self.variants,
            seeds: self.seeds,
            source_seeds: self.source_seeds.to_vec(),
            test_name: sets.test_name.clone(),
            test_scenes: sets.test.len(),
            baselines: Some(rows),
        };
        Ok(Some(table.write()?))
    }

    /// Readies run `r` for its test: its stale files removed (all of them to retrain, the test
    /// tables to retest), its identity written, then trained or resumed when it needs it (its
    /// wall time into timing.csv after); the steps trained.
    fn ready(
        &self,
        nn: &Nn,
        sets: &Sets,
        run: &RunDir,
        r: &Planned,
        say: &mut dyn FnMut(String),
    ) -> Result<u64, StudyError> {
        match r.action {
            Action::Retrain => remove_run_files(run)?,
            // eval.csv first: it marks the run tested.
            Action::Test => {
                for f in [run.eval(), run.selectors(), run.ranker(), run.field()] {
                    match std::fs::remove_file(&f) {
                        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(StudyError::io(&f)(e)),
                        _ => {}
                    }
                }
            }
            _ => {}
        }
        r.identity.write(run.path())?;
        if !r.action.trains() {
            return Ok(0);
        }
        let (t, load0) = (Instant::now(), load_average());
        let steps = self.train_one(nn, &sets.train, run, r, say)?;
        let timing =
            format!("seconds,load_start,load_end\n{:.1},{load0},{}\n", t.elapsed().as_secs_f64(), load_average());
        write_atomic(&run.timing(), timing.as_bytes())?;
        Ok(steps)
    }

    /// Seconds of training the runs `todo` will take at this machine's current speed.
    fn estimate(&self, nn: &Nn, train: &[Sample], todo: &[(Variant, u64)]) -> Result<f64, StudyError> {
        let sample = &train[..train.len().min(256)];
        let mut estimate = 0.0;
        for &v in self.variants {
            let n = todo.iter().filter(|t| t.0 == v).count();
            if n == 0 {
                continue;
            }
            let mut cfg = self.config_of(v.post_source().unwrap_or(v));
            let (fit, _) = split(train, cfg.train.val_scenes);
            if v.post_trained() {
                cfg.post = self.config_of(v).post;
                let update = post::time_updates(nn, sample, &cfg, 3)?;
                let updates = (fit.len() / cfg.post.batch) as f64 * cfg.post.epochs as f64;
                estimate += n as f64 * update * updates * 1.05;
                continue;
            }
            let steps = (fit.len() / cfg.train.batch) as f64 * cfg.train.epochs as f64;
            let (step, _) = time_steps(nn, sample, &cfg, 3)?;
            estimate += n as f64 * step * steps * 1.15;
        }
        Ok(estimate)
    }

    /// Trains (or resumes) run `r`; the steps it has taken. A post-trained run's configuration
    /// is resolved from its source's checkpoint, as `posttrain` does, and must be its job's.
    fn train_one(
        &self,
        nn: &Nn,
        train: &[Sample],
        run: &RunDir,
        r: &Planned,
        say: &mut dyn FnMut(String),
    ) -> Result<u64, StudyError> {
        let (v, seed, resume) = (r.variant, r.seed, r.action == Action::Resume);
        let source_variant = v.post_source().unwrap_or(Variant::M2);
        let source = self.run_dir(source_variant, seed).checkpoint();
        let cfg = match v.post_trained() {
            true => post::resolve(&Model::read_config(&source)?, &post_sets(&self.config_of(v)))?,
            false => self.job_config(v, seed)?,
        };
        if cfg.to_toml() != r.config {
            return Err(StudyError::SourceConfig {
                run: run_name(v, seed),
                source_run: run_name(source_variant, seed),
            });
        }
        if !resume {
            run.create(&cfg)?;
        }
        let mut on = |e: Event| {
            if let Event::Epoch { epoch, validation } = e {
                say(format!("  epoch {epoch}: validation PDMS {:.1}", validation.pdms));
            }
        };
        let out = run.path();
        let s = if v.post_trained() {
            post::run(nn, train, &source, &cfg, out, resume, None, &mut on)?
        } else {
            crate::train::run(nn, train, &cfg, out, resume, None, &mut on)?
        };
        Ok(s.steps)
    }
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_owned))
        .unwrap_or_else(|| "-".into())
}
