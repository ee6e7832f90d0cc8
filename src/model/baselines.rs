//! GCBC baseline (paper section 4, after CALVIN's implementation): the same condition g as PlayFusion
//! (language goal network without its VQ, visual encoders, joint state), with a deterministic MLP head
//! that regresses the whole normalised chunk with MSE. It cannot represent multimodal play: where the
//! data holds two ways to do a task it predicts their average (see tests/multimodality.rs).

use super::conditioning::{Conditioning, Observation};
use super::normalizer::LimitsNormalizer;
use super::policy::ShapeError;
use crate::model::config::ModelConfig;
use tch::{nn, nn::Module, Device, Tensor};

pub struct GcbcPolicy {
    pub config: ModelConfig,
    pub vs: nn::VarStore,
    pub conditioning: Conditioning,
    head: nn::Sequential,
    pub action_normalizer: LimitsNormalizer,
    /// Width of the head's hidden layers.
    pub hidden_dim: i64,
}

impl GcbcPolicy {
    pub fn new(config: &ModelConfig, hidden_dim: i64, device: Device) -> Self {
        let mut config = config.clone();
        config.language.vq.enabled = false;
        let vs = nn::VarStore::new(device);
        let root = vs.root();
        let conditioning = Conditioning::new(&root / "cond", &config);
        let out = config.horizon * config.action_dim;
        let head = nn::seq()
            .add(nn::linear(&root / "head" / 0, conditioning.dim(), hidden_dim, Default::default()))
            .add_fn(|x| x.mish())
            .add(nn::linear(&root / "head" / 1, hidden_dim, hidden_dim, Default::default()))
            .add_fn(|x| x.mish())
            .add(nn::linear(&root / "head" / 2, hidden_dim, out, Default::default()));
        Self { action_normalizer: LimitsNormalizer::identity(config.action_dim as usize), config, vs, conditioning, head, hidden_dim }
    }

    pub fn fit_normalizers(&mut self, actions: &Tensor, states: &Tensor) {
        self.action_normalizer = LimitsNormalizer::fit(actions);
        self.conditioning.state_normalizer = LimitsNormalizer::fit(states);
    }

    fn predict_normalized(&mut self, obs: &Observation, train: bool) -> Tensor {
        let g = self.conditioning.forward(obs, train).g;
        self.head.forward(&g).view([obs.batch_size(), self.config.horizon, self.config.action_dim])
    }

    /// MSE between the predicted and the recorded normalised chunk.
    pub fn loss(&mut self, obs: &Observation, actions: &Tensor) -> Result<Tensor, ShapeError> {
        let want = [obs.batch_size(), self.config.horizon, self.config.action_dim];
        if actions.size() != want {
            return Err(ShapeError { what: "actions".into(), got: actions.size(), expected: format!("{want:?}") });
        }
        let target = self.action_normalizer.normalize(actions);
        Ok(self.predict_normalized(obs, true).mse_loss(&target, tch::Reduction::Mean))
    }

    /// The regressed chunk [B, H, action_dim] in robot units.
    pub fn predict(&mut self, obs: &Observation) -> Tensor {
        tch::no_grad(|| {
            let x = self.predict_normalized(obs, false);
            self.action_normalizer.unnormalize(&x)
        })
    }
}
