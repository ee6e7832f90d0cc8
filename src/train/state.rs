//! The training state of a run (`RUN_DIR/train_state.safetensors`): live and EMA weights, the AdamW
//! moments, each codebook's usage statistics, and in the metadata the step and the best validation
//! score. With the per-step seeding in run.rs this is everything `--resume` needs to continue exactly.

use super::learner::Learner;
use crate::checkpoint::{self, CheckpointError};
use crate::optimizer::Optimizer;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

const FORMAT: &str = "playfusion-train-state";

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Progress {
    /// Updates done.
    pub step: i64,
    /// Lowest held-out open-loop error so far and its step.
    pub best_val_action_rmse_rad: Option<f64>,
    pub best_step: Option<i64>,
    /// Per quantiser: (name, steps, initialised).
    pub quantisers: Vec<(String, i64, bool)>,
}

pub fn save(path: &Path, live: &mut Learner, shadow: &Learner, opt: &Optimizer, progress: &mut Progress) -> Result<(), CheckpointError> {
    let mut tensors = BTreeMap::new();
    for (name, t) in live.vs().variables() {
        tensors.insert(format!("model.{name}"), t);
    }
    for (name, t) in shadow.vs().variables() {
        tensors.insert(format!("ema.{name}"), t);
    }
    let (moments, _) = opt.state();
    for (name, t) in moments {
        tensors.insert(format!("adamw.{name}"), t);
    }
    progress.quantisers.clear();
    for (name, q) in live.quantisers() {
        let (usage, steps, initialised) = q.training_state();
        tensors.insert(format!("vq.{name}.usage"), usage);
        progress.quantisers.push((name.to_string(), steps, initialised));
    }
    let mut meta = HashMap::new();
    meta.insert("format".to_string(), FORMAT.to_string());
    meta.insert("progress".to_string(), serde_json::to_string(progress).expect("plain data"));
    checkpoint::write_tensors(&tensors, meta, path)
}

/// Loads a state written by `save` into freshly built models and optimiser; returns the progress.
pub fn load(path: &Path, live: &mut Learner, shadow: &mut Learner, opt: &mut Optimizer) -> Result<Progress, CheckpointError> {
    let (meta, tensors) = checkpoint::read_tensors(path)?;
    let bad = |key: &str, reason: String| CheckpointError::Metadata { path: path.into(), key: key.into(), reason };
    if meta.get("format").map(String::as_str) != Some(FORMAT) {
        return Err(CheckpointError::NotAPolicy { path: path.into(), found: meta.get("format").cloned(), expected: FORMAT });
    }
    let progress: Progress = serde_json::from_str(meta.get("progress").ok_or_else(|| bad("progress", "missing".into()))?)
        .map_err(|e| bad("progress", e.to_string()))?;
    for (prefix, model) in [("model", &*live), ("ema", &*shadow)] {
        for (name, var) in model.vs().variables() {
            let key = format!("{prefix}.{name}");
            let src = tensors.get(&key).ok_or_else(|| CheckpointError::MissingTensor { path: path.into(), name: key.clone() })?;
            if src.size() != var.size() {
                return Err(CheckpointError::Shape {
                    path: path.into(),
                    name: key,
                    file: src.size().iter().map(|&d| d as usize).collect(),
                    dtype: "F32".into(),
                    model: var.size(),
                });
            }
            tch::no_grad(|| var.shallow_clone().copy_(src));
        }
    }
    let moments: BTreeMap<String, tch::Tensor> =
        tensors.iter().filter_map(|(k, t)| k.strip_prefix("adamw.").map(|n| (n.to_string(), t.shallow_clone()))).collect();
    opt.restore(&moments, progress.step).map_err(|e| bad("adamw", e))?;
    for (name, q) in live.quantisers() {
        let (_, steps, initialised) = progress
            .quantisers
            .iter()
            .find(|(n, ..)| n == name)
            .ok_or_else(|| bad("progress", format!("no state for quantiser {name}")))?;
        let key = format!("vq.{name}.usage");
        let usage = tensors.get(&key).ok_or_else(|| CheckpointError::MissingTensor { path: path.into(), name: key.clone() })?;
        q.restore_training_state(usage, *steps, *initialised).map_err(|e| bad(&key, e))?;
    }
    for (_, q) in shadow.quantisers() {
        q.mark_initialised();
    }
    Ok(progress)
}
