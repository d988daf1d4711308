//! The study layer, above `train/` and `model/`: what is measured with trained planners, not
//! how they are trained. The paper's ablation (`feasibleflow ablate`) as a bag of independent
//! jobs in a fixed order (`jobs`), each run's identity and the folder's marker (`identity`),
//! what a run is and how it is trained and tested (`spec`, `run`, `evaluate`), and the tables
//! from the runs' small outputs alone (`table`, `stats`); the demo's planner part (`demo`) and
//! the planner benchmark (`bench`, `bench plan`). Its failures are `StudyError`.
//!
//! The ablation: every variant trained with every training seed, each evaluated on a test set
//! with several source seeds (one-step planning; the variant's selector, and every other
//! selector on the same slate; the field's accuracy and AUC for variants with a field; m3 is
//! the m2 run of the same seed post-trained), and the tables: mean ± sample standard deviation
//! over training seeds (each seed's figure the mean over the source seeds), the paired
//! differences the paper's claims rest on with their 95 % intervals, the baselines on the same
//! scenes and a PNG of PDMS per variant. Resumable, and shardable (`--shard I/N`): a run of its
//! job's identity whose evaluation exists is not redone; an interrupted training resumes from
//! its last epoch checkpoint.

pub mod bench;
pub mod demo;
pub mod error;
pub mod evaluate;
pub mod identity;
pub mod jobs;
pub mod run;
pub mod spec;
pub mod stats;
pub mod table;

pub use error::StudyError;
pub use jobs::{Job, jobs, of_shard};
pub use spec::{Sets, Study, variant_configs};
pub use table::Tabulation;
