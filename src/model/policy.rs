//! PlayFusionPolicy (paper section 3): DDPM over normalised action chunks with the conditional U-Net
//! epsilon_theta(g, a^k, k), trained with L_PlayFusion (eq. 5), the diffusion loss plus
//! beta_1 (U-Net codebook + commitment) plus beta_2 (language codebook + commitment), and sampled from
//! N(0, I) through DDPM or DDIM (eq. 3). Observations and actions are in robot units at this boundary.

use super::conditioning::{Condition, Conditioning, Observation};
use super::consistency::{self, ConsistencyStudent};
use super::diffusion::NoiseScheduler;
use super::inpainting::Inpainting;
use super::normalizer::LimitsNormalizer;
use super::unet::ConditionalUnet1d;
use super::vq::{Quantised, VectorQuantiser};
use crate::model::config::{ModelConfig, SamplerKind};
use tch::{nn, Device, Kind, Tensor};

/// An observation or batch whose shape does not match the policy's configuration.
#[derive(Debug, thiserror::Error)]
#[error("{what} has shape {got:?}, the policy expects {expected}")]
pub struct ShapeError {
    pub what: String,
    pub got: Vec<i64>,
    pub expected: String,
}

/// Statistics of one vector quantiser on one batch.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct VqStats {
    pub codebook_loss: f64,
    pub commitment_loss: f64,
    pub perplexity: f64,
    pub fraction_used: f64,
}

impl VqStats {
    pub(crate) fn of(q: &Quantised) -> Self {
        Self {
            codebook_loss: q.codebook_loss.double_value(&[]),
            commitment_loss: q.commitment_loss.double_value(&[]),
            perplexity: q.perplexity,
            fraction_used: q.fraction_used,
        }
    }
}

/// The terms of L_PlayFusion for one batch; `total` carries the graph for backward.
pub struct LossTerms {
    pub total: Tensor,
    /// ||eps - eps_theta||^2 alone, with its graph (for tests of the gradient paths).
    pub diffusion_loss: Tensor,
    pub diffusion: f64,
    /// None when that bottleneck is disabled.
    pub unet_vq: Option<VqStats>,
    pub language_vq: Option<VqStats>,
}

/// A sampled chunk and the discrete codes it went through.
pub struct Chunk {
    /// [B, H, action_dim] in robot units (joint targets, then gripper width).
    pub actions: Tensor,
    /// Language code index per batch element (None without the language VQ).
    pub language_codes: Option<Vec<i64>>,
    /// U-Net code indices of the last denoising step, \[B\]\[T'\] (None without the U-Net VQ).
    pub unet_codes: Option<Vec<Vec<i64>>>,
}

/// N(0, I) draws for sampling: a seeded private generator, or libtorch's global one.
pub(crate) struct NoiseSource {
    rng: Option<rand::rngs::StdRng>,
    device: Device,
}

impl NoiseSource {
    pub(crate) fn new(seed: Option<i64>, device: Device) -> Self {
        use rand::SeedableRng;
        Self { rng: seed.map(|s| rand::rngs::StdRng::seed_from_u64(s as u64)), device }
    }

    pub(crate) fn randn(&mut self, shape: &[i64]) -> Tensor {
        use rand_distr::Distribution;
        match self.rng.as_mut() {
            Some(rng) => {
                let n: i64 = shape.iter().product();
                let v: Vec<f32> = (0..n).map(|_| rand_distr::StandardNormal.sample(rng)).collect();
                Tensor::from_slice(&v).view(shape).to_device(self.device)
            }
            None => Tensor::randn(shape, (Kind::Float, self.device)),
        }
    }
}

pub struct PlayFusionPolicy {
    pub config: ModelConfig,
    pub vs: nn::VarStore,
    pub conditioning: Conditioning,
    pub unet: ConditionalUnet1d,
    pub scheduler: NoiseScheduler,
    pub action_normalizer: LimitsNormalizer,
    /// The distinct instructions of the training annotations (saved in the checkpoint, so a user can
    /// see how far a new command is from anything the robot learned).
    pub training_instructions: Vec<String>,
    /// A consistency student's sampling (model/consistency.rs; None: a diffusion policy, the teacher).
    pub consistency: Option<ConsistencyStudent>,
    /// Sample with the optimised passes (`set_fast_sampling`).
    fast_sampling: bool,
    /// In data-parallel training, which rows of the global batch this process's batch is: the training
    /// noise, timesteps and prefix masks are drawn for the whole global batch and this slice kept, so
    /// N ranks on B/N windows each draw what one process on B would (train/data_parallel.rs).
    pub batch_shard: Option<BatchShard>,
}

