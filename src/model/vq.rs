//! Vector quantiser (VQ-VAE, van den Oord et al. 2017; PlayFusion eq. 5): a codebook of K discrete
//! latent codes, nearest-code assignment by L2, a straight-through gradient to the encoder, and the
//! codebook loss ||sg(z) - e||^2 and commitment loss ||z - sg(e)||^2 (mean squared, each weighted by beta
//! in the policy's total loss).
//!
//! Codebook collapse (a few codes win every assignment, the rest never move) is countered in two ways:
//! the codebook is initialised from the first batch of encoder outputs it sees in training, and codes
//! whose running usage falls below `dead_code_threshold` are re-seeded from random encoder outputs every
//! `reseed_every_steps` training steps. `fraction_used` and `perplexity` are reported in the metrics.

use crate::model::config::VqConfig;
use tch::{nn, Kind, Tensor};

/// Output of one quantisation.
pub struct Quantised {
    /// Straight-through quantised latent: the codes' values forward, the identity's gradient backward.
    pub z_q: Tensor,
    /// Index of the chosen code for each input vector.
    pub indices: Tensor,
    /// ||sg(z) - e||^2: moves the codes toward the encoder outputs.
    pub codebook_loss: Tensor,
    /// ||z - sg(e)||^2: keeps the encoder close to its chosen codes.
    pub commitment_loss: Tensor,
    /// exp(entropy) of the code histogram of this batch (K when every code is equally used).
    pub perplexity: f64,
    /// Fraction of the K codes chosen at least once in this batch.
    pub fraction_used: f64,
}

/// A codebook `e` of shape [K, D].
pub struct VectorQuantiser {
    pub codebook: Tensor,
    config: VqConfig,
    /// Exponential moving average of assignments per code per step (training only, not saved).
    usage: Tensor,
    initialised: bool,
    steps: i64,
}

impl VectorQuantiser {
    pub fn new(path: nn::Path, config: &VqConfig, dim: i64) -> Self {
        let k = config.codebook_size;
        let bound = 1.0 / k as f64;
        let codebook = path.var("codebook", &[k, dim], nn::Init::Uniform { lo: -bound, up: bound });
        let usage = Tensor::ones([k], (Kind::Float, path.device()));
        Self { codebook, config: config.clone(), usage, initialised: false, steps: 0 }
    }

    pub fn codebook_size(&self) -> i64 {
        self.config.codebook_size
    }

    /// Marks the codebook as already fitted (loaded from a checkpoint), so training does not re-initialise it.
    pub fn mark_initialised(&mut self) {
        self.initialised = true;
    }

    /// What training changes outside the codebook tensor: the usage EMA, the step count and whether
    /// the data-dependent initialisation ran (saved in a training state for exact resume).
    pub fn training_state(&self) -> (Tensor, i64, bool) {
        (self.usage.shallow_clone(), self.steps, self.initialised)
    }

    pub fn restore_training_state(&mut self, usage: &Tensor, steps: i64, initialised: bool) -> Result<(), String> {
        if usage.size() != self.usage.size() {
            return Err(format!("codebook usage has shape {:?}, the codebook needs {:?}", usage.size(), self.usage.size()));
        }
        tch::no_grad(|| self.usage.copy_(usage));
        self.steps = steps;
        self.initialised = initialised;
        Ok(())
    }

    /// Nearest code index for each row of `z` [N, D] by squared L2 distance.
    pub fn nearest(&self, z: &Tensor) -> Tensor {
        let d = z.pow_tensor_scalar(2).sum_dim_intlist(1, true, Kind::Float) - z.matmul(&self.codebook.tr()) * 2.0
            + self.codebook.pow_tensor_scalar(2).sum_dim_intlist(1, false, Kind::Float).unsqueeze(0);
        d.argmin(1, false)
    }

    /// Quantises the rows of `z` [N, D]. With `train`, applies the collapse remedies first.
    /// Inference only: the nearest codes and their indices, without losses or statistics.
    pub fn lookup(&self, z: &Tensor) -> (Tensor, Tensor) {
        let indices = self.nearest(z);
        (self.codebook.index_select(0, &indices), indices)
    }

    pub fn forward(&mut self, z: &Tensor, train: bool) -> Quantised {
        if train {
            self.maintain_codebook(z);
        }
        let indices = self.nearest(z);
        let e = self.codebook.index_select(0, &indices);
        let codebook_loss = (&e - z.detach()).pow_tensor_scalar(2).mean(Kind::Float);
        let commitment_loss = (z - e.detach()).pow_tensor_scalar(2).mean(Kind::Float);
        let z_q = z + (&e - z).detach();
        let (perplexity, fraction_used) = self.statistics(&indices, train);
        Quantised { z_q, indices, codebook_loss, commitment_loss, perplexity, fraction_used }
    }

    fn statistics(&mut self, indices: &Tensor, train: bool) -> (f64, f64) {
        let k = self.config.codebook_size;
        let counts = tch::no_grad(|| indices.bincount::<Tensor>(None, k).to_kind(Kind::Float));
        if train {
            tch::no_grad(|| {
                let _ = self.usage.g_mul_scalar_(0.99).g_add_(&(&counts * 0.01));
            });
        }
        let n = indices.size()[0].max(1) as f64;
        let p = &counts / n;
        let entropy = -(&p * (&p + 1e-10).log()).sum(Kind::Float).double_value(&[]);
        let used = counts.gt(0.0).to_kind(Kind::Float).sum(Kind::Float).double_value(&[]);
        (entropy.exp(), used / k as f64)
    }

