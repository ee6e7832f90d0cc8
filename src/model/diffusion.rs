//! DDPM noise schedule and the DDPM / DDIM reverse steps (paper eqs. 3-4, epsilon prediction).
//!
//! Numbers follow Python `diffusers` (DDPMScheduler with `fixed_small` variance, DDIMScheduler with
//! eta = 0, `leading` timestep spacing, `set_alpha_to_one`): betas are computed in f64 and stored as f32,
//! `alphas_cumprod` is a running f32 product, exactly as diffusers does, so the golden test holds to 1e-6.
//! Unlike diffusers-rs and candle, the cosine schedule uses real division (their integer division
//! yields betas = [0, ..., 0, 0.999]).

use crate::model::config::{BetaSchedule, DiffusionConfig, SamplerKind};
use serde::Serialize;
use tch::Tensor;

/// The forward process q(x_k | x_0) and the reverse-step coefficients.
#[derive(Debug, Clone, Serialize)]
pub struct NoiseScheduler {
    pub train_steps: usize,
    pub betas: Vec<f32>,
    pub alphas_cumprod: Vec<f32>,
    #[serde(skip)]
    clip_sample: Option<f64>,
}

/// alpha_bar of the squaredcos_cap_v2 schedule at fractional time t in [0, 1].
fn cosine_alpha_bar(t: f64) -> f64 {
    let c = ((t + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2).cos();
    c * c
}

impl NoiseScheduler {
    pub fn new(config: &DiffusionConfig) -> Self {
        let n = config.train_steps;
        let betas: Vec<f32> = match config.beta_schedule {
            BetaSchedule::SquaredcosCapV2 => (0..n)
                .map(|i| {
                    let (t1, t2) = (i as f64 / n as f64, (i + 1) as f64 / n as f64);
                    (1.0 - cosine_alpha_bar(t2) / cosine_alpha_bar(t1)).min(0.999) as f32
                })
                .collect(),
            // torch.linspace in float32: start + i * step, with step computed in float32.
            BetaSchedule::Linear => {
                let (start, end) = (config.beta_start as f32, config.beta_end as f32);
                let step = (end - start) / (n as f32 - 1.0);
                let half = n / 2;
                (0..n).map(|i| if i < half { start + step * i as f32 } else { end - step * (n - 1 - i) as f32 }).collect()
            }
        };
        let mut alphas_cumprod = Vec::with_capacity(n);
        let mut acc = 1.0f32;
        for b in &betas {
            acc *= 1.0 - b;
            alphas_cumprod.push(acc);
        }
        let clip_sample = config.clip_sample.then_some(config.clip_sample_range);
        Self { train_steps: n, betas, alphas_cumprod, clip_sample }
    }

    /// Timesteps visited by a sampler, largest first (diffusers `leading` spacing, steps_offset 0).
    pub fn timesteps(&self, sampler: SamplerKind, inference_steps: usize) -> Vec<usize> {
        let k = match sampler {
            SamplerKind::Ddpm => self.train_steps,
            // A consistency student chains its own timesteps (model/consistency.rs); DDIM's grid of K here.
            SamplerKind::Ddim | SamplerKind::Consistency => inference_steps.clamp(1, self.train_steps),
        };
        let ratio = self.train_steps / k;
        (0..k).rev().map(|i| i * ratio).collect()
    }

    /// Noised sample x_k = sqrt(abar_k) x_0 + sqrt(1 - abar_k) eps, for a batch of timesteps.
    pub fn add_noise(&self, x0: &Tensor, noise: &Tensor, timesteps: &Tensor) -> Tensor {
        let abar = Tensor::from_slice(&self.alphas_cumprod).to_device(x0.device()).index_select(0, timesteps);
        let shape: Vec<i64> = std::iter::once(-1).chain(std::iter::repeat_n(1, x0.dim() - 1)).collect();
        let abar = abar.view(shape.as_slice());
        x0 * abar.sqrt() + noise * (abar.ones_like() - &abar).sqrt()
    }

    /// Posterior variance of the DDPM step at t (`fixed_small`), clamped at 1e-20 as diffusers does.
    pub fn ddpm_variance(&self, t: usize) -> f64 {
        let abar_t = self.alphas_cumprod[t] as f64;
        let abar_prev = if t > 0 { self.alphas_cumprod[t - 1] as f64 } else { 1.0 };
        let beta_t = 1.0 - abar_t / abar_prev;
        ((1.0 - abar_prev) / (1.0 - abar_t) * beta_t).max(1e-20)
    }

    fn predicted_original(&self, sample: &Tensor, eps: &Tensor, abar_t: f64) -> Tensor {
        self.clipped((sample - eps * (1.0 - abar_t).sqrt()) / abar_t.sqrt())
    }

    /// alpha_bar at each of a batch of timesteps, shaped [B, 1, ..] to broadcast over `like`; the index
    /// `train_steps` stands for the clean sample (alpha_bar = 1).
    pub fn alpha_bar_at(&self, timesteps: &Tensor, like: &Tensor) -> Tensor {
        let table: Vec<f32> = self.alphas_cumprod.iter().copied().chain(std::iter::once(1.0)).collect();
        let abar = Tensor::from_slice(&table).to_device(like.device()).index_select(0, timesteps);
        let shape: Vec<i64> = std::iter::once(-1).chain(std::iter::repeat_n(1, like.dim() - 1)).collect();
        abar.view(shape.as_slice())
    }

    /// The clean sample implied by epsilon at each element's own timestep (`abar` from `alpha_bar_at`),
    /// clipped as the sampler clips it when `clip`.
    pub fn predicted_original_at(&self, sample: &Tensor, eps: &Tensor, abar: &Tensor, clip: bool) -> Tensor {
        let x0 = (sample - eps * (abar.ones_like() - abar).sqrt()) / abar.sqrt();
        if clip {
            self.clipped(x0)
        } else {
            x0
        }
    }

    /// `x0` clipped as the sampler clips a predicted clean sample (unchanged when it does not clip).
    pub fn clipped(&self, x0: Tensor) -> Tensor {
        match self.clip_sample {
            Some(r) => x0.clamp(-r, r),
            None => x0,
        }
    }

    /// The DDIM step (eta = 0) of `ddim_step` for a batch, each element from its own `abar_from` to its
    /// own `abar_to` (1: to the clean sample).
    pub fn ddim_step_at(&self, eps: &Tensor, sample: &Tensor, abar_from: &Tensor, abar_to: &Tensor) -> Tensor {
        let x0 = self.predicted_original_at(sample, eps, abar_from, true);
        x0 * abar_to.sqrt() + eps * (abar_to.ones_like() - abar_to).sqrt()
    }

    /// One ancestral DDPM step x_t -> x_{t-1}; `noise` is the N(0, I) draw (unused at t = 0).
    pub fn ddpm_step(&self, eps: &Tensor, t: usize, sample: &Tensor, noise: &Tensor) -> Tensor {
        let abar_t = self.alphas_cumprod[t] as f64;
        let abar_prev = if t > 0 { self.alphas_cumprod[t - 1] as f64 } else { 1.0 };
        let alpha_t = abar_t / abar_prev;
        let beta_t = 1.0 - alpha_t;
        let x0 = self.predicted_original(sample, eps, abar_t);
        let x0_coeff = abar_prev.sqrt() * beta_t / (1.0 - abar_t);
        let xt_coeff = alpha_t.sqrt() * (1.0 - abar_prev) / (1.0 - abar_t);
        let mean = x0 * x0_coeff + sample * xt_coeff;
        if t > 0 {
            mean + noise * self.ddpm_variance(t).sqrt()
        } else {
            mean
        }
    }

    /// One deterministic DDIM step (eta = 0) from t to `prev_t` (None: to the clean sample, abar = 1).
    pub fn ddim_step(&self, eps: &Tensor, t: usize, prev_t: Option<usize>, sample: &Tensor) -> Tensor {
        let abar_t = self.alphas_cumprod[t] as f64;
        let abar_prev = prev_t.map_or(1.0, |p| self.alphas_cumprod[p] as f64);
        let x0 = self.predicted_original(sample, eps, abar_t);
        x0 * abar_prev.sqrt() + eps * (1.0 - abar_prev).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(schedule: BetaSchedule, n: usize) -> DiffusionConfig {
        DiffusionConfig { beta_schedule: schedule, train_steps: n, ..Default::default() }
    }

    #[test]
    fn cosine_betas_are_not_the_integer_division_bug() {
        let s = NoiseScheduler::new(&cfg(BetaSchedule::SquaredcosCapV2, 50));
        assert!(s.betas[0] > 1e-4 && s.betas[0] < 1e-2, "first beta {}", s.betas[0]);
        assert!(s.betas.windows(2).all(|w| w[1] >= w[0]), "betas increase");
        assert!((s.betas[49] - 0.999).abs() < 1e-6);
    }

    #[test]
    fn ddim_timesteps_use_leading_spacing() {
        let s = NoiseScheduler::new(&cfg(BetaSchedule::SquaredcosCapV2, 50));
        assert_eq!(s.timesteps(SamplerKind::Ddim, 10), vec![45, 40, 35, 30, 25, 20, 15, 10, 5, 0]);
        assert_eq!(s.timesteps(SamplerKind::Ddpm, 10).len(), 50);
    }

    #[test]
    fn the_batched_ddim_step_is_the_scalar_one_at_every_element() {
        let s = NoiseScheduler::new(&cfg(BetaSchedule::SquaredcosCapV2, 50));
        let x = Tensor::from_slice(&[0.3f32, -0.7, 0.1, 0.9]).view([4, 1, 1]);
        let eps = Tensor::from_slice(&[1.0f32, 0.5, -2.0, 0.2]).view([4, 1, 1]);
        let (from, to) = ([45i64, 20, 5, 0], [40i64, 15, 50, 50]);
        let batched =
            s.ddim_step_at(&eps, &x, &s.alpha_bar_at(&Tensor::from_slice(&from), &x), &s.alpha_bar_at(&Tensor::from_slice(&to), &x));
        for i in 0..4 {
            let prev = (to[i] < 50).then_some(to[i] as usize);
            let one = s.ddim_step(&eps.get(i as i64), from[i] as usize, prev, &x.get(i as i64));
            let d = (batched.get(i as i64) - one).abs().max().double_value(&[]);
            assert!(d < 1e-6, "element {i}: {d}");
        }
    }

    #[test]
    fn ddim_step_with_true_noise_recovers_x0() {
        let s = NoiseScheduler::new(&DiffusionConfig { clip_sample: false, ..cfg(BetaSchedule::Linear, 100) });
        let x0 = Tensor::from_slice(&[0.3f32, -0.7, 0.1]);
        let eps = Tensor::from_slice(&[1.0f32, 0.5, -2.0]);
        let xt = s.add_noise(&x0, &eps, &Tensor::from_slice(&[60i64, 60, 60]));
        let back = s.ddim_step(&eps, 60, None, &xt);
        assert!((back - x0).abs().max().double_value(&[]) < 1e-5);
    }
}
