//! How a consistency student's network output F is read as its consistency function,
//! f(x_t, t) = c_skip(t) x_t + c_out(t) F(x_t, t) (Song et al. 2023, "Consistency Models", eq. 6), on
//! the teacher's DDPM schedule (a = sqrt(abar_t), s = sqrt(1 - abar_t)):
//! - `epsilon`: F is epsilon, read the teacher's way: c_skip = 1 / a, c_out = -s / a. Where the chain
//!   starts (abar small) f amplifies F's errors by s / a (8x at t = 45 of a 50-step cosine schedule),
//!   so a 1-step chunk carries the network's error in reproducing its own input, 8 times over.
//! - `v`: F is the velocity v = a eps - s x_0 (Salimans and Ho 2022): c_skip = a, c_out = -s. No
//!   amplification at any t; at the chain's start F is nearly the clean chunk itself.
//! - `sample`: F is the clean chunk: c_skip = 0, c_out = 1.
//!
//! The student starts from the teacher's weights whatever the reading; with `v` or `sample` it learns
//! to read its output anew during distillation. The epsilon f implies at x, (x - a f) / s, is what
//! deterministic re-noising and the student's own DDIM jumps use.

use super::diffusion::NoiseScheduler;
use serde::{Deserialize, Serialize};
use tch::Tensor;

/// The reading of a student's output (module comment). Files written before this field read `epsilon`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Parameterisation {
    /// The teacher's: the output is epsilon.
    #[default]
    Epsilon,
    /// The output is the velocity a eps - s x_0.
    V,
    /// The output is the clean chunk.
    Sample,
}

impl std::fmt::Display for Parameterisation {
    /// The config's spelling: `epsilon`, `v` or `sample`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Parameterisation::Epsilon => "epsilon",
            Parameterisation::V => "v",
            Parameterisation::Sample => "sample",
        })
    }
}

impl Parameterisation {
    /// (f(x, t), the epsilon it implies at x) for the network's output `out` at `x`, whose alpha-bar is
    /// `abar` (NoiseScheduler::alpha_bar_at); f clipped as the sampler clips when `clip`, the epsilon
    /// from the unclipped f.
    pub fn read(self, scheduler: &NoiseScheduler, x: &Tensor, out: &Tensor, abar: &Tensor, clip: bool) -> (Tensor, Tensor) {
        if self == Parameterisation::Epsilon {
            return (scheduler.predicted_original_at(x, out, abar, clip), out.shallow_clone());
        }
        let (a, s) = (abar.sqrt(), (abar.ones_like() - abar).sqrt());
        let (f, eps) = match self {
            Parameterisation::V => (x * &a - out * &s, x * &s + out * &a),
            _ => (out.shallow_clone(), (x - out * &a) / &s),
        };
        (if clip { scheduler.clipped(f) } else { f }, eps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::config::{BetaSchedule, DiffusionConfig};
    use tch::{Device, Kind};

    /// Each reading of the output its own exact value (epsilon, v or x_0 of the same noised chunk)
    /// gives back that chunk and that noise.
    #[test]
    fn each_reading_recovers_the_chunk_and_the_noise_from_its_own_target() {
        let s = NoiseScheduler::new(&DiffusionConfig {
            clip_sample: false,
            beta_schedule: BetaSchedule::SquaredcosCapV2,
            train_steps: 50,
            ..Default::default()
        });
        let (x0, eps) = (Tensor::randn([3, 4, 2], (Kind::Float, Device::Cpu)), Tensor::randn([3, 4, 2], (Kind::Float, Device::Cpu)));
        let t = Tensor::from_slice(&[45i64, 25, 5]);
        let x = s.add_noise(&x0, &eps, &t);
        let abar = s.alpha_bar_at(&t, &x);
        let v = &eps * abar.sqrt() - &x0 * (abar.ones_like() - &abar).sqrt();
        for (p, out) in [(Parameterisation::Epsilon, &eps), (Parameterisation::V, &v), (Parameterisation::Sample, &x0)] {
            let (f, e) = p.read(&s, &x, out, &abar, false);
            let gap = |a: &Tensor, b: &Tensor| (a - b).abs().max().double_value(&[]);
            assert!(gap(&f, &x0) < 1e-4 && gap(&e, &eps) < 1e-4, "{p}: chunk off by {}, noise by {}", gap(&f, &x0), gap(&e, &eps));
        }
    }

    #[test]
    fn files_without_the_field_read_epsilon() {
        assert_eq!(Parameterisation::default(), Parameterisation::Epsilon);
        let p: Parameterisation = serde_json::from_str("\"v\"").unwrap();
        assert_eq!(p, Parameterisation::V);
        assert!(serde_json::from_str::<Parameterisation>("\"velocity\"").is_err());
    }
}
