//! What the model tests share: the device, a fresh temporary folder, the tiny configuration.

use std::path::PathBuf;

use feasibleflow::gpu::{AdapterRequest, GpuContext};
use feasibleflow::model::{Config, Variant};
use feasibleflow::nn::Nn;

pub fn nn() -> Nn {
    Nn::new(GpuContext::new(&AdapterRequest::default()).expect("a GPU or software adapter"))
}

/// An empty folder of this process's own under the temporary directory.
pub fn tmp(what: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ff-model-{what}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The tiny preset for `variant`, 3 epochs, a log row every 2 steps.
pub fn tiny(variant: Variant) -> Config {
    let mut c = Config::preset("tiny").unwrap();
    c.variant = variant;
    c.train.epochs = 3;
    c.train.log_every = 2;
    c
}
