//! Exponential moving average of the weights (diffusion_policy's EMAModel): after update t the
//! shadow weights move toward the live ones with decay 1 - (1 + t)^-power, clamped to [0, max_decay].
//! Checkpoints and validation use the shadow model.

use super::config::EmaSettings;
use super::learner::Learner;
use tch::Tensor;

pub struct Ema {
    pub settings: EmaSettings,
    /// (live, shadow) variable pairs, by name.
    pairs: Vec<(Tensor, Tensor)>,
}

impl Ema {
    /// Pairs every variable of `live` with the same-named one of `shadow` and copies live into shadow.
    pub fn new(settings: &EmaSettings, live: &Learner, shadow: &mut Learner) -> Self {
        let shadow_vars = shadow.vs().variables();
        let mut pairs: Vec<(String, Tensor, Tensor)> = live
            .vs()
            .variables()
            .into_iter()
            .map(|(name, t)| {
                let s = shadow_vars[&name].shallow_clone();
                (name, t, s)
            })
            .collect();
        pairs.sort_by(|a, b| a.0.cmp(&b.0));
        let ema = Self { settings: settings.clone(), pairs: pairs.into_iter().map(|(_, a, b)| (a, b)).collect() };
        ema.copy_live();
        shadow.copy_metadata_from(live);
        ema
    }

    pub fn decay_at(&self, step: i64) -> f64 {
        (1.0 - (1.0 + step as f64).powf(-self.settings.power)).clamp(0.0, self.settings.max_decay)
    }

    /// Folds the live weights into the shadow after update number `step` (0-based).
    pub fn update(&mut self, step: i64) {
        let d = if self.settings.enabled { self.decay_at(step) } else { 0.0 };
        tch::no_grad(|| {
            for (live, shadow) in &mut self.pairs {
                let _ = shadow.lerp_(live, 1.0 - d);
            }
        });
    }

    fn copy_live(&self) {
        tch::no_grad(|| {
            for (live, shadow) in &self.pairs {
                let mut s = shadow.shallow_clone();
                s.copy_(live);
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decay_follows_the_schedule() {
        let cfg = crate::model::config::ModelConfig::default();
        let mut settings = crate::model::baselines::BaselineSettings::default();
        settings.gcbc.hidden_dim = 8;
        let live = Learner::new(super::super::config::PolicyKind::Gcbc, &cfg, &settings, tch::Device::Cpu);
        let mut shadow = Learner::new(super::super::config::PolicyKind::Gcbc, &cfg, &settings, tch::Device::Cpu);
        let ema = Ema::new(&EmaSettings::default(), &live, &mut shadow);
        assert_eq!(ema.decay_at(0), 0.0);
        assert!((ema.decay_at(15) - (1.0 - 16f64.powf(-0.75))).abs() < 1e-12);
        assert_eq!(ema.decay_at(i64::MAX / 2), 0.9999);
    }
}