/// Rows `start..start + len` of a global batch of `global` (`len` being the local batch).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BatchShard {
    pub start: i64,
    pub global: i64,
}

impl BatchShard {
    /// `draw(rows)` for the global batch, narrowed to the `b` local rows (no shard: `draw(b)`).
    fn draw(shard: Option<Self>, b: i64, draw: impl FnOnce(i64) -> Tensor) -> Tensor {
        match shard {
            Some(s) => draw(s.global).narrow(0, s.start, b),
            None => draw(b),
        }
    }
}

impl PlayFusionPolicy {
    /// Builds a randomly initialised policy (config must already be validated).
    pub fn new(config: &ModelConfig, device: Device) -> Self {
        let vs = nn::VarStore::new(device);
        let root = vs.root();
        let conditioning = Conditioning::new(&root / "cond", config);
        let unet = ConditionalUnet1d::new(&root / "unet", config, conditioning.dim());
        Self {
            config: config.clone(),
            scheduler: NoiseScheduler::new(&config.diffusion),
            action_normalizer: LimitsNormalizer::identity(config.action_dim as usize),
            conditioning,
            unet,
            vs,
            training_instructions: Vec::new(),
            consistency: None,
            fast_sampling: true,
            batch_shard: None,
        }
    }

    /// Sample with the optimised passes: the U-Net on the serving kernels (all K steps' FiLM in one
    /// product, time-major convolutions, bare code lookup) and the vision encoder on prepacked
    /// convolutions. False runs the plain passes, the reference the golden test holds them to. Off the
    /// CPU the plain passes run either way: the optimised ones are CPU code.
    pub fn set_fast_sampling(&mut self, on: bool) {
        self.fast_sampling = on;
        self.conditioning.prepacked_vision = on;
    }

    pub fn fast_sampling(&self) -> bool {
        self.fast_sampling
    }

    /// Fits the action and state normalisers on training data ([..., action_dim], [..., state_dim]).
    pub fn fit_normalizers(&mut self, actions: &Tensor, states: &Tensor) {
        self.action_normalizer = LimitsNormalizer::fit(actions);
        self.conditioning.state_normalizer = LimitsNormalizer::fit(states);
    }

    pub fn device(&self) -> Device {
        self.vs.device()
    }

    /// Checks every tensor of an observation against the configuration.
    pub fn check_observation(&self, obs: &Observation) -> Result<(), ShapeError> {
        let c = &self.config;
        let b = obs.state.size().first().copied().unwrap_or(0);
        let expect = |what: &str, t: &Tensor, shape: Vec<i64>| {
            if t.size() == shape {
                Ok(())
            } else {
                Err(ShapeError { what: what.into(), got: t.size(), expected: format!("{shape:?}") })
            }
        };
        expect("state", &obs.state, vec![b, c.obs_horizon, c.state_dim])?;
        expect("instruction embedding", &obs.instruction, vec![b, c.language.embedding_dim])?;
        if obs.images.len() != c.cameras.len() {
            return Err(ShapeError {
                what: "images".into(),
                got: vec![obs.images.len() as i64],
                expected: format!("{} cameras", c.cameras.len()),
            });
        }
        for (cam, img) in c.cameras.iter().zip(&obs.images) {
            expect(&format!("camera '{}'", cam.name), img, vec![b, c.obs_horizon, 3, cam.height, cam.width])?;
        }
        Ok(())
    }

    /// L_PlayFusion (eq. 5) on a training batch; `actions` is [B, H, action_dim] in robot units.
    pub fn loss(&mut self, obs: &Observation, actions: &Tensor) -> Result<LossTerms, ShapeError> {
        self.loss_terms(obs, actions, true)
    }

