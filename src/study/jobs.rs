//! The ablation as a bag of independent jobs, in one fixed order, and which of them a
//! `--shard I/N` does.
//!
//! A job is one training seed of one trained variant, together with the variants post-trained
//! from it (m3 from m2, m3e from m2e: the same job, after its source). The jobs are numbered
//! from 0 variant by variant, in `--variants` order (a post-trained variant has no job of its
//! own), and within a variant seed by seed: with `--variants m0,m1,m2,m3 --seeds 2` job 0 is
//! m0 seed 0, 1 m0 seed 1, 2 m1 seed 0, 3 m1 seed 1, 4 m2 then m3 seed 0, 5 m2 then m3 seed 1.
//! `--shard I/N` (I counts from 0, as every `--shard` of the crate) takes the jobs j with
//! j mod N = I: dealt round, so that with N = the seed count each shard gets one seed of every
//! variant (a contiguous split would give one shard every m0 and another every m1, which takes
//! several times as long).

use crate::model::config::Variant;
use crate::util::shard::Shard;

/// One training seed of a trained variant and the variants post-trained from that run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Job {
    pub seed: u64,
    /// The trained variant first, then the ones post-trained from it, in `--variants` order.
    pub runs: Vec<Variant>,
}

/// The name of a run's directory under `--out`: `m1-s0`.
pub fn run_name(v: Variant, seed: u64) -> String {
    format!("{}-s{seed}", v.name())
}

/// The variant and seed a run directory's name gives (`run_name`'s inverse).
pub fn parse_run_name(name: &str) -> Option<(Variant, u64)> {
    let (v, s) = name.rsplit_once("-s")?;
    let seed = s.parse().ok().filter(|_| s.chars().all(|c| c.is_ascii_digit()))?;
    Some((v.parse().ok()?, seed))
}

impl Job {
    /// `m2-s0 + m3-s0`.
    pub fn name(&self) -> String {
        self.runs.iter().map(|&v| run_name(v, self.seed)).collect::<Vec<_>>().join(" + ")
    }
}

/// Every job of `variants` x training seeds 0..seeds, in the fixed order (the module's doc). A
/// post-trained variant rides in its source's job; one whose source is not listed has none
/// (`Study::check` refuses such a list first).
pub fn jobs(variants: &[Variant], seeds: u64) -> Vec<Job> {
    let mut out = Vec::new();
    for &v in variants.iter().filter(|v| !v.post_trained()) {
        let mut runs = vec![v];
        runs.extend(variants.iter().filter(|w| w.post_source() == Some(v)));
        out.extend((0..seeds).map(|seed| Job { seed, runs: runs.clone() }));
    }
    out
}

/// The jobs shard `shard` does, each with its number in the whole list: j mod N = I.
pub fn of_shard(all: Vec<Job>, shard: Shard) -> Vec<(usize, Job)> {
    all.into_iter().enumerate().filter(|(j, _)| j % shard.count == shard.index).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_names_read_back() {
        assert_eq!(parse_run_name("m1e-s12"), Some((Variant::M1e, 12)));
        assert_eq!(parse_run_name(&run_name(Variant::Static, 3)), Some((Variant::Static, 3)));
        for bad in ["m1-s", "m1-s+1", "m9-s0", "notes", "m1-s0x"] {
            assert_eq!(parse_run_name(bad), None, "{bad}");
        }
    }
}
