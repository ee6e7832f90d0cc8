//! Few-step sampling of a consistency student (Song et al. 2023, "Consistency Models", Algorithm 1,
//! multistep consistency sampling; Prasad et al. 2024, "Consistency Policy", for the policy form and its
//! reduced initial sample variance and preset chaining steps). The student is a PlayFusion network of
//! the teacher's architecture and conditioning. By default its output is read the teacher's way, as
//! epsilon at timestep t, and its consistency function is the clean chunk that epsilon implies,
//! f(x_t, t) = (x_t - sqrt(1 - abar_t) eps(x_t, t)) / sqrt(abar_t); `parameterisation` may read it as
//! v or as the clean chunk instead (parameterisation.rs). Distillation (train/distillation.rs) trains f
//! to map every point of the teacher's ODE trajectory to the trajectory's end.
//!
//! An n-step sample: x = s z, z ~ N(0, I) (s = `initial_noise_scale`); x_0 = f(x, c_1); then for each
//! further chaining timestep c_i: x = q(x_{c_i} | x_0) with fresh noise, x_0 = f(x, c_i). With
//! `renoise: deterministic` the noise is the epsilon the last evaluation implies instead, so each chaining
//! step is a DDIM jump from c_{i-1} to c_i (the gamma = 0 sampler of Kim et al. 2024, "Consistency
//! Trajectory Models"): a chunk is a function of its initial noise, as the teacher's DDIM chunk is.
//!
//! Real-time chunking: the frozen prefix enters each evaluation the way it enters DDIM's steps
//! (inpainting.rs): before f at c_i the sample is blended toward the executing chunk noised to c_i
//! (a policy trained with prefix conditioning reads its frozen steps clean instead), and the clean
//! result toward the executing chunk itself, so frozen steps come out equal to it.

use super::conditioning::Condition;
use super::inpainting::Inpainting;
use super::parameterisation::Parameterisation;
use super::policy::{NoiseSource, PlayFusionPolicy};
use serde::{Deserialize, Serialize};
use tch::{Kind, Tensor};

/// What x is re-noised with between chaining timesteps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Renoise {
    /// Fresh N(0, I) noise (Song et al.'s Algorithm 1).
    #[default]
    Fresh,
    /// The epsilon of the last evaluation (a DDIM jump to the next chaining timestep).
    Deterministic,
}

impl std::fmt::Display for Renoise {
    /// The config's spelling: `fresh` or `deterministic`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Renoise::Fresh => "fresh",
            Renoise::Deterministic => "deterministic",
        })
    }
}

/// How a consistency student samples (saved in its checkpoint's `consistency` metadata).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ConsistencySettings {
    /// Chaining timesteps, largest first: an n-step sample evaluates the student at the first n of them.
    /// Each must be on the distillation's time grid (the only timesteps the student was trained at).
    pub chain_timesteps: Vec<usize>,
    /// Steps served by default (1..=chain_timesteps.len()).
    pub steps: usize,
    /// Standard deviation of the initial sample (Consistency Policy's reduced initial sample variance;
    /// 1: the prior the teacher samples from).
    pub initial_noise_scale: f64,
    /// What x is re-noised with between chaining timesteps: `fresh` noise or the last evaluation's
    /// epsilon (`deterministic`). Files written before this field sample `fresh`.
    pub renoise: Renoise,
    /// How the student's output is read as its consistency function: `epsilon` (the teacher's
    /// reading), `v` or `sample` (parameterisation.rs). Files written before this field read `epsilon`.
    pub parameterisation: Parameterisation,
}

impl Default for ConsistencySettings {
    fn default() -> Self {
        Self {
            chain_timesteps: vec![45, 25, 10],
            steps: 2,
            initial_noise_scale: 1.0,
            renoise: Renoise::Fresh,
            parameterisation: Parameterisation::Epsilon,
        }
    }
}

impl ConsistencySettings {
    /// The first problem with these settings for a schedule of `train_steps` and the time grid `grid`
    /// (None: any timestep below `train_steps`): (field, value, what is allowed).
    pub fn check(&self, train_steps: usize, grid: Option<&[usize]>) -> Option<(&'static str, String, String)> {
        let chain = &self.chain_timesteps;
        if chain.is_empty() || chain.windows(2).any(|w| w[1] >= w[0]) || chain.iter().any(|&t| t >= train_steps) {
            return Some((
                "chain_timesteps",
                format!("{chain:?}"),
                format!("at least one timestep, strictly decreasing, each below {train_steps}"),
            ));
        }
        if let Some(off) = grid.and_then(|g| chain.iter().find(|t| !g.contains(t))) {
            return Some((
                "chain_timesteps",
                format!("{off}"),
                format!("a timestep of the distillation grid {:?}", grid.unwrap_or_default()),
            ));
        }
        if self.steps < 1 || self.steps > chain.len() {
            return Some(("steps", self.steps.to_string(), format!("in 1..={} (the chaining timesteps given)", chain.len())));
        }
        if !(self.initial_noise_scale > 0.0 && self.initial_noise_scale <= 1.0) {
            return Some(("initial_noise_scale", self.initial_noise_scale.to_string(), "in (0, 1]".into()));
        }
        None
    }

