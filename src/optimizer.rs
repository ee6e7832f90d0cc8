//! The optimiser every trainer here uses: AdamW (betas 0.95 / 0.999, weight decay 1e-6, as
//! diffusion_policy), a linear warm-up then cosine decay of the learning rate, and gradient clipping.

use tch::nn::{self, OptimizerConfig};

#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OptimizerSettings {
    /// Peak learning rate (paper: 1e-4 CALVIN, 2.5e-4 Franka Kitchen and real world).
    pub learning_rate: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub weight_decay: f64,
    pub warmup_steps: i64,
    /// Global L2 norm gradients are clipped to (0 disables clipping).
    pub grad_clip_norm: f64,
}

impl Default for OptimizerSettings {
    fn default() -> Self {
        Self { learning_rate: 2.5e-4, beta1: 0.95, beta2: 0.999, weight_decay: 1e-6, warmup_steps: 500, grad_clip_norm: 1.0 }
    }
}

pub struct Optimizer {
    opt: nn::Optimizer,
    settings: OptimizerSettings,
    total_steps: i64,
    step: i64,
}

impl Optimizer {
    pub fn new(vs: &nn::VarStore, settings: &OptimizerSettings, total_steps: i64) -> Result<Self, tch::TchError> {
        let adamw = nn::AdamW { beta1: settings.beta1, beta2: settings.beta2, wd: settings.weight_decay, eps: 1e-8, amsgrad: false };
        let opt = adamw.build(vs, settings.learning_rate)?;
        Ok(Self { opt, settings: settings.clone(), total_steps: total_steps.max(1), step: 0 })
    }

    /// Learning rate at `step`: linear warm-up to the peak, then cosine decay to 0 at `total_steps`.
    pub fn learning_rate_at(&self, step: i64) -> f64 {
        let peak = self.settings.learning_rate;
        let warm = self.settings.warmup_steps.min(self.total_steps / 2).max(0);
        if step < warm {
            return peak * (step + 1) as f64 / warm as f64;
        }
        let progress = (step - warm) as f64 / (self.total_steps - warm).max(1) as f64;
        peak * 0.5 * (1.0 + (std::f64::consts::PI * progress.min(1.0)).cos())
    }

    /// One update from `loss`; returns the learning rate used.
    pub fn step(&mut self, loss: &tch::Tensor) -> f64 {
        let lr = self.learning_rate_at(self.step);
        self.opt.set_lr(lr);
        self.opt.zero_grad();
        loss.backward();
        if self.settings.grad_clip_norm > 0.0 {
            self.opt.clip_grad_norm(self.settings.grad_clip_norm);
        }
        self.opt.step();
        self.step += 1;
        lr
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warmup_then_cosine_to_zero() {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let _ = vs.root().var("w", &[1], nn::Init::Const(0.0));
        let o = Optimizer::new(&vs, &OptimizerSettings { warmup_steps: 10, ..Default::default() }, 110).unwrap();
        assert!((o.learning_rate_at(9) - 2.5e-4).abs() < 1e-12);
        assert!((o.learning_rate_at(60) - 1.25e-4).abs() < 1e-9);
        assert!(o.learning_rate_at(110) < 1e-12);
    }
}
