//! The paper's baselines (section 4, "Baselines"), conditioned on exactly PlayFusion's inputs
//! (conditioning.rs: language goal, visual encoders, joint state) and predicting the same H-step action
//! chunk, so the trainer, the checkpoints, the node and the scheduler treat all of them alike:
//! - GCBC (gcbc.rs): a deterministic MLP regressing the chunk;
//! - C-BeT (cbet.rs, Cui et al. 2022 after Behavior Transformers, Shafiullah et al. 2022): k-means action
//!   bins and a causal transformer that classifies each step's bin and regresses its residual offset;
//! - Play-LMP (play_lmp.rs, Lynch et al. 2019): a latent plan, recognised from the chunk in training and
//!   proposed from the observation and goal at serving, decoded into the chunk.

pub mod action_bins;
pub mod causal_transformer;
pub mod cbet;
pub mod core;
pub mod gcbc;
pub mod play_lmp;
pub mod settings;

pub use self::core::BaselineCore;
pub use cbet::CbetPolicy;
pub use gcbc::GcbcPolicy;
pub use play_lmp::PlayLmpPolicy;
pub use settings::BaselineSettings;

use super::conditioning::Observation;
use super::config::ModelConfig;
use super::policy::{ShapeError, VqStats};
use super::vq::VectorQuantiser;
use tch::{Device, Tensor};

/// One batch's loss of a baseline; `total` carries the graph for backward.
pub struct BaselineLoss {
    pub total: Tensor,
    /// The action term alone: GCBC and Play-LMP the chunk MSE (normalised units), C-BeT the focal loss
    /// plus the weighted offset MSE.
    pub action_loss: f64,
    /// The policy's own terms by name (C-BeT: focal, offset; Play-LMP: reconstruction, kl), for the log.
    pub terms: Vec<(&'static str, f64)>,
    pub language_vq: Option<VqStats>,
}

/// Which baseline; the checkpoint's `format` names it, so a file says which policy it holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BaselineKind {
    Gcbc,
    Cbet,
    PlayLmp,
}

impl BaselineKind {
    pub const ALL: [BaselineKind; 3] = [Self::Gcbc, Self::Cbet, Self::PlayLmp];

    /// The checkpoint `format` value (checkpoint/baseline.rs).
    pub fn format(self) -> &'static str {
        match self {
            Self::Gcbc => "playfusion-gcbc",
            Self::Cbet => "playfusion-cbet",
            Self::PlayLmp => "playfusion-play-lmp",
        }
    }

    /// The method's name as the paper writes it.
    pub fn name(self) -> &'static str {
        match self {
            Self::Gcbc => "GCBC",
            Self::Cbet => "C-BeT",
            Self::PlayLmp => "Play-LMP",
        }
    }

    pub fn from_format(format: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.format() == format)
    }

    /// A randomly initialised policy of this kind.
    pub fn build(self, config: &ModelConfig, settings: &BaselineSettings, device: Device) -> Box<dyn Baseline> {
        match self {
            Self::Gcbc => Box::new(GcbcPolicy::new(config, &settings.gcbc, device)),
            Self::Cbet => Box::new(CbetPolicy::new(config, &settings.cbet, device)),
            Self::PlayLmp => Box::new(PlayLmpPolicy::new(config, &settings.play_lmp, device)),
        }
    }
}

/// What the trainer and the node need of a baseline policy.
pub trait Baseline: Send {
    fn kind(&self) -> BaselineKind;
    fn core(&self) -> &BaselineCore;
    fn core_mut(&mut self) -> &mut BaselineCore;
    /// Fits what the policy derives from the training data: the normalisers, and C-BeT's action bins.
    /// `actions` [N, action_dim] and `states` [N, state_dim] in robot units.
    fn fit_data(&mut self, actions: &Tensor, states: &Tensor) {
        self.core_mut().fit_normalizers(actions, states);
    }
    /// The training loss on a batch (`train` false: held-out data, no codebook maintenance).
    fn loss(&mut self, obs: &Observation, actions: &Tensor, train: bool) -> Result<BaselineLoss, ShapeError>;
    /// One chunk per batch element, [B, H, action_dim] in robot units; `seed` makes C-BeT's bin draws
    /// and Play-LMP's plan draws reproducible.
    fn predict(&mut self, obs: &Observation, seed: Option<i64>) -> Tensor;
    /// The policy's settings, saved in its checkpoint so the loader rebuilds the same network.
    fn settings(&self) -> BaselineSettings;
    /// The language quantiser, where the policy's condition uses it.
    fn quantisers(&mut self) -> Vec<(&'static str, &mut VectorQuantiser)> {
        self.core_mut().conditioning.language.vq.as_mut().map(|q| ("language", q)).into_iter().collect()
    }
}
