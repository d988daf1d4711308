//! `cargo bench --bench clearance`: the figures of `feasibleflow bench clearance` on the
//! embedded default (200 generated scenes, seed 1, no files), one JSON line: the GPU path and the
//! single-thread CPU reference on the same 1,000,000 queries, their ratio and agreement.

use feasibleflow::feasibility::bench::measure;
use feasibleflow::gpu::{AdapterRequest, GpuContext};
use feasibleflow::scene::synth::generate_set;

fn main() {
    feasibleflow::gpu::headless_runtime_dir();
    let ctx = GpuContext::new(&AdapterRequest::from_cli(None)).expect("a GPU or software adapter");
    let samples = generate_set(1, 200);
    let line = measure(&ctx, &samples, 1_000_000, 1_000_000, 0).expect("clearance bench");
    println!("{line}");
    assert_eq!(line["class_mismatches"], 0, "GPU and CPU classes disagree");
}
