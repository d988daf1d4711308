//! The suite's optional parts: what each needs, and how a test that lacks it says so. Shared by
//! the tests that skip and by `zz_skipped`, the last test target, which prints the summary.
#![allow(dead_code)]

use std::io::Write;
use std::path::PathBuf;
use std::process::Command;

/// The folder of the 42 NGSIM scenarios (CommonRoad XML), which the repository does not ship:
/// `FEASIBLEFLOW_COMMONROAD_DIR`, else where the developers keep them beside the checkout.
pub fn shared_commonroad() -> Result<PathBuf, String> {
    if let Some(dir) = std::env::var_os(COMMONROAD_VAR) {
        let dir = PathBuf::from(dir);
        return if dir.is_dir() { Ok(dir) } else { Err(format!("{COMMONROAD_VAR}={} is not a folder", dir.display())) };
    }
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    [root.join("../shared/data/commonroad"), root.join("../../shared/data/commonroad")]
        .into_iter()
        .find(|p| p.is_dir())
        .ok_or_else(|| format!("the real NGSIM scenarios are absent (set {COMMONROAD_VAR} to their folder)"))
}

pub const COMMONROAD_VAR: &str = "FEASIBLEFLOW_COMMONROAD_DIR";

/// Python 3 with the `mcap` and `jsonschema` packages (the independent reader of scene sets).
pub fn python_mcap() -> Result<(), String> {
    let ok = Command::new("python3").args(["-c", "import mcap, jsonschema"]).output().is_ok_and(|o| o.status.success());
    if ok {
        Ok(())
    } else {
        Err("python3 with the mcap and jsonschema packages is not installed (pip install mcap jsonschema)".into())
    }
}

/// Every test that may skip, with its condition.
pub fn skippable() -> Vec<(&'static str, Result<(), String>)> {
    vec![
        ("commonroad_shared::every_shared_file_parses_welds_and_gives_valid_samples", shared_commonroad().map(|_| ())),
        ("commonroad_shared::welded_region_contains_the_plain_lanelet_union", shared_commonroad().map(|_| ())),
        ("commonroad_shared::every_shared_file_passes_the_consistency_checks", shared_commonroad().map(|_| ())),
        ("gen::python_mcap_decodes_every_message_against_its_schema", python_mcap()),
        (
            "render_model::render_model_draws_both_fields_and_writes_a_foxglove_mcap_that_reads_back (python part)",
            python_mcap(),
        ),
    ]
}

/// Says, on the real stderr (not the harness's captured output), that `test` is skipped and why.
pub fn report(test: &str, why: &str) {
    let _ = writeln!(std::io::stderr().lock(), "skipped: {test}: {why}");
}
