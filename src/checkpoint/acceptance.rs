//! The calibrated accept/refuse decision a checkpoint carries (metadata `instruction_acceptance`,
//! model/instruction_acceptance.rs): read without loading the model, and written into a copy of the
//! checkpoint with every tensor and every other metadata key unchanged.

use super::{read_tensors, write_tensors, CheckpointError};
use crate::model::instruction_acceptance::AcceptanceModel;
use safetensors::SafeTensors;
use std::path::Path;

/// The metadata key.
pub const KEY: &str = "instruction_acceptance";

/// The checkpoint's calibrated decision; None when it carries none (checkpoints before calibration).
pub fn read_acceptance(path: &Path) -> Result<Option<AcceptanceModel>, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Read { path: path.into(), source })?;
    let (_, header) =
        SafeTensors::read_metadata(&bytes).map_err(|e| CheckpointError::Corrupt { path: path.into(), reason: e.to_string() })?;
    let Some(text) = header.metadata().as_ref().and_then(|m| m.get(KEY)) else { return Ok(None) };
    serde_json::from_str(text).map(Some).map_err(|e| CheckpointError::Metadata {
        path: path.into(),
        key: KEY.into(),
        reason: format!("not valid: {e}; re-run `playfusion calibrate-instructions` on this checkpoint"),
    })
}

/// Writes `input` with `model` as its calibrated decision to `output` (which may be `input`), atomically.
pub fn write_acceptance(input: &Path, model: &AcceptanceModel, output: &Path) -> Result<(), CheckpointError> {
    let (mut metadata, tensors) = read_tensors(input)?;
    metadata.insert(KEY.to_string(), serde_json::to_string(model).expect("plain data serialises"));
    write_tensors(&tensors, metadata, output)
}
