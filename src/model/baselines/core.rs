//! What every baseline holds: its variables, the shared condition g (conditioning.rs), the action
//! normaliser and the training instructions (for the node's instruction grounding), with the shape
//! checks of a training batch.

use super::BaselineLoss;
use crate::model::conditioning::{Conditioning, Observation};
use crate::model::config::ModelConfig;
use crate::model::normalizer::LimitsNormalizer;
use crate::model::policy::{ShapeError, VqStats};
use crate::model::vq::Quantised;
use tch::{nn, Device, Tensor};

pub struct BaselineCore {
    pub config: ModelConfig,
    pub vs: nn::VarStore,
    pub conditioning: Conditioning,
    pub action_normalizer: LimitsNormalizer,
    /// The distinct instructions of the training annotations (saved in the checkpoint).
    pub training_instructions: Vec<String>,
}

impl BaselineCore {
    /// Variables under `cond` for g; `language_vq` false drops the language quantiser (GCBC).
    pub fn new(config: &ModelConfig, language_vq: bool, device: Device) -> Self {
        let mut config = config.clone();
        config.language.vq.enabled &= language_vq;
        let vs = nn::VarStore::new(device);
        let conditioning = Conditioning::new(vs.root() / "cond", &config);
        Self {
            action_normalizer: LimitsNormalizer::identity(config.action_dim as usize),
            config,
            vs,
            conditioning,
            training_instructions: Vec::new(),
        }
    }

    pub fn fit_normalizers(&mut self, actions: &Tensor, states: &Tensor) {
        self.action_normalizer = LimitsNormalizer::fit(actions);
        self.conditioning.state_normalizer = LimitsNormalizer::fit(states);
    }

    /// A baseline's loss: its action term plus, where g went through the language VQ, that quantiser's
    /// codebook and commitment terms weighted by its beta (as in L_PlayFusion); `terms` are the policy's
    /// own parts, for the log.
    pub fn loss(&self, action: Tensor, language: Option<&Quantised>, terms: Vec<(&'static str, f64)>) -> BaselineLoss {
        let mut total = action.shallow_clone();
        if let Some(q) = language {
            total = &total + (&q.codebook_loss + &q.commitment_loss) * self.config.language.vq.beta;
        }
        BaselineLoss { action_loss: action.double_value(&[]), terms, language_vq: language.map(VqStats::of), total }
    }

    /// The chunk size H * action_dim.
    pub fn chunk_len(&self) -> i64 {
        self.config.horizon * self.config.action_dim
    }

    /// Checks a batch's actions against [B, H, action_dim] and returns them normalised.
    pub fn normalized_target(&self, obs: &Observation, actions: &Tensor) -> Result<Tensor, ShapeError> {
        let want = [obs.batch_size(), self.config.horizon, self.config.action_dim];
        if actions.size() != want {
            return Err(ShapeError { what: "actions".into(), got: actions.size(), expected: format!("{want:?}") });
        }
        Ok(self.action_normalizer.normalize(actions))
    }
}

/// Standard normal draws of `shape`: from a private generator seeded with `seed`, else libtorch's.
pub fn standard_normal(shape: &[i64], seed: Option<i64>, device: Device) -> Tensor {
    use rand::SeedableRng;
    use rand_distr::Distribution;
    match seed {
        Some(s) => {
            let mut rng = rand::rngs::StdRng::seed_from_u64(s as u64);
            let n: i64 = shape.iter().product();
            let v: Vec<f32> = (0..n).map(|_| rand_distr::StandardNormal.sample(&mut rng)).collect();
            Tensor::from_slice(&v).view(shape).to_device(device)
        }
        None => Tensor::randn(shape, (tch::Kind::Float, device)),
    }
}
