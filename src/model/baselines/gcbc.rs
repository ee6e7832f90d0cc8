//! GCBC baseline (paper section 4, after CALVIN's implementation): the same condition g as PlayFusion
//! (language goal network without its VQ, visual encoders, joint state), with a deterministic MLP head
//! that regresses the whole normalised chunk with MSE. It cannot represent multimodal play: where the
//! data holds two ways to do a task it predicts their average (see tests/multimodality.rs).

use super::settings::{BaselineSettings, GcbcSettings};
use super::{Baseline, BaselineCore, BaselineKind, BaselineLoss};
use crate::model::conditioning::Observation;
use crate::model::config::ModelConfig;
use crate::model::policy::ShapeError;
use tch::{nn, nn::Module, Device, Tensor};

pub struct GcbcPolicy {
    pub core: BaselineCore,
    head: nn::Sequential,
    pub settings: GcbcSettings,
}

impl GcbcPolicy {
    pub fn new(config: &ModelConfig, settings: &GcbcSettings, device: Device) -> Self {
        let core = BaselineCore::new(config, false, device);
        let root = core.vs.root();
        let (g, h) = (core.conditioning.dim(), settings.hidden_dim);
        let head = nn::seq()
            .add(nn::linear(&root / "head" / 0, g, h, Default::default()))
            .add_fn(|x| x.mish())
            .add(nn::linear(&root / "head" / 1, h, h, Default::default()))
            .add_fn(|x| x.mish())
            .add(nn::linear(&root / "head" / 2, h, core.chunk_len(), Default::default()));
        Self { core, head, settings: settings.clone() }
    }

    fn predict_normalized(&mut self, obs: &Observation, train: bool) -> Tensor {
        let g = self.core.conditioning.forward(obs, train).g;
        let c = &self.core.config;
        self.head.forward(&g).view([obs.batch_size(), c.horizon, c.action_dim])
    }
}

impl Baseline for GcbcPolicy {
    fn kind(&self) -> BaselineKind {
        BaselineKind::Gcbc
    }
    fn core(&self) -> &BaselineCore {
        &self.core
    }
    fn core_mut(&mut self) -> &mut BaselineCore {
        &mut self.core
    }

    /// MSE between the predicted and the recorded normalised chunk.
    fn loss(&mut self, obs: &Observation, actions: &Tensor, train: bool) -> Result<BaselineLoss, ShapeError> {
        let target = self.core.normalized_target(obs, actions)?;
        let mse = self.predict_normalized(obs, train).mse_loss(&target, tch::Reduction::Mean);
        Ok(self.core.loss(mse, None, Vec::new()))
    }

    /// The regressed chunk (deterministic: `seed` is not used).
    fn predict(&mut self, obs: &Observation, _seed: Option<i64>) -> Tensor {
        tch::no_grad(|| {
            let x = self.predict_normalized(obs, false);
            self.core.action_normalizer.unnormalize(&x)
        })
    }

    fn settings(&self) -> BaselineSettings {
        BaselineSettings { gcbc: self.settings.clone(), ..Default::default() }
    }
}
