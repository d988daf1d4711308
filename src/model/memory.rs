//! Whether a fresh model fits this machine's memory, checked before the store and the training
//! tape are allocated. The configuration's bounds (`Config::validate`) keep each size sane on
//! its own, but sizes within them multiply: `train.batch=4096` with `obs.agents=1024` and
//! `model.hidden=2048` asks for terabytes, which ended in "memory allocation of N bytes failed"
//! and an abort. On the native executor, and on a software adapter, the store and the tape live
//! in host memory, so the estimate is compared with what the machine has available now.

use crate::model::config::Config;
use crate::model::net::Planner;

/// Bytes a fresh model for the planner's configuration needs while it trains, at least: its
/// `params` parameters in five copies (the live weights, their EMA, AdamW's two moments and the
/// gradient), one training batch's tape (each node's value and gradient, and its tangent where
/// it carries one) and the validation's planning tape for a batch (values and tangents). The
/// tapes are recorded, not allocated: shapes only. What it leaves out (the training set's
/// prepared queries and candidates, the executor's scratch, the adapter) made native runs'
/// peak resident memory 1.3 to 1.6 times this figure (the cpu preset at batches 256 to 1024,
/// widths 512 to 1024), so a run it refuses could not have run.
pub fn training_bytes(planner: &Planner, params: usize) -> u64 {
    let b = planner.cfg.train.batch;
    let floats = |tape: &crate::nn::Tape, grads: u64| -> u64 {
        tape.nodes().iter().map(|n| n.len() as u64 * (1 + grads + u64::from(n.tangent))).sum()
    };
    let train = floats(&planner.training_tape(b, true).0, 1);
    let plan = floats(&planner.plan_tape(b).0, 0);
    (params as u64 * 5).saturating_add(train).saturating_add(plan).saturating_mul(4)
}

/// The sizes of `cfg` larger than its preset's, as `key=value`: what made it large.
fn grown(cfg: &Config) -> Vec<String> {
    let Ok(base) = Config::preset(&cfg.preset) else { return Vec::new() };
    cfg.sizes()
        .iter()
        .zip(base.sizes())
        .filter(|((_, v), (_, b))| v > b)
        .map(|((k, v), _)| format!("{k}={v}"))
        .collect()
}

/// Refuses `cfg` when the `need` bytes it needs exceed the `available` bytes, in one line that
/// names the sizes grown past the preset (or the preset itself) and both figures. `None`
/// (the available memory unknown) passes.
pub fn check(cfg: &Config, need: u64, available: Option<u64>) -> Result<(), String> {
    let Some(available) = available else { return Ok(()) };
    if need <= available {
        return Ok(());
    }
    let keys = grown(cfg);
    let what = match keys.len() {
        0 => format!("the {} preset needs", cfg.preset),
        1 => format!("{} needs", keys[0]),
        _ => format!("{} need", keys.join(", ")),
    };
    let human = crate::util::process::human_bytes;
    Err(format!(
        "{what} at least {} to train (weights, EMA, AdamW moments and one batch's activations), this machine has {} available; choose smaller sizes",
        human(need),
        human(available)
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::params::ParamLayout;
    use crate::util::Rng;

    fn need(sets: &[&str]) -> (Config, u64) {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let cfg = Config::resolve(Some("tiny"), None, &sets).unwrap();
        let mut layout = ParamLayout::new();
        let planner = Planner::new(&cfg, &mut layout, &mut Rng::new(1));
        let bytes = training_bytes(&planner, layout.len());
        (cfg, bytes)
    }

    #[test]
    fn the_estimate_grows_with_each_size_and_names_what_grew() {
        let (tiny, small) = need(&[]);
        assert!(small > 5 * 4 * 1000, "at least the parameters' five copies: {small}");
        for set in ["train.batch=64", "obs.agents=64", "model.hidden=256", "model.flow_layers=4"] {
            let (_, more) = need(&[set]);
            assert!(more > small, "{set}: {more} <= {small}");
        }
        let (cfg, big) = need(&["train.batch=512", "obs.agents=512"]);
        let e = check(&cfg, big, Some(big - 1)).unwrap_err();
        assert!(e.starts_with("train.batch=512, obs.agents=512 need at least "), "{e}");
        assert!(e.contains("this machine has "), "{e}");
        assert_eq!(check(&cfg, big, Some(big)), Ok(()));
        assert_eq!(check(&cfg, big, None), Ok(()), "unknown memory: no check, no word");
        let e = check(&tiny, small, Some(1)).unwrap_err();
        assert!(e.starts_with("the tiny preset needs at least "), "{e}");
    }
}
