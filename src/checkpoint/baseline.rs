//! Baseline checkpoints (GCBC, C-BeT, Play-LMP): the same self-describing file as a PlayFusion policy,
//! with `format` naming the baseline and `baseline_settings` holding what rebuilds its network (C-BeT's
//! action bins are a tensor, `bins.centers`). The node serves them like PlayFusion (served.rs).

use super::{
    fill_variables, meta_json, parse_json, read_metadata_of, write_tensors, CheckpointError, DataFit, FORMAT_VERSION, LANGUAGE_MODEL,
};
use crate::model::baselines::settings::GcbcSettings;
use crate::model::baselines::{Baseline, BaselineKind, BaselineSettings};
use crate::model::config::ModelConfig;
use safetensors::SafeTensors;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use tch::{Device, Tensor};

/// Writes a baseline with its weights, model config, normalisers, training instructions and settings.
pub fn save_baseline(policy: &dyn Baseline, path: &Path) -> Result<(), CheckpointError> {
    let core = policy.core();
    let settings = policy.settings();
    let mut metadata = HashMap::new();
    metadata.insert("format".to_string(), policy.kind().format().to_string());
    metadata.insert("format_version".to_string(), FORMAT_VERSION.to_string());
    metadata.insert("model_config".to_string(), meta_json(&core.config));
    metadata.insert("action_normalizer".to_string(), meta_json(&core.action_normalizer));
    metadata.insert("state_normalizer".to_string(), meta_json(&core.conditioning.state_normalizer));
    metadata.insert("training_instructions".to_string(), meta_json(&core.training_instructions));
    metadata.insert("language_model".to_string(), LANGUAGE_MODEL.to_string());
    metadata.insert("baseline_settings".to_string(), meta_json(&settings));
    if policy.kind() == BaselineKind::Gcbc {
        metadata.insert("gcbc_hidden_dim".to_string(), settings.gcbc.hidden_dim.to_string());
        // files before baseline_settings
    }
    let variables: BTreeMap<String, Tensor> = core.vs.variables().into_iter().collect();
    write_tensors(&variables, metadata, path)
}

/// Loads the baseline `kind` from `bytes` (the file at `path`) with every check of a policy's load.
pub fn load_baseline(kind: BaselineKind, bytes: &[u8], path: &Path, device: Device) -> Result<Box<dyn Baseline>, CheckpointError> {
    let meta = read_metadata_of(bytes, path, kind.format())?;
    let config: ModelConfig = parse_json(&meta, path, "model_config")?;
    config.validate(&path.display().to_string()).map_err(|source| CheckpointError::Config { path: path.into(), source })?;
    let tensors = SafeTensors::deserialize(bytes).map_err(|e| CheckpointError::Corrupt { path: path.into(), reason: e.to_string() })?;
    let settings = match (meta.contains_key("baseline_settings"), kind) {
        (true, _) => parse_json(&meta, path, "baseline_settings")?,
        (false, BaselineKind::Gcbc) => legacy_gcbc_settings(&meta, &tensors, path)?,
        (false, _) => parse_json::<BaselineSettings>(&meta, path, "baseline_settings")?,
    };
    if let Some((field, value, allowed)) = settings.check() {
        return Err(CheckpointError::Metadata {
            path: path.into(),
            key: format!("baseline_settings.{field}"),
            reason: format!("{value}, not {allowed}"),
        });
    }
    let mut policy = kind.build(&config, &settings, device);
    let core = policy.core_mut();
    let data = DataFit::read(&meta, path, &config)?;
    (core.action_normalizer, core.conditioning.state_normalizer, core.training_instructions) = (data.action, data.state, data.instructions);
    fill_variables(&core.vs.variables(), &tensors, path, device)?;
    for (_, q) in policy.quantisers() {
        q.mark_initialised();
    }
    Ok(policy)
}

/// GCBC files written before `baseline_settings`: the head width from `gcbc_hidden_dim`, or from the
/// first head layer's shape.
fn legacy_gcbc_settings(meta: &HashMap<String, String>, tensors: &SafeTensors, path: &Path) -> Result<BaselineSettings, CheckpointError> {
    let hidden_dim = match meta.get("gcbc_hidden_dim") {
        Some(v) => v.parse().map_err(|_| CheckpointError::Metadata {
            path: path.into(),
            key: "gcbc_hidden_dim".into(),
            reason: format!("{v:?}, not an integer"),
        })?,
        None => tensors
            .tensor("head.0.weight")
            .map_err(|_| CheckpointError::MissingTensor { path: path.into(), name: "head.0.weight".into() })?
            .shape()[0] as i64,
    };
    Ok(BaselineSettings { gcbc: GcbcSettings { hidden_dim }, ..Default::default() })
}
