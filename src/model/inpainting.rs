//! Inpainting a chunk's prefix while it is sampled (real-time chunking, RTC: Black et al. 2025,
//! "Real-Time Execution of Action Chunking Flow Policies"; RePaint, Lugmayr et al. 2022, for the
//! diffusion form). The actions of the chunk the arm is executing that fall inside the new chunk's
//! horizon are known, each with a weight: 1 for the frozen steps that will run before the new chunk
//! can take over, decaying over an overlap, 0 where the sample is free. After every denoising step the
//! sample at noise level k is pulled toward the known actions noised to the same level,
//! x_k <- w q(x_k | prefix) + (1 - w) x_k, and the final clean sample toward the prefix itself, so
//! frozen steps come out equal to the executing chunk and the rest continues it.

use super::diffusion::NoiseScheduler;
use tch::{Device, Kind, Tensor};

/// The known prefix of a chunk, in robot units, with its per-step weights.
pub struct Inpainting {
    /// [B, H, action_dim] known actions (rows with weight 0 are ignored); B = 1 applies to every
    /// batch element.
    pub actions: Tensor,
    /// [B, H] weights in [0, 1] (B = 1 likewise).
    pub weights: Tensor,
}

impl Inpainting {
    /// One batch element from rows of H actions and H weights.
    pub fn from_rows(actions: &[Vec<f64>], weights: &[f64], device: Device) -> Self {
        let h = actions.len() as i64;
        let flat: Vec<f32> = actions.iter().flatten().map(|&x| x as f32).collect();
        let w: Vec<f32> = weights.iter().map(|&x| x.clamp(0.0, 1.0) as f32).collect();
        Self {
            actions: Tensor::from_slice(&flat).view([1, h, -1]).to_device(device),
            weights: Tensor::from_slice(&w).view([1, h]).to_device(device),
        }
    }

    /// Blends `x` (normalised, at noise level `level`; None: the clean sample) toward `known` (the
    /// normalised prefix) noised to that level with `noise`.
    pub fn blend(&self, x: &Tensor, known: &Tensor, level: Option<usize>, scheduler: &NoiseScheduler, noise: &Tensor) -> Tensor {
        let target = match level {
            Some(k) => scheduler.add_noise(known, noise, &Tensor::full([x.size()[0]], k as i64, (Kind::Int64, x.device()))),
            None => known.shallow_clone(),
        };
        let w = self.weights.unsqueeze(-1);
        &target * &w + x * (w.ones_like() - &w)
    }
}