    /// L_PlayFusion on held-out data: no gradient and no codebook maintenance.
    pub fn validation_loss(&mut self, obs: &Observation, actions: &Tensor) -> Result<LossTerms, ShapeError> {
        tch::no_grad(|| self.loss_terms(obs, actions, false))
    }

    fn loss_terms(&mut self, obs: &Observation, actions: &Tensor, train: bool) -> Result<LossTerms, ShapeError> {
        self.check_observation(obs)?;
        let (b, c) = (obs.batch_size(), &self.config);
        if actions.size() != [b, c.horizon, c.action_dim] {
            return Err(ShapeError {
                what: "actions".into(),
                got: actions.size(),
                expected: format!("[{b}, {}, {}]", c.horizon, c.action_dim),
            });
        }
        let (beta_u, beta_l) = (c.unet.vq.beta, c.language.vq.beta);
        let cond = self.conditioning.forward(obs, train);
        let x0 = self.action_normalizer.normalize(actions);
        let (shard, dev, (h, a)) = (self.batch_shard.filter(|_| train), x0.device(), (c.horizon, c.action_dim));
        let noise = BatchShard::draw(shard, b, |n| Tensor::randn([n, h, a], (Kind::Float, dev)));
        let k = BatchShard::draw(shard, b, |n| Tensor::randint(self.scheduler.train_steps as i64, [n], (Kind::Int64, dev)));
        let mut noisy = self.scheduler.add_noise(&x0, &noise, &k);
        let committed = (train && c.diffusion.prefix_conditioning > 0.0).then(|| self.committed_prefix_mask(b, shard));
        if let Some(m) = &committed {
            noisy = &x0 * m + &noisy * (m.ones_like() - m);
        }
        let out = self.unet.forward(&noisy, &k, &cond.g, train);
        let diffusion = match &committed {
            None => out.eps.mse_loss(&noise, tch::Reduction::Mean),
            Some(m) => {
                let free = m.ones_like() - m;
                let err = (&out.eps - &noise).square() * &free;
                err.sum(Kind::Float) / (free.sum(Kind::Float) * c.action_dim as f64).clamp_min(1.0)
            }
        };
        let mut total = diffusion.shallow_clone();
        if let Some(q) = &out.quantised {
            total = &total + (&q.codebook_loss + &q.commitment_loss) * beta_u; // not `+=`: that adds in place, into `diffusion` too
        }
        if let Some(q) = &cond.language {
            total = &total + (&q.codebook_loss + &q.commitment_loss) * beta_l; // not `+=`: that adds in place, into `diffusion` too
        }
        Ok(LossTerms {
            diffusion: diffusion.double_value(&[]),
            unet_vq: out.quantised.as_ref().map(VqStats::of),
            language_vq: cond.language.as_ref().map(VqStats::of),
            total,
            diffusion_loss: diffusion,
        })
    }

    /// [B, H, 1] mask of committed (clean) steps for training-time prefix conditioning: for a fraction
    /// `diffusion.prefix_conditioning` of the chunks, the first d steps, d uniform in 1..=H/2.
    fn committed_prefix_mask(&self, b: i64, shard: Option<BatchShard>) -> Tensor {
        let (h, dev) = (self.config.horizon, self.device());
        let d = BatchShard::draw(shard, b, |n| Tensor::randint_low(1, (h / 2).max(1) + 1, [n, 1], (Kind::Int64, dev)));
        let on = BatchShard::draw(shard, b, |n| Tensor::rand([n, 1], (Kind::Float, dev))).lt(self.config.diffusion.prefix_conditioning);
        let d = d * on.to_kind(Kind::Int64);
        Tensor::arange(h, (Kind::Int64, dev)).unsqueeze(0).lt_tensor(&d).to_kind(Kind::Float).unsqueeze(-1)
    }

    /// Samples one chunk per batch element with the given sampler. With `seed`, the noise comes from a
    /// private generator, so the result is reproducible whatever else uses libtorch's global RNG.
    pub fn sample(
        &mut self,
        obs: &Observation,
        sampler: SamplerKind,
        inference_steps: usize,
        seed: Option<i64>,
    ) -> Result<Chunk, ShapeError> {
        self.sample_inpainted(obs, sampler, inference_steps, seed, None)
    }

