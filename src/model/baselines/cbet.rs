//! C-BeT (Cui et al. 2022, "From Play to Policy: Conditional Behavior Generation from Uncurated Robot
//! Data"; Behavior Transformers, Shafiullah et al. 2022): each action is a k-means bin plus a residual
//! offset. A causal transformer reads the condition g (quantised language goal, vision, state) and the
//! chunk's earlier actions, and for every step predicts the bin class (focal loss) and each bin's offset
//! (MSE on the recorded bin's). Serving draws each step's bin from the softmax at a temperature, adds its
//! offset, and feeds the action back for the next step, so one chunk follows one mode of the play.

use super::action_bins::ActionBins;
use super::causal_transformer::CausalTransformer;
use super::core::BaselineCore;
use super::settings::{BaselineSettings, CbetSettings};
use super::{Baseline, BaselineKind, BaselineLoss};
use crate::model::conditioning::Observation;
use crate::model::config::ModelConfig;
use crate::model::policy::ShapeError;
use tch::{nn, nn::Module, Device, Kind, Tensor};

pub struct CbetPolicy {
    pub core: BaselineCore,
    pub settings: CbetSettings,
    pub bins: ActionBins,
    condition_in: nn::Linear,
    action_in: nn::Linear,
    start: Tensor,
    position: Tensor,
    transformer: CausalTransformer,
    bin_head: nn::Linear,
    offset_head: nn::Linear,
}

impl CbetPolicy {
    pub fn new(config: &ModelConfig, settings: &CbetSettings, device: Device) -> Self {
        let core = BaselineCore::new(config, true, device);
        let p = core.vs.root();
        let (w, a, k) = (settings.width, core.config.action_dim, settings.bins);
        let init = nn::Init::Randn { mean: 0.0, stdev: 0.02 };
        Self {
            bins: ActionBins::new(&p / "bins", k, a),
            condition_in: nn::linear(&p / "condition_in", core.conditioning.dim(), w, Default::default()),
            action_in: nn::linear(&p / "action_in", a, w, Default::default()),
            start: p.var("start", &[w], init),
            position: p.var("position", &[core.config.horizon, w], init),
            transformer: CausalTransformer::new(&p / "transformer", w, settings.layers, settings.heads),
            bin_head: nn::linear(&p / "bin_head", w, k, Default::default()),
            offset_head: nn::linear(&p / "offset_head", w, k * a, Default::default()),
            settings: settings.clone(),
            core,
        }
    }

    /// Outputs for steps 0..T given the projected condition [B, w] and the earlier normalised actions
    /// `previous` [B, T-1, A] (step t reads steps before t).
    fn outputs(&self, condition: &Tensor, previous: &Tensor) -> Tensor {
        let b = condition.size()[0];
        let t = previous.size()[1] + 1;
        let first = self.start.view([1, 1, -1]).expand([b, 1, -1], false);
        let fed = Tensor::cat(&[first, self.action_in.forward(previous)], 1);
        let tokens = fed + condition.unsqueeze(1) + self.position.narrow(0, 0, t).unsqueeze(0);
        self.transformer.forward(&tokens)
    }

    /// Per-step bin logits [B, T, k] and offsets [B, T, k, A] from transformer outputs.
    fn heads(&self, out: &Tensor) -> (Tensor, Tensor) {
        let (b, t, _) = out.size3().expect("outputs are [B, T, w]");
        let offsets = self.offset_head.forward(out).view([b, t, self.bins.k(), self.core.config.action_dim]);
        (self.bin_head.forward(out), offsets)
    }
}

/// The offset each row predicts for bin `bin` [B, T]: offsets [B, T, k, A] to [B, T, A].
fn offset_of(offsets: &Tensor, bin: &Tensor) -> Tensor {
    let a = offsets.size()[3];
    let idx = bin.unsqueeze(-1).unsqueeze(-1).expand([-1, -1, 1, a], false);
    offsets.gather(2, &idx, false).squeeze_dim(2)
}

/// Focal loss -(1 - p_t)^gamma log p_t (Lin et al. 2017), averaged: logits [..., k], target [...].
fn focal_loss(logits: &Tensor, target: &Tensor, gamma: f64) -> Tensor {
    let log_p = logits.log_softmax(-1, Kind::Float).gather(-1, &target.unsqueeze(-1), false).squeeze_dim(-1);
    let weight = (log_p.exp().neg() + 1.0).clamp_min(0.0).pow_tensor_scalar(gamma);
    (weight * log_p).neg().mean(Kind::Float)
}

impl Baseline for CbetPolicy {
    fn kind(&self) -> BaselineKind {
        BaselineKind::Cbet
    }
    fn core(&self) -> &BaselineCore {
        &self.core
    }
    fn core_mut(&mut self) -> &mut BaselineCore {
        &mut self.core
    }

    /// The normalisers, then the bins on the normalised training actions (seeded: the same data gives
    /// the same bins).
    fn fit_data(&mut self, actions: &Tensor, states: &Tensor) {
        self.core.fit_normalizers(actions, states);
        let rows = actions.to_kind(Kind::Float).reshape([-1, self.core.config.action_dim]);
        let x = self.core.action_normalizer.normalize(&rows);
        self.bins.fit(&x, self.settings.kmeans_iterations, 0x00c0_be70);
    }

