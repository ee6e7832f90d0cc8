//! What the trainer fits: PlayFusion or the GCBC baseline behind one interface, so both see the same
//! data, optimiser, schedule, EMA and validation (paper section 4's comparison).

use super::config::PolicyKind;
use crate::checkpoint::{self, CheckpointError};
use crate::model::baselines::GcbcPolicy;
use crate::model::conditioning::Observation;
use crate::model::config::{ModelConfig, SamplerKind};
use crate::model::policy::{PlayFusionPolicy, ShapeError, VqStats};
use crate::model::vq::VectorQuantiser;
use std::path::Path;
use tch::{nn, Device, Tensor};

// One per training run: the size difference between the variants costs nothing.
#[allow(clippy::large_enum_variant)]
pub enum Learner {
    PlayFusion(PlayFusionPolicy),
    Gcbc(GcbcPolicy),
}

/// One training batch's loss.
pub struct StepLoss {
    /// What is minimised, with its graph.
    pub total: Tensor,
    /// PlayFusion: the diffusion loss ||eps - eps_theta||^2; GCBC: the chunk regression MSE.
    pub action_loss: f64,
    pub unet_vq: Option<VqStats>,
    pub language_vq: Option<VqStats>,
}

impl Learner {
    pub fn new(kind: PolicyKind, config: &ModelConfig, gcbc_hidden_dim: i64, device: Device) -> Self {
        match kind {
            PolicyKind::Playfusion => Self::PlayFusion(PlayFusionPolicy::new(config, device)),
            PolicyKind::Gcbc => Self::Gcbc(GcbcPolicy::new(config, gcbc_hidden_dim, device)),
        }
    }

    pub fn vs(&self) -> &nn::VarStore {
        match self {
            Self::PlayFusion(p) => &p.vs,
            Self::Gcbc(p) => &p.vs,
        }
    }

    pub fn config(&self) -> &ModelConfig {
        match self {
            Self::PlayFusion(p) => &p.config,
            Self::Gcbc(p) => &p.config,
        }
    }

    pub fn fit_normalizers(&mut self, actions: &Tensor, states: &Tensor) {
        match self {
            Self::PlayFusion(p) => p.fit_normalizers(actions, states),
            Self::Gcbc(p) => p.fit_normalizers(actions, states),
        }
    }

    /// Copies the normalisers and instruction list of `other` (the EMA model follows the live one).
    pub fn copy_metadata_from(&mut self, other: &Learner) {
        match (self, other) {
            (Self::PlayFusion(a), Self::PlayFusion(b)) => {
                a.action_normalizer = b.action_normalizer.clone();
                a.conditioning.state_normalizer = b.conditioning.state_normalizer.clone();
                a.training_instructions = b.training_instructions.clone();
            }
            (Self::Gcbc(a), Self::Gcbc(b)) => {
                a.action_normalizer = b.action_normalizer.clone();
                a.conditioning.state_normalizer = b.conditioning.state_normalizer.clone();
            }
            _ => unreachable!("the EMA model is built with the live model's kind"),
        }
    }

    pub fn set_training_instructions(&mut self, instructions: Vec<String>) {
        if let Self::PlayFusion(p) = self {
            p.training_instructions = instructions;
        }
    }

    pub fn train_loss(&mut self, obs: &Observation, actions: &Tensor) -> Result<StepLoss, ShapeError> {
        match self {
            Self::PlayFusion(p) => {
                let t = p.loss(obs, actions)?;
                Ok(StepLoss { total: t.total, action_loss: t.diffusion, unet_vq: t.unet_vq, language_vq: t.language_vq })
            }
            Self::Gcbc(p) => {
                let total = p.loss(obs, actions)?;
                Ok(StepLoss { action_loss: total.double_value(&[]), total, unet_vq: None, language_vq: None })
            }
        }
    }

    /// The action loss on held-out data (no gradient, no codebook maintenance).
    pub fn validation_loss(&mut self, obs: &Observation, actions: &Tensor) -> Result<f64, ShapeError> {
        match self {
            Self::PlayFusion(p) => Ok(p.validation_loss(obs, actions)?.diffusion),
            Self::Gcbc(p) => tch::no_grad(|| p.loss(obs, actions).map(|l| l.double_value(&[]))),
        }
    }

    /// The predicted chunk [B, H, action_dim] in robot units (PlayFusion: the configured sampler).
    pub fn predict(&mut self, obs: &Observation, seed: i64) -> Result<Tensor, ShapeError> {
        match self {
            Self::PlayFusion(p) => {
                let (sampler, steps) = (p.config.diffusion.sampler, p.config.diffusion.inference_steps);
                let steps = if sampler == SamplerKind::Ddpm { p.config.diffusion.train_steps } else { steps };
                Ok(p.sample(obs, sampler, steps, Some(seed))?.actions)
            }
            Self::Gcbc(p) => Ok(p.predict(obs)),
        }
    }

    pub fn quantisers(&mut self) -> Vec<(&'static str, &mut VectorQuantiser)> {
        match self {
            Self::PlayFusion(p) => p.quantisers(),
            Self::Gcbc(_) => Vec::new(),
        }
    }

    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        match self {
            Self::PlayFusion(p) => checkpoint::save(p, path),
            Self::Gcbc(p) => checkpoint::save_gcbc(p, path),
        }
    }
}