    /// `sample`, with the known prefix of `inpainting` blended in after every denoising step
    /// (inpainting.rs): real-time chunking. The blend's noise has a generator of its own, so with all
    /// weights 0 the chunk equals `sample`'s for the same seed.
    pub fn sample_inpainted(
        &mut self,
        obs: &Observation,
        sampler: SamplerKind,
        inference_steps: usize,
        seed: Option<i64>,
        inpainting: Option<&Inpainting>,
    ) -> Result<Chunk, ShapeError> {
        self.check_observation(obs)?;
        let cond = tch::no_grad(|| self.conditioning.forward(obs, false));
        self.sample_given(cond, sampler, inference_steps, seed, inpainting)
    }

    /// `draws` chunks for one observation in one batch (for ensembling): the condition g is computed
    /// once and shared, so the extra cost is the U-Net's on a larger batch.
    pub fn sample_draws(
        &mut self,
        obs: &Observation,
        draws: i64,
        sampler: SamplerKind,
        inference_steps: usize,
        seed: Option<i64>,
    ) -> Result<Chunk, ShapeError> {
        self.check_observation(obs)?;
        if obs.batch_size() != 1 || draws < 1 {
            return Err(ShapeError {
                what: "observation for several draws".into(),
                got: vec![obs.batch_size(), draws],
                expected: "one observation and at least one draw".into(),
            });
        }
        let mut cond = tch::no_grad(|| self.conditioning.forward(obs, false));
        cond.g = cond.g.repeat([draws, 1]);
        if let Some(q) = cond.language.as_mut() {
            q.indices = q.indices.repeat([draws]);
        }
        self.sample_given(cond, sampler, inference_steps, seed, None)
    }

    fn sample_given(
        &mut self,
        cond: Condition,
        sampler: SamplerKind,
        inference_steps: usize,
        seed: Option<i64>,
        inpainting: Option<&Inpainting>,
    ) -> Result<Chunk, ShapeError> {
        let b = cond.g.size()[0];
        let shape = [b, self.config.horizon, self.config.action_dim];
        if let Some(p) = inpainting {
            let (a, w) = (p.actions.size(), p.weights.size());
            let batch_ok = |n: i64| n == 1 || n == shape[0];
            if a.len() != 3 || w.len() != 2 || a[1..] != shape[1..] || w[1] != shape[1] || !batch_ok(a[0]) || !batch_ok(w[0]) {
                let got = a.into_iter().chain(w).collect();
                return Err(ShapeError {
                    what: "inpainting prefix (actions then weights; batch 1 is shared)".into(),
                    got,
                    expected: format!("{shape:?} then {:?}", &shape[..2]),
                });
            }
        }
        if sampler == SamplerKind::Consistency {
            return self.sample_consistency(&cond, inference_steps, seed, inpainting);
        }
        let mut noise = NoiseSource::new(seed, self.device());
        let mut blend_noise = NoiseSource::new(seed.map(|s| s ^ 0x5eed_1a9e), self.device());
        tch::no_grad(|| {
            let steps = self.scheduler.timesteps(sampler, inference_steps);
            let known = inpainting.map(|p| self.action_normalizer.normalize(&p.actions.to_kind(Kind::Float)));
            // A policy trained with prefix conditioning reads its frozen steps clean at every step.
            let clean = inpainting
                .filter(|_| self.config.diffusion.prefix_conditioning > 0.0)
                .map(|p| p.weights.ge(0.999).to_kind(Kind::Float).unsqueeze(-1));
            // The serving kernels are CPU code; elsewhere the plain pass runs.
            let serving = self.fast_sampling && self.device() == tch::Device::Cpu;
            let film = serving.then(|| self.film_for_every_step(&steps, &cond.g, b));
            let mut x = noise.randn(&shape);
            let mut unet_codes = None;
            for (i, &t) in steps.iter().enumerate() {
                if let (Some(p), Some(k), 0) = (inpainting, &known, i) {
                    x = p.blend(&x, k, Some(t), &self.scheduler, &blend_noise.randn(&shape));
                }
                if let (Some(m), Some(k)) = (&clean, &known) {
                    x = k * m + &x * (m.ones_like() - m);
                }
                let out = match &film {
                    Some(f) => self.unet.denoise_serving(&x, &f[i]),
                    None => self.unet.forward_plain(&x, &Tensor::full([b], t as i64, (Kind::Int64, self.device())), &cond.g),
                };
                if i + 1 == steps.len() {
                    unet_codes = out.codes.as_ref().map(|codes| {
                        let idx = codes.view([b, -1]);
                        (0..b).map(|j| Vec::<i64>::try_from(&idx.get(j)).unwrap_or_default()).collect()
                    });
                }
                let next = steps.get(i + 1).copied();
                x = match sampler {
                    SamplerKind::Ddpm => {
                        let z = if t > 0 { noise.randn(&shape) } else { x.zeros_like() };
                        self.scheduler.ddpm_step(&out.eps, t, &x, &z)
                    }
                    SamplerKind::Ddim | SamplerKind::Consistency => self.scheduler.ddim_step(&out.eps, t, next, &x), // consistency returned above
                };
                if let (Some(p), Some(k)) = (inpainting, &known) {
                    let z = if next.is_some() { blend_noise.randn(&shape) } else { x.zeros_like() };
                    x = p.blend(&x, k, next, &self.scheduler, &z);
                }
            }
            let language_codes = cond.language.as_ref().map(|q| Vec::<i64>::try_from(&q.indices).unwrap_or_default());
            Ok(Chunk { actions: self.action_normalizer.unnormalize(&x), language_codes, unet_codes })
        })
    }