    /// The timesteps an n-step sample visits; an error names the allowed range.
    pub fn chain(&self, steps: usize) -> Result<&[usize], String> {
        if steps < 1 || steps > self.chain_timesteps.len() {
            return Err(format!(
                "{steps} consistency steps asked; this student chains 1..={} (timesteps {:?})",
                self.chain_timesteps.len(),
                self.chain_timesteps
            ));
        }
        Ok(&self.chain_timesteps[..steps])
    }
}

/// What a consistency student's checkpoint says about it (its `consistency` metadata).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConsistencyStudent {
    pub sampling: ConsistencySettings,
    /// The teacher's file name as given to distillation.
    pub teacher: String,
    /// The distillation's time grid (M steps) and its DSM weight.
    pub discretisation_steps: usize,
    pub dsm_weight: f64,
}

/// One chunk per batch element of `cond` in `chain.len()` student evaluations (module comment).
/// `shape` is [B, H, action_dim]; the result is normalised, like the sampler's x before unnormalising.
/// Also returns the U-Net codes of the last evaluation.
pub(crate) fn sample(
    policy: &mut PlayFusionPolicy,
    cond: &Condition,
    chain: &[usize],
    settings: &ConsistencySettings,
    seed: Option<i64>,
    inpainting: Option<&Inpainting>,
) -> (Tensor, Option<Tensor>) {
    let b = cond.g.size()[0];
    let shape = [b, policy.config.horizon, policy.config.action_dim];
    let device = policy.device();
    let mut noise = NoiseSource::new(seed, device);
    let mut blend_noise = NoiseSource::new(seed.map(|s| s ^ 0x5eed_1a9e), device);
    tch::no_grad(|| {
        let known = inpainting.map(|p| policy.action_normalizer.normalize(&p.actions.to_kind(Kind::Float)));
        let clean = inpainting
            .filter(|_| policy.config.diffusion.prefix_conditioning > 0.0)
            .map(|p| p.weights.ge(0.999).to_kind(Kind::Float).unsqueeze(-1));
        let serving = policy.fast_sampling() && device == tch::Device::Cpu;
        let film = serving.then(|| policy.film_for_every_step(chain, &cond.g, b));
        let mut x0 = noise.randn(&shape) * settings.initial_noise_scale;
        let mut eps: Option<Tensor> = None;
        let mut codes = None;
        for (i, &t) in chain.iter().enumerate() {
            let mut x = match &eps {
                None => x0.shallow_clone(),
                Some(e) => {
                    let tk = Tensor::full([b], t as i64, (Kind::Int64, device));
                    let z = match settings.renoise {
                        Renoise::Fresh => noise.randn(&shape),
                        Renoise::Deterministic => e.shallow_clone(),
                    };
                    policy.scheduler.add_noise(&x0, &z, &tk)
                }
            };
            if let (Some(p), Some(k)) = (inpainting, &known) {
                x = p.blend(&x, k, Some(t), &policy.scheduler, &blend_noise.randn(&shape));
            }
            if let (Some(m), Some(k)) = (&clean, &known) {
                x = k * m + &x * (m.ones_like() - m);
            }
            let out = match &film {
                Some(f) => policy.unet.denoise_serving(&x, &f[i]),
                None => policy.unet.forward_plain(&x, &Tensor::full([b], t as i64, (Kind::Int64, device)), &cond.g),
            };
            let abar = policy.scheduler.alpha_bar_at(&Tensor::full([b], t as i64, (Kind::Int64, device)), &x);
            let (f, implied) = settings.parameterisation.read(&policy.scheduler, &x, &out.eps, &abar, true);
            x0 = f;
            eps = Some(implied);
            codes = out.codes;
        }
        if let (Some(p), Some(k)) = (inpainting, &known) {
            x0 = p.blend(&x0, k, None, &policy.scheduler, &x0.zeros_like());
        }
        (x0, codes)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_are_checked_against_the_schedule_and_the_grid() {
        let s = ConsistencySettings::default();
        assert_eq!(s.check(50, None), None);
        let grid: Vec<usize> = (0..10).rev().map(|i| i * 5).collect();
        assert_eq!(s.check(50, Some(&grid)), None);
        let off = ConsistencySettings { chain_timesteps: vec![45, 24], ..s.clone() };
        assert_eq!(off.check(50, Some(&grid)).map(|e| e.0), Some("chain_timesteps"));
        let rising = ConsistencySettings { chain_timesteps: vec![10, 45], ..s.clone() };
        assert!(rising.check(50, None).is_some());
        let too_many = ConsistencySettings { steps: 4, ..s.clone() };
        assert_eq!(too_many.check(50, None).map(|e| e.0), Some("steps"));
        let scale = ConsistencySettings { initial_noise_scale: 0.0, ..s.clone() };
        assert_eq!(scale.check(50, None).map(|e| e.0), Some("initial_noise_scale"));
        assert_eq!(s.chain(2).unwrap(), &[45, 25]);
        assert!(s.chain(4).unwrap_err().contains("1..=3"));
    }
}
