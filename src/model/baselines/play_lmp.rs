//! Play-LMP (Lynch et al. 2019, "Learning Latent Plans from Play", section 3): a latent plan z between
//! the condition g (quantised language goal, vision, state) and the action chunk.
//! - Plan recognition: a bidirectional GRU over the chunk's steps (each step's normalised action with g)
//!   gives the posterior q(z | g, chunk), a diagonal Gaussian. The window's later observations are
//!   represented by the chunk itself: its actions are the joint targets those observations would show.
//! - Plan proposal: an MLP on g gives the prior p(z | g).
//! - A decoder MLP maps (g, z) to the chunk (MSE in normalised units; the paper's decoder is an RNN with
//!   a logistic mixture, here it matches the GCBC head so the two differ only by the plan).
//!
//! Training minimises the reconstruction with z drawn from the posterior plus beta KL(q || p); serving
//! draws z from the prior.

use super::core::{standard_normal, BaselineCore};
use super::settings::{BaselineSettings, PlayLmpSettings};
use super::{Baseline, BaselineKind, BaselineLoss};
use crate::model::conditioning::Observation;
use crate::model::config::ModelConfig;
use crate::model::policy::ShapeError;
use tch::nn::{Module, RNN};
use tch::{nn, Device, Kind, Tensor};

pub struct PlayLmpPolicy {
    pub core: BaselineCore,
    pub settings: PlayLmpSettings,
    recognition_in: nn::Linear,
    recognition: nn::GRU,
    recognition_out: nn::Linear,
    proposal: nn::Sequential,
    decoder: nn::Sequential,
}

/// A diagonal Gaussian by mean and log-variance, [B, latent] each.
struct Gaussian {
    mean: Tensor,
    log_var: Tensor,
}

impl Gaussian {
    fn from(stats: &Tensor) -> Self {
        let parts = stats.chunk(2, -1);
        Self { mean: parts[0].shallow_clone(), log_var: parts[1].clamp(-10.0, 5.0) }
    }

    fn draw(&self, eps: &Tensor) -> Tensor {
        &self.mean + (&self.log_var * 0.5).exp() * eps
    }

    /// KL(self || other), summed over the latent and averaged over the batch.
    fn kl(&self, other: &Gaussian) -> Tensor {
        let ratio = (&self.log_var - &other.log_var).exp();
        let mahalanobis = (&self.mean - &other.mean).square() / other.log_var.exp();
        ((ratio + mahalanobis - 1.0 - (&self.log_var - &other.log_var)) * 0.5).sum_dim_intlist(-1, false, Kind::Float).mean(Kind::Float)
    }
}

fn mlp(p: nn::Path, input: i64, hidden: i64, output: i64) -> nn::Sequential {
    nn::seq()
        .add(nn::linear(&p / 0, input, hidden, Default::default()))
        .add_fn(|x| x.mish())
        .add(nn::linear(&p / 1, hidden, hidden, Default::default()))
        .add_fn(|x| x.mish())
        .add(nn::linear(&p / 2, hidden, output, Default::default()))
}

impl PlayLmpPolicy {
    pub fn new(config: &ModelConfig, settings: &PlayLmpSettings, device: Device) -> Self {
        let core = BaselineCore::new(config, true, device);
        let p = core.vs.root();
        let (g, a, z, r, h) =
            (core.conditioning.dim(), core.config.action_dim, settings.latent_dim, settings.recognition_dim, settings.hidden_dim);
        let rnn = nn::RNNConfig { bidirectional: true, batch_first: true, ..Default::default() };
        Self {
            recognition_in: nn::linear(&p / "recognition_in", g + a, r, Default::default()),
            recognition: nn::gru(&p / "recognition", r, r, rnn),
            recognition_out: nn::linear(&p / "recognition_out", 2 * r, 2 * z, Default::default()),
            proposal: mlp(&p / "proposal", g, h, 2 * z),
            decoder: mlp(&p / "decoder", g + z, h, core.chunk_len()),
            settings: settings.clone(),
            core,
        }
    }

    /// q(z | g, chunk): x is the normalised chunk [B, H, A].
    fn recognise(&self, g: &Tensor, x: &Tensor) -> Gaussian {
        let steps = x.size()[1];
        let input = Tensor::cat(&[x.shallow_clone(), g.unsqueeze(1).expand([-1, steps, -1], false)], -1);
        let (out, _) = self.recognition.seq(&self.recognition_in.forward(&input).mish());
        Gaussian::from(&self.recognition_out.forward(&out.mean_dim(1, false, Kind::Float)))
    }

    fn decode(&self, g: &Tensor, z: &Tensor) -> Tensor {
        let c = &self.core.config;
        self.decoder.forward(&Tensor::cat(&[g.shallow_clone(), z.shallow_clone()], -1)).view([-1, c.horizon, c.action_dim])
    }

    /// The chunk decoded from the posterior mean of `actions`' own plan, in robot units: how well plan
    /// recognition tells the ways of doing a task apart (tests/multimodality.rs).
    pub fn reconstruct(&mut self, obs: &Observation, actions: &Tensor) -> Result<Tensor, ShapeError> {
        let x = self.core.normalized_target(obs, actions)?.to_kind(Kind::Float);
        Ok(tch::no_grad(|| {
            let g = self.core.conditioning.forward(obs, false).g;
            let plan = self.recognise(&g, &x).mean;
            self.core.action_normalizer.unnormalize(&self.decode(&g, &plan))
        }))
    }
}

impl Baseline for PlayLmpPolicy {
    fn kind(&self) -> BaselineKind {
        BaselineKind::PlayLmp
    }
    fn core(&self) -> &BaselineCore {
        &self.core
    }
    fn core_mut(&mut self) -> &mut BaselineCore {
        &mut self.core
    }

    fn loss(&mut self, obs: &Observation, actions: &Tensor, train: bool) -> Result<BaselineLoss, ShapeError> {
        let x = self.core.normalized_target(obs, actions)?.to_kind(Kind::Float);
        let cond = self.core.conditioning.forward(obs, train);
        let posterior = self.recognise(&cond.g, &x);
        let prior = Gaussian::from(&self.proposal.forward(&cond.g));
        let z = posterior.draw(&posterior.mean.randn_like());
        let reconstruction = self.decode(&cond.g, &z).mse_loss(&x, tch::Reduction::Mean);
        let kl = posterior.kl(&prior);
        let terms = vec![("reconstruction", reconstruction.double_value(&[])), ("kl", kl.double_value(&[]))];
        let mut loss = self.core.loss(&reconstruction + &kl * self.settings.beta, cond.language.as_ref(), terms);
        loss.action_loss = reconstruction.double_value(&[]);
        Ok(loss)
    }

    /// Decodes a plan drawn from the prior p(z | g).
    fn predict(&mut self, obs: &Observation, seed: Option<i64>) -> Tensor {
        tch::no_grad(|| {
            let g = self.core.conditioning.forward(obs, false).g;
            let prior = Gaussian::from(&self.proposal.forward(&g));
            let eps = standard_normal(&prior.mean.size(), seed, g.device());
            self.core.action_normalizer.unnormalize(&self.decode(&g, &prior.draw(&eps)))
        })
    }

    fn settings(&self) -> BaselineSettings {
        BaselineSettings { play_lmp: self.settings.clone(), ..Default::default() }
    }
}