    /// A consistency student's `steps`-step sample (model/consistency.rs); a shape error when this
    /// policy is not a student or chains fewer steps.
    fn sample_consistency(
        &mut self,
        cond: &Condition,
        steps: usize,
        seed: Option<i64>,
        inpainting: Option<&Inpainting>,
    ) -> Result<Chunk, ShapeError> {
        let settings = self.consistency.as_ref().map(|c| c.sampling.clone()).ok_or_else(|| ShapeError {
            what: "the consistency sampler".into(),
            got: vec![],
            expected: "a consistency student (`playfusion distill`); this policy is a diffusion teacher: sample it with ddim or ddpm"
                .into(),
        })?;
        let chain =
            settings.chain(steps).map_err(|e| ShapeError { what: "consistency steps".into(), got: vec![steps as i64], expected: e })?;
        let (x, codes) = consistency::sample(self, cond, chain, &settings, seed, inpainting);
        let b = cond.g.size()[0];
        let unet_codes = codes.map(|c| {
            let idx = c.view([b, -1]);
            (0..b).map(|j| Vec::<i64>::try_from(&idx.get(j)).unwrap_or_default()).collect()
        });
        let language_codes = cond.language.as_ref().map(|q| Vec::<i64>::try_from(&q.indices).unwrap_or_default());
        Ok(Chunk { actions: self.action_normalizer.unnormalize(&x), language_codes, unet_codes })
    }

    /// Every U-Net block's FiLM for every denoising step, per step ([B, 2, c, 1] per block), computed at
    /// once: g is the same at every step, so this is one product per block per chunk instead of one per step.
    pub(crate) fn film_for_every_step(&self, steps: &[usize], g: &Tensor, b: i64) -> Vec<Vec<Tensor>> {
        let k: Vec<i64> = steps.iter().flat_map(|&t| std::iter::repeat_n(t as i64, b as usize)).collect();
        let k = Tensor::from_slice(&k).to_device(self.device());
        let every = self.unet.film_serving(&k, &g.repeat([steps.len() as i64, 1]));
        (0..steps.len() as i64).map(|i| every.iter().map(|f| f.narrow(0, i * b, b)).collect()).collect()
    }

    /// The two vector quantisers by name ("unet", "language"), where enabled.
    pub fn quantisers(&mut self) -> Vec<(&'static str, &mut VectorQuantiser)> {
        let mut out = Vec::new();
        if let Some(q) = self.unet.vq.as_mut() {
            out.push(("unet", q));
        }
        if let Some(q) = self.conditioning.language.vq.as_mut() {
            out.push(("language", q));
        }
        out
    }

    /// Number of trainable parameters.
    pub fn parameter_count(&self) -> i64 {
        self.vs.trainable_variables().iter().map(|t| t.numel() as i64).sum()
    }
}
