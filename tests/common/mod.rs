//! Shared by the integration tests: the tiny model preset (tests/data/tiny_model.yaml).
#![allow(dead_code)]

use playfusion::model::config::ModelConfig;
use std::path::Path;

pub fn tiny_config() -> ModelConfig {
    ModelConfig::from_yaml_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny_model.yaml")).expect("tiny preset loads")
}
