//! What the trainer fits: PlayFusion or one of the baselines (GCBC, C-BeT, Play-LMP) behind one
//! interface, so all see the same data, optimiser, schedule, EMA and validation (paper section 4's
//! comparison).

use super::config::PolicyKind;
use crate::checkpoint::{self, CheckpointError};
use crate::model::baselines::{Baseline, BaselineSettings};
use crate::model::conditioning::Observation;
use crate::model::config::{ModelConfig, SamplerKind};
use crate::model::policy::{BatchShard, PlayFusionPolicy, ShapeError, VqStats};
use crate::model::vq::VectorQuantiser;
use std::path::Path;
use tch::{nn, Device, Tensor};

// One per training run: the size difference between the variants costs nothing.
#[allow(clippy::large_enum_variant)]
pub enum Learner {
    PlayFusion(PlayFusionPolicy),
    Baseline(Box<dyn Baseline>),
}

/// One training batch's loss.
pub struct StepLoss {
    /// What is minimised, with its graph.
    pub total: Tensor,
    /// PlayFusion: the diffusion loss ||eps - eps_theta||^2; a baseline: its action term (baselines/mod.rs).
    pub action_loss: f64,
    pub unet_vq: Option<VqStats>,
    pub language_vq: Option<VqStats>,
}

impl Learner {
    pub fn new(kind: PolicyKind, config: &ModelConfig, settings: &BaselineSettings, device: Device) -> Self {
        match kind.baseline() {
            None => Self::PlayFusion(PlayFusionPolicy::new(config, device)),
            Some(b) => Self::Baseline(b.build(config, settings, device)),
        }
    }

    pub fn vs(&self) -> &nn::VarStore {
        match self {
            Self::PlayFusion(p) => &p.vs,
            Self::Baseline(p) => &p.core().vs,
        }
    }

    pub fn config(&self) -> &ModelConfig {
        match self {
            Self::PlayFusion(p) => &p.config,
            Self::Baseline(p) => &p.core().config,
        }
    }

    /// The normalisers (and what else a policy derives from its training data: C-BeT's action bins).
    pub fn fit_normalizers(&mut self, actions: &Tensor, states: &Tensor) {
        match self {
            Self::PlayFusion(p) => p.fit_normalizers(actions, states),
            Self::Baseline(p) => p.fit_data(actions, states),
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
            (Self::Baseline(a), Self::Baseline(b)) => {
                let (a, b) = (a.core_mut(), b.core());
                a.action_normalizer = b.action_normalizer.clone();
                a.conditioning.state_normalizer = b.conditioning.state_normalizer.clone();
                a.training_instructions = b.training_instructions.clone();
            }
            _ => unreachable!("the EMA model is built with the live model's kind"),
        }
    }

    /// Data-parallel training: this process's rows of the global batch (PlayFusion draws its training
    /// noise for the global batch; a baseline draws its own, from a rank-specific seed).
    pub fn set_batch_shard(&mut self, shard: BatchShard) {
        if let Self::PlayFusion(p) = self {
            p.batch_shard = Some(shard);
        }
    }

    pub fn set_training_instructions(&mut self, instructions: Vec<String>) {
        match self {
            Self::PlayFusion(p) => p.training_instructions = instructions,
            Self::Baseline(p) => p.core_mut().training_instructions = instructions,
        }
    }

    pub fn train_loss(&mut self, obs: &Observation, actions: &Tensor) -> Result<StepLoss, ShapeError> {
        match self {
            Self::PlayFusion(p) => {
                let t = p.loss(obs, actions)?;
                Ok(StepLoss { total: t.total, action_loss: t.diffusion, unet_vq: t.unet_vq, language_vq: t.language_vq })
            }
            Self::Baseline(p) => {
                let l = p.loss(obs, actions, true)?;
                Ok(StepLoss { total: l.total, action_loss: l.action_loss, unet_vq: None, language_vq: l.language_vq })
            }
        }
    }

    /// The action loss on held-out data (no gradient, no codebook maintenance).
    pub fn validation_loss(&mut self, obs: &Observation, actions: &Tensor) -> Result<f64, ShapeError> {
        match self {
            Self::PlayFusion(p) => Ok(p.validation_loss(obs, actions)?.diffusion),
            Self::Baseline(p) => tch::no_grad(|| p.loss(obs, actions, false).map(|l| l.action_loss)),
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
            Self::Baseline(p) => Ok(p.predict(obs, Some(seed))),
        }
    }

    pub fn quantisers(&mut self) -> Vec<(&'static str, &mut VectorQuantiser)> {
        match self {
            Self::PlayFusion(p) => p.quantisers(),
            Self::Baseline(p) => p.quantisers(),
        }
    }

    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        match self {
            Self::PlayFusion(p) => checkpoint::save(p, path),
            Self::Baseline(p) => checkpoint::save_baseline(p.as_ref(), path),
        }
    }
}
