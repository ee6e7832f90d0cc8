//! What the trainer fits: PlayFusion, one of the baselines (GCBC, C-BeT, Play-LMP), or a consistency
//! student distilled from a PlayFusion teacher, behind one interface, so all see the same data, optimiser,
//! schedule, EMA and validation (paper section 4's comparison).

use super::config::{PolicyKind, TrainConfig};
use super::distillation::ConsistencyDistillation;
use crate::checkpoint::{self, CheckpointError};
use crate::model::baselines::{Baseline, BaselineSettings};
use crate::model::conditioning::Observation;
use crate::model::config::{ModelConfig, SamplerKind};
use crate::model::policy::{BatchShard, PlayFusionPolicy, ShapeError, VqStats};
use crate::model::vq::VectorQuantiser;
use std::path::Path;
use tch::{nn, Device, Tensor};

/// The initial noise of a student's held-out gap to its teacher (fixed, so the curve measures the model).
const VALIDATION_GAP_SEED: i64 = 7_000_003;

// One per training run: the size difference between the variants costs nothing.
#[allow(clippy::large_enum_variant)]
pub enum Learner {
    PlayFusion(PlayFusionPolicy),
    Baseline(Box<dyn Baseline>),
    /// A consistency student and its frozen teacher (`policy: consistency`, train/distillation.rs).
    Student(Box<ConsistencyDistillation>),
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

    /// What a train config's `policy` names: a fresh policy, or a student initialised from its teacher.
    pub fn for_config(c: &TrainConfig, config: &ModelConfig, device: Device) -> Result<Self, CheckpointError> {
        match c.policy {
            PolicyKind::Consistency => Ok(Self::Student(Box::new(ConsistencyDistillation::new(&c.consistency, config, device)?))),
            kind => Ok(Self::new(kind, config, &c.baseline_settings(), device)),
        }
    }

    pub fn vs(&self) -> &nn::VarStore {
        match self {
            Self::PlayFusion(p) => &p.vs,
            Self::Baseline(p) => &p.core().vs,
            Self::Student(d) => &d.student.vs,
        }
    }

    pub fn config(&self) -> &ModelConfig {
        match self {
            Self::PlayFusion(p) => &p.config,
            Self::Baseline(p) => &p.core().config,
            Self::Student(d) => &d.student.config,
        }
    }

    /// The normalisers (and what else a policy derives from its training data: C-BeT's action bins).
    pub fn fit_normalizers(&mut self, actions: &Tensor, states: &Tensor) {
        match self {
            Self::PlayFusion(p) => p.fit_normalizers(actions, states),
            Self::Baseline(p) => p.fit_data(actions, states),
            Self::Student(_) => {} // the teacher's normalisers: the student reads and writes the teacher's units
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
            (Self::Student(a), Self::Student(b)) => {
                a.student.action_normalizer = b.student.action_normalizer.clone();
                a.student.conditioning.state_normalizer = b.student.conditioning.state_normalizer.clone();
                a.student.training_instructions = b.student.training_instructions.clone();
                a.student.consistency = b.student.consistency.clone();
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
            Self::Student(_) => {} // the teacher's: what the policy learned from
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
            Self::Student(d) => {
                let t = d.loss(obs, actions, true)?;
                Ok(StepLoss { total: t.total, action_loss: t.diffusion, unet_vq: t.unet_vq, language_vq: t.language_vq })
            }
        }
    }

    /// The action loss on held-out data (no gradient, no codebook maintenance); for a consistency
    /// student, the mean squared gap of its 1-step chunk to its teacher's sample from the same noise, and
    /// beside it the same gap at the steps it is served at, the chain the node runs (None for anything
    /// else).
    pub fn validation_loss(&mut self, obs: &Observation, actions: &Tensor) -> Result<(f64, Option<f64>), ShapeError> {
        match self {
            Self::PlayFusion(p) => Ok((p.validation_loss(obs, actions)?.diffusion, None)),
            Self::Baseline(p) => tch::no_grad(|| p.loss(obs, actions, false).map(|l| (l.action_loss, None))),
            // The gaps to the teacher's own sample from the same noise (distillation.rs `teacher_gaps`).
            Self::Student(d) => {
                let served = d.served_steps();
                let gaps = d.teacher_gaps(obs, VALIDATION_GAP_SEED, &[1, served])?;
                Ok((gaps[0], Some(gaps[1])))
            }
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
            Self::Student(d) => {
                let steps = d.served_steps();
                Ok(d.student.sample(obs, SamplerKind::Consistency, steps, Some(seed))?.actions)
            }
        }
    }

    pub fn quantisers(&mut self) -> Vec<(&'static str, &mut VectorQuantiser)> {
        match self {
            Self::PlayFusion(p) => p.quantisers(),
            Self::Baseline(p) => p.quantisers(),
            Self::Student(d) => d.student.quantisers(),
        }
    }

    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        match self {
            Self::PlayFusion(p) => checkpoint::save(p, path),
            Self::Baseline(p) => checkpoint::save_baseline(p.as_ref(), path),
            Self::Student(d) => d.save(path),
        }
    }
}
