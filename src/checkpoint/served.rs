//! What the node serves: a PlayFusion policy or one of the baselines, whichever the file holds; the
//! checkpoint's `format` says which, so serving needs no flag.

use super::{load, load_baseline, CheckpointError};
use crate::model::baselines::{Baseline, BaselineKind};
use crate::model::config::ModelConfig;
use crate::model::policy::PlayFusionPolicy;
use safetensors::SafeTensors;
use std::path::Path;
use tch::Device;

// One value per process, moved once: the size difference between the variants costs nothing.
#[allow(clippy::large_enum_variant)]
pub enum Served {
    PlayFusion(PlayFusionPolicy),
    Baseline(Box<dyn Baseline>),
}

impl Served {
    pub fn config(&self) -> &ModelConfig {
        match self {
            Self::PlayFusion(p) => &p.config,
            Self::Baseline(p) => &p.core().config,
        }
    }

    /// The method's name as the paper writes it.
    pub fn name(&self) -> &'static str {
        match self {
            Self::PlayFusion(_) => "PlayFusion",
            Self::Baseline(p) => p.kind().name(),
        }
    }

    /// True for a diffusion policy (the only kind that can inpaint a committed prefix).
    pub fn is_diffusion(&self) -> bool {
        matches!(self, Self::PlayFusion(_))
    }

    /// Serving: encode each camera frame once, keeping the features of the last `frames` frames.
    pub fn cache_frames(&mut self, frames: usize) {
        match self {
            Self::PlayFusion(p) => p.conditioning.cache_frames(frames),
            Self::Baseline(p) => p.core_mut().conditioning.cache_frames(frames),
        }
    }

    /// The policy's language code of each instruction row of `z_l` [B, embedding_dim] (the paper's
    /// discrete skill; None: no language VQ).
    pub fn language_codes(&self, z_l: &tch::Tensor) -> Option<Vec<i64>> {
        match self {
            Self::PlayFusion(p) => p.conditioning.language.code_of(z_l).map(|v| v.into_iter().map(|(c, _)| c).collect()),
            Self::Baseline(_) => None,
        }
    }

    /// The training instructions the checkpoint lists (empty in GCBC files from before they were saved).
    pub fn training_instructions(&self) -> &[String] {
        match self {
            Self::PlayFusion(p) => &p.training_instructions,
            Self::Baseline(p) => &p.core().training_instructions,
        }
    }
}

/// Loads a PlayFusion or baseline checkpoint, whichever `path` holds, with all of `load`'s checks.
pub fn load_served(path: &Path, device: Device) -> Result<Served, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Read { path: path.into(), source })?;
    let (_, header) =
        SafeTensors::read_metadata(&bytes).map_err(|e| CheckpointError::Corrupt { path: path.into(), reason: e.to_string() })?;
    let format = header.metadata().as_ref().and_then(|m| m.get("format")).cloned().unwrap_or_default();
    match BaselineKind::from_format(&format) {
        Some(kind) => load_baseline(kind, &bytes, path, device).map(Served::Baseline),
        None => load(path, device).map(Served::PlayFusion),
    }
}