    fn loss(&mut self, obs: &Observation, actions: &Tensor, train: bool) -> Result<BaselineLoss, ShapeError> {
        let x = self.core.normalized_target(obs, actions)?.to_kind(Kind::Float);
        let cond = self.core.conditioning.forward(obs, train);
        let h = self.core.config.horizon;
        let out = self.outputs(&self.condition_in.forward(&cond.g), &x.narrow(1, 0, h - 1));
        let (logits, offsets) = self.heads(&out);
        let bin = self.bins.assign(&x);
        let focal = focal_loss(&logits, &bin, self.settings.focal_gamma);
        let residual = &x - self.bins.centers.index_select(0, &bin.flatten(0, 1)).view_as(&x);
        let offset = offset_of(&offsets, &bin).mse_loss(&residual, tch::Reduction::Mean);
        let action = &focal + &offset * self.settings.offset_loss_weight;
        let terms = vec![("focal", focal.double_value(&[])), ("offset", offset.double_value(&[]))];
        Ok(self.core.loss(action, cond.language.as_ref(), terms))
    }

    fn predict(&mut self, obs: &Observation, seed: Option<i64>) -> Tensor {
        use rand::{Rng, SeedableRng};
        let mut rng = match seed {
            Some(s) => rand::rngs::StdRng::seed_from_u64(s as u64),
            None => rand::rngs::StdRng::from_os_rng(),
        };
        tch::no_grad(|| {
            let cond = self.core.conditioning.forward(obs, false);
            let condition = self.condition_in.forward(&cond.g);
            let (b, dev) = (obs.batch_size(), condition.device());
            let mut steps: Vec<Tensor> = Vec::new();
            // Token t is the previous action (the start token at t = 0) plus g and position t, as in
            // `outputs`; the cache keeps each block's keys and values so every step costs one token.
            let mut cache = self.transformer.empty_cache();
            for t in 0..self.core.config.horizon {
                let fed = match steps.last() {
                    Some(prev) => self.action_in.forward(prev),
                    None => self.start.view([1, 1, -1]).expand([b, 1, -1], false),
                };
                let token = fed + condition.unsqueeze(1) + self.position.narrow(0, t, 1).unsqueeze(0);
                let out = self.transformer.step(&token, &mut cache);
                let (logits, offsets) = self.heads(&out);
                let probs = (logits.squeeze_dim(1) / self.settings.temperature).softmax(-1, Kind::Double);
                let drawn: Vec<i64> = (0..b)
                    .map(|i| {
                        let p = Vec::<f64>::try_from(&probs.get(i)).unwrap_or_default();
                        pick(&p, rng.random::<f64>())
                    })
                    .collect();
                let bin = Tensor::from_slice(&drawn).to_device(dev).unsqueeze(1); // [B, 1]
                let step = self.bins.centers.index_select(0, &bin.squeeze_dim(1)).unsqueeze(1) + offset_of(&offsets, &bin);
                steps.push(step);
            }
            self.core.action_normalizer.unnormalize(&Tensor::cat(&steps, 1))
        })
    }

    fn settings(&self) -> BaselineSettings {
        BaselineSettings { cbet: self.settings.clone(), ..Default::default() }
    }
}

/// The index whose cumulative probability first reaches `u` in [0, 1).
fn pick(p: &[f64], u: f64) -> i64 {
    let mut acc = 0.0;
    for (i, pi) in p.iter().enumerate() {
        acc += pi;
        if u < acc {
            return i as i64;
        }
    }
    p.len().saturating_sub(1) as i64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::synthetic::SyntheticPlay;

    /// The cached autoregressive draw is what the teacher-forced full pass says of the drawn chunk:
    /// every step is some bin's centre plus that bin's offset at that step, to 1e-5.
    #[test]
    fn a_cached_draw_agrees_with_the_full_pass_over_it() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny_model.yaml");
        let config = ModelConfig::from_yaml_file(&path).unwrap();
        let play = SyntheticPlay::new(&config, &["move the kettle"], &[2], 11, Device::Cpu);
        let settings = CbetSettings { bins: 8, width: 32, ..Default::default() };
        let mut policy = CbetPolicy::new(&config, &settings, Device::Cpu);
        let obs = play.observation(0, 3);
        let drawn = policy.predict(&obs, Some(7));
        tch::no_grad(|| {
            let chunk = policy.core.action_normalizer.normalize(&drawn);
            let condition = policy.condition_in.forward(&policy.core.conditioning.forward(&obs, false).g);
            let h = config.horizon;
            let (_, offsets) = policy.heads(&policy.outputs(&condition, &chunk.narrow(1, 0, h - 1)));
            let candidates = policy.bins.centers.view([1, 1, settings.bins, -1]) + offsets; // [B, H, k, A]
            let gap = (candidates - chunk.unsqueeze(2)).abs().amax([-1], false).amin([-1], false).max().double_value(&[]);
            assert!(gap < 1e-5, "a drawn step is no bin's centre plus offset under the full pass: {gap}");
        });
    }
}
