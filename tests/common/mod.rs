//! Shared by the integration tests: the tiny model preset (tests/data/tiny_model.yaml), and the allocator
//! settings of a training process.
#![allow(dead_code)]

use playfusion::model::config::ModelConfig;
use std::path::Path;

pub fn tiny_config() -> ModelConfig {
    ModelConfig::from_yaml_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny_model.yaml")).expect("tiny preset loads")
}

/// Gives a test that trains the allocator settings the `playfusion` binary sets for itself at start-up
/// (`util::memory::keep_freed_memory`: training about 1.1x faster). Once per process; later calls do
/// nothing.
pub fn keep_freed_memory() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(playfusion::util::memory::keep_freed_memory);
}