    /// Data-dependent initialisation on the first training batch, then periodic dead-code re-seeding.
    fn maintain_codebook(&mut self, z: &Tensor) {
        let n = z.size()[0];
        if n == 0 {
            return;
        }
        if !self.initialised {
            self.reseed(z, &Tensor::ones([self.config.codebook_size], (Kind::Bool, z.device())));
            self.initialised = true;
        }
        self.steps += 1;
        if self.config.dead_code_threshold > 0.0 && self.steps % self.config.reseed_every_steps == 0 {
            let dead = self.usage.lt(self.config.dead_code_threshold);
            if dead.any().int64_value(&[]) != 0 {
                self.reseed(z, &dead);
                tch::no_grad(|| {
                    let _ = self.usage.masked_fill_(&dead, 1.0);
                });
            }
        }
    }

    /// Replaces the codes selected by `mask` [K] with random rows of `z` plus a little noise.
    fn reseed(&mut self, z: &Tensor, mask: &Tensor) {
        tch::no_grad(|| {
            let k = self.config.codebook_size;
            let n = z.size()[0];
            let pick = Tensor::randint(n, [k], (Kind::Int64, z.device()));
            let z = z.detach();
            let scale = z.std(false).double_value(&[]).max(1e-6) * 0.01;
            let candidates = z.index_select(0, &pick) + Tensor::randn_like(&self.codebook) * scale;
            let fresh = candidates.where_self(&mask.unsqueeze(1), &self.codebook);
            self.codebook.copy_(&fresh);
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vq_with(codes: &[f32], dim: i64) -> (nn::VarStore, VectorQuantiser) {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let cfg = VqConfig { codebook_size: codes.len() as i64 / dim, ..Default::default() };
        let mut vq = VectorQuantiser::new(vs.root().sub("vq"), &cfg, dim);
        tch::no_grad(|| vq.codebook.copy_(&Tensor::from_slice(codes).view([-1, dim])));
        vq.mark_initialised();
        (vs, vq)
    }

    #[test]
    fn losses_match_a_hand_computed_example() {
        // Codes (0,0) and (2,2); inputs (0.5,0) -> code 0, (1.5,2.5) -> code 1.
        let (_vs, mut vq) = vq_with(&[0.0, 0.0, 2.0, 2.0], 2);
        let z = Tensor::from_slice(&[0.5f32, 0.0, 1.5, 2.5]).view([2, 2]);
        let q = vq.forward(&z, false);
        assert_eq!(Vec::<i64>::try_from(&q.indices).unwrap(), vec![0, 1]);
        // squared errors: 0.25, 0, 0.25, 0.25 -> mean 0.1875
        assert!((q.codebook_loss.double_value(&[]) - 0.1875).abs() < 1e-7);
        assert!((q.commitment_loss.double_value(&[]) - 0.1875).abs() < 1e-7);
        assert!((q.perplexity - 2.0).abs() < 1e-6);
        assert!((q.fraction_used - 1.0).abs() < 1e-9);
        let zq = Vec::<f32>::try_from(&q.z_q.flatten(0, -1)).unwrap();
        assert_eq!(zq, vec![0.0, 0.0, 2.0, 2.0]);
    }

    #[test]
    fn straight_through_passes_the_gradient_to_the_encoder() {
        let (_vs, mut vq) = vq_with(&[0.0, 0.0, 2.0, 2.0], 2);
        let z = Tensor::from_slice(&[0.5f32, 0.0, 1.5, 2.5]).view([2, 2]).set_requires_grad(true);
        let q = vq.forward(&z, false);
        let weights = Tensor::from_slice(&[1.0f32, 2.0, 3.0, 4.0]).view([2, 2]);
        (&q.z_q * &weights).sum(Kind::Float).backward();
        let g = Vec::<f32>::try_from(&z.grad().flatten(0, -1)).unwrap();
        assert_eq!(g, vec![1.0, 2.0, 3.0, 4.0], "identity gradient through the quantiser");
        // The commitment loss also reaches the encoder; the codebook loss reaches only the codes.
        let z2 = z.detach().set_requires_grad(true);
        let q2 = vq.forward(&z2, false);
        q2.codebook_loss.backward();
        assert!(!z2.grad().defined() || z2.grad().abs().sum(Kind::Float).double_value(&[]) == 0.0);
        assert!(vq.codebook.grad().abs().sum(Kind::Float).double_value(&[]) > 0.0);
    }

    #[test]
    fn training_initialises_from_data_and_reseeds_dead_codes() {
        tch::manual_seed(0);
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let cfg = VqConfig { codebook_size: 64, dead_code_threshold: 0.5, reseed_every_steps: 5, ..Default::default() };
        let mut vq = VectorQuantiser::new(vs.root(), &cfg, 4);
        let z = Tensor::randn([256, 4], (Kind::Float, tch::Device::Cpu)) * 3.0 + 10.0;
        let first = vq.forward(&z, true);
        assert!(first.fraction_used > 0.3, "data-dependent init spreads codes: {}", first.fraction_used);
        // Data moves away: without re-seeding almost every code would die.
        let moved = Tensor::randn([256, 4], (Kind::Float, tch::Device::Cpu)) - 10.0;
        let mut last = 0.0;
        for _ in 0..200 {
            last = vq.forward(&moved, true).fraction_used;
        }
        assert!(last > 0.3, "dead codes were re-seeded onto the new data: {last}");
    }
}
