//! Conditional 1D U-Net epsilon_theta(g, a^k, k) (diffusion_policy's ConditionalUnet1D) with the
//! PlayFusion discrete bottleneck (paper section 3.3): the encoder psi_eps maps the noisy chunk to a
//! latent, a configured fraction of its channels at every temporal position goes through the U-Net
//! vector quantiser, and the decoder gamma_eps predicts the noise from the quantised latent.
//!
//! Blocks: Conv1d(k, pad k/2) -> GroupNorm -> Mish; residual blocks take FiLM (scale, bias) from the
//! global condition after their first conv; down-sampling Conv1d(3, stride 2), up-sampling
//! ConvTranspose1d(4, 2, 1). The condition is [diffusion-step embedding, g].
//!
//! Sampling runs the same network K times with the same g, so `film_serving` computes every block's FiLM
//! (scale, bias) for a whole batch of (diffusion step, g) pairs in one pass, and `denoise_serving` takes
//! one step's share: the same network in time-major layout [B, T, C] on the serving kernels
//! (serving_kernels.rs), one call per convolution and one per GroupNorm -> Mish -> FiLM or + residual,
//! and a bare code lookup at the bottleneck. Training (`forward`) runs time-major too, on the training
//! kernels (training_kernels.rs: the same operators with hand-written backward passes); `forward_plain`
//! is the network on libtorch's channel-first operators, the reference both are held to.

use super::conv1d::{Conv1d, ConvTranspose1d};
use super::derived_weight::DerivedWeight;
use super::serving_kernels;
use super::training_kernels;
use super::vq::{Quantised, VectorQuantiser};
use crate::model::config::ModelConfig;
use tch::{nn, nn::Module, Kind, Tensor};

/// GroupNorm's epsilon, in both the training blocks and the serving kernel.
const GROUP_NORM_EPS: f64 = 1e-5;

/// Which operators a pass of the U-Net runs on, and so how it lays out its activations.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Pass {
    /// libtorch's operators, channel-first [B, C, T]: the reference pass, and training off the CPU.
    Plain,
    /// The training kernels (training_kernels.rs), time-major [B, T, C], with autograd.
    Training,
    /// The serving kernels (serving_kernels.rs), time-major, inference only.
    Serving,
}

impl Pass {
    fn channel_dim(self) -> i64 {
        match self {
            Pass::Plain => 1,
            Pass::Training | Pass::Serving => 2,
        }
    }

    /// x between time-major and this pass's layout, either way (a transpose is its own inverse).
    fn between_time_major(self, x: Tensor) -> Tensor {
        match self {
            Pass::Plain => x.transpose(1, 2),
            Pass::Training | Pass::Serving => x,
        }
    }
}

struct Conv1dBlock {
    conv: Conv1d,
    norm: nn::GroupNorm,
}

impl Conv1dBlock {
    fn new(p: nn::Path, c_in: i64, c_out: i64, k: i64, groups: i64) -> Self {
        let conv = Conv1d::new(&p / "conv", c_in, c_out, k, 1, k / 2);
        let norm = nn::group_norm(&p / "norm", groups, c_out, nn::GroupNormConfig { eps: GROUP_NORM_EPS, ..Default::default() });
        Self { conv, norm }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        self.norm.forward(&self.conv.forward(x)).mish()
    }

    fn affine(&self) -> (&Tensor, &Tensor) {
        let (gamma, beta) = (self.norm.ws.as_ref(), self.norm.bs.as_ref());
        (gamma.expect("affine GroupNorm"), beta.expect("affine GroupNorm"))
    }

    /// `forward` in time-major layout on the training kernels: x [B, T, C_in] -> [B, T, C_out].
    fn forward_training(&self, x: &Tensor) -> Tensor {
        let (gamma, beta) = self.affine();
        training_kernels::group_norm_mish(&self.conv.forward_training(x), gamma, beta, self.norm.num_groups, GROUP_NORM_EPS)
    }

    /// x [B, T, C_in] -> [B, T, C_out], then FiLM [B, 2, C_out, 1] or + residual [B, T, C_out].
    fn forward_time_major(&self, x: &Tensor, film: Option<&Tensor>, residual: Option<&Tensor>) -> Tensor {
        let (gamma, beta) = self.affine();
        let h = self.conv.forward_time_major(x);
        serving_kernels::group_norm_mish(&h, gamma, beta, self.norm.num_groups, GROUP_NORM_EPS, film, residual)
    }
}

/// Residual block with FiLM conditioning from the global condition.
struct ResidualBlock {
    block1: Conv1dBlock,
    block2: Conv1dBlock,
    film: nn::Linear,
    /// `film`'s weight as the [cond_dim, 2 c_out] matrix in panels, for sampling (`film_serving`).
    film_panels: DerivedWeight,
    residual: Option<Conv1d>,
    c_out: i64,
}

impl ResidualBlock {
    fn new(p: nn::Path, c_in: i64, c_out: i64, cond_dim: i64, k: i64, groups: i64) -> Self {
        let residual = (c_in != c_out).then(|| Conv1d::new(&p / "residual", c_in, c_out, 1, 1, 0));
        Self {
            block1: Conv1dBlock::new(&p / "conv1", c_in, c_out, k, groups),
            block2: Conv1dBlock::new(&p / "conv2", c_out, c_out, k, groups),
            film: nn::linear(&p / "film", cond_dim, 2 * c_out, Default::default()),
            film_panels: DerivedWeight::default(),
            residual,
            c_out,
        }
    }

    /// FiLM [N, 2, c_out, 1] (scale, bias) from mish(condition) [N, cond_dim].
    fn film(&self, cond_mish: &Tensor) -> Tensor {
        self.film.forward(cond_mish).view([-1, 2, self.c_out, 1])
    }

    /// `film` without autograd, as one product on the weight's panels: the N rows are positions of a
    /// pointwise convolution in time-major layout (serving_kernels.rs `conv1d`).
    fn film_serving(&self, cond_mish: &Tensor) -> Tensor {
        let w = self.film_panels.get(&self.film.ws, |w| serving_kernels::conv_weight_rows(&w.unsqueeze(-1)));
        let film = serving_kernels::conv1d(&cond_mish.unsqueeze(0), &w, self.film.bs.as_ref(), 1, 1, 0, 2 * self.c_out);
        film.view([-1, 2, self.c_out, 1])
    }

    fn forward(&self, x: &Tensor, film: &Tensor, pass: Pass) -> Tensor {
        match pass {
            Pass::Plain => self.forward_channel_first(x, film),
            Pass::Training => self.forward_training(x, film),
            Pass::Serving => self.forward_time_major(x, film),
        }
    }

    fn forward_channel_first(&self, x: &Tensor, film: &Tensor) -> Tensor {
        let h = self.block1.forward(x);
        let h = film.select(1, 1).addcmul(&h, &film.select(1, 0));
        let h = self.block2.forward(&h);
        match &self.residual {
            Some(conv) => h + conv.forward(x),
            None => h + x,
        }
    }

    /// Time-major with autograd; FiLM [B, 2, C, 1] applies as [B, 1, C] over every position.
    fn forward_training(&self, x: &Tensor, film: &Tensor) -> Tensor {
        let h = self.block1.forward_training(x);
        let (scale, shift) = (film.select(1, 0).transpose(1, 2), film.select(1, 1).transpose(1, 2));
        let h = self.block2.forward_training(&shift.addcmul(&h, &scale));
        match &self.residual {
            Some(conv) => h + conv.forward_training(x),
            None => h + x,
        }
    }

    fn forward_time_major(&self, x: &Tensor, film: &Tensor) -> Tensor {
        let h = self.block1.forward_time_major(x, Some(film), None);
        let residual = self.residual.as_ref().map(|conv| conv.forward_time_major(x));
        self.block2.forward_time_major(&h, None, Some(residual.as_ref().unwrap_or(x)))
    }
}

enum Resample {
    Down(Conv1d),
    Up(ConvTranspose1d),
}

impl Resample {
    fn forward(&self, x: &Tensor, pass: Pass) -> Tensor {
        match (self, pass) {
            (Resample::Down(conv), Pass::Plain) => conv.forward(x),
            (Resample::Down(conv), Pass::Training) => conv.forward_training(x),
            (Resample::Down(conv), Pass::Serving) => conv.forward_time_major(x),
            (Resample::Up(conv), Pass::Plain) => conv.forward(x),
            (Resample::Up(conv), Pass::Training) => conv.forward_training(x),
            (Resample::Up(conv), Pass::Serving) => conv.forward_time_major(x),
        }
    }
}

struct Level {
    res1: ResidualBlock,
    res2: ResidualBlock,
    resample: Option<Resample>,
}

/// Sinusoidal embedding of the diffusion step k, then Linear(d, 4d) -> Mish -> Linear(4d, d).
struct TimestepEncoder {
    dim: i64,
    fc1: nn::Linear,
    fc2: nn::Linear,
}

impl TimestepEncoder {
    fn new(p: nn::Path, dim: i64) -> Self {
        Self {
            dim,
            fc1: nn::linear(&p / "fc1", dim, 4 * dim, Default::default()),
            fc2: nn::linear(&p / "fc2", 4 * dim, dim, Default::default()),
        }
    }

    fn forward(&self, k: &Tensor) -> Tensor {
        let half = self.dim / 2;
        let scale = (10000f64).ln() / (half - 1) as f64;
        let freqs = (Tensor::arange(half, (Kind::Float, k.device())) * -scale).exp();
        let arg = k.to_kind(Kind::Float).unsqueeze(1) * freqs.unsqueeze(0);
        let emb = Tensor::cat(&[arg.sin(), arg.cos()], 1);
        self.fc2.forward(&self.fc1.forward(&emb).mish())
    }
}

/// The noise predictor's output together with the bottleneck's quantisation.
pub struct UnetOutput {
    pub eps: Tensor,
    /// The bottleneck's code indices [B * T'] (None when the U-Net VQ is disabled, an ablation).
    pub codes: Option<Tensor>,
    /// The latent the codes were chosen for, [B * T', quantised channels] (None without the VQ).
    pub latent: Option<Tensor>,
    /// Losses and statistics of the quantisation (None without the VQ, and in a serving pass).
    pub quantised: Option<Quantised>,
}

pub struct ConditionalUnet1d {
    timestep: TimestepEncoder,
    down: Vec<Level>,
    mid: Vec<ResidualBlock>,
    up: Vec<Level>,
    final_block: Conv1dBlock,
    final_conv: Conv1d,
    /// U-Net codebook e_u over the first `quantised_channels` bottleneck channels.
    pub vq: Option<VectorQuantiser>,
    quantised_channels: i64,
}

impl ConditionalUnet1d {
    /// `global_cond_dim` is the size of g (language goal, visual features, joint state).
    pub fn new(p: nn::Path, config: &ModelConfig, global_cond_dim: i64) -> Self {
        let u = &config.unet;
        let (k, groups) = (u.kernel_size, u.group_norm_groups);
        let cond_dim = u.timestep_embed_dim + global_cond_dim;
        let mut dims = vec![config.action_dim];
        dims.extend_from_slice(&u.down_dims);
        let pairs: Vec<(i64, i64)> = dims.windows(2).map(|w| (w[0], w[1])).collect();
        let levels = pairs.len();
        let down = pairs
            .iter()
            .enumerate()
            .map(|(i, &(c_in, c_out))| {
                let lp = &p / "down" / i;
                let resample = (i + 1 < levels).then(|| Resample::Down(Conv1d::new(&lp / "downsample", c_out, c_out, 3, 2, 1)));
                Level {
                    res1: ResidualBlock::new(&lp / "res" / 0, c_in, c_out, cond_dim, k, groups),
                    res2: ResidualBlock::new(&lp / "res" / 1, c_out, c_out, cond_dim, k, groups),
                    resample,
                }
            })
            .collect();
        let mid_dim = *u.down_dims.last().expect("validated: at least one level");
        let mid = (0..2).map(|i| ResidualBlock::new(&p / "mid" / i, mid_dim, mid_dim, cond_dim, k, groups)).collect();
        let up = pairs[1..]
            .iter()
            .rev()
            .enumerate()
            .map(|(i, &(c_in, c_out))| {
                let lp = &p / "up" / i;
                let conv = ConvTranspose1d::new(&lp / "upsample", c_in, c_in);
                Level {
                    res1: ResidualBlock::new(&lp / "res" / 0, 2 * c_out, c_in, cond_dim, k, groups),
                    res2: ResidualBlock::new(&lp / "res" / 1, c_in, c_in, cond_dim, k, groups),
                    resample: Some(Resample::Up(conv)),
                }
            })
            .collect();
        let start = u.down_dims[0];
        let quantised_channels = config.unet_quantised_channels();
        let vq = u.vq.enabled.then(|| VectorQuantiser::new(&p / "vq", &u.vq, quantised_channels));
        Self {
            timestep: TimestepEncoder::new(&p / "timestep", u.timestep_embed_dim),
            down,
            mid,
            up,
            final_block: Conv1dBlock::new(&p / "final" / "block", start, start, k, groups),
            final_conv: Conv1d::new(&p / "final" / "conv", start, config.action_dim, 1, 1, 0),
            vq,
            quantised_channels,
        }
    }

    /// Predicts the noise in `sample` \[B, H, action_dim\] at diffusion steps `k` \[B\] given g \[B, G\], with
    /// the quantiser's losses: the training pass, on the training kernels on the CPU and on libtorch's
    /// operators elsewhere.
    pub fn forward(&mut self, sample: &Tensor, k: &Tensor, global_cond: &Tensor, train: bool) -> UnetOutput {
        let on_kernels = sample.device() == tch::Device::Cpu && training_kernels::enabled();
        let pass = if on_kernels { Pass::Training } else { Pass::Plain };
        let film = self.film(k, global_cond);
        self.walk(sample, &film, pass, train)
    }

    /// `forward` on libtorch's channel-first operators: the plain sampling pass, the reference the
    /// training and serving kernels are held to.
    pub fn forward_plain(&mut self, sample: &Tensor, k: &Tensor, global_cond: &Tensor) -> UnetOutput {
        let film = self.film(k, global_cond);
        self.walk(sample, &film, Pass::Plain, false)
    }

    /// Every residual block's FiLM [N, 2, c, 1], in the order `walk` visits them, for N pairs of
    /// diffusion step `k` \[N\] and g \[N, G\].
    pub fn film(&self, k: &Tensor, global_cond: &Tensor) -> Vec<Tensor> {
        let cond = self.film_input(k, global_cond);
        self.blocks().map(|block| block.film(&cond)).collect()
    }

    /// What every block's FiLM is computed from: mish([diffusion-step embedding of `k`, g]).
    fn film_input(&self, k: &Tensor, global_cond: &Tensor) -> Tensor {
        Tensor::cat(&[self.timestep.forward(k), global_cond.shallow_clone()], 1).mish()
    }

    /// `film` for sampling on the CPU (no autograd): each block's product on its weight's panels, where
    /// nn::Linear's sgemm repacked each weight on every call (about 3 % of a LeRobot-sized chunk at 1
    /// thread in perf).
    pub fn film_serving(&self, k: &Tensor, global_cond: &Tensor) -> Vec<Tensor> {
        let cond = self.film_input(k, global_cond);
        self.blocks().map(|block| block.film_serving(&cond)).collect()
    }

    fn blocks(&self) -> impl Iterator<Item = &ResidualBlock> {
        fn pairs(levels: &[Level]) -> impl Iterator<Item = &ResidualBlock> {
            levels.iter().flat_map(|l| [&l.res1, &l.res2])
        }
        pairs(&self.down).chain(self.mid.iter()).chain(pairs(&self.up))
    }

    /// Predicts the noise in `sample` [B, H, action_dim] given each block's FiLM [B, 2, c, 1] (`film`),
    /// for sampling (no autograd, no quantisation losses), in time-major layout [B, T, C] throughout, on
    /// the serving kernels.
    pub fn denoise_serving(&mut self, sample: &Tensor, film: &[Tensor]) -> UnetOutput {
        self.walk(sample, film, Pass::Serving, false)
    }

    /// The U-Net once, down, bottleneck, up, on `pass`'s operators.
    fn walk(&mut self, sample: &Tensor, film: &[Tensor], pass: Pass, train: bool) -> UnetOutput {
        let mut film = film.iter();
        let mut next = || film.next().expect("one FiLM per residual block");
        // The sample [B, H, A] is time-major; the bottleneck works time-major in every pass.
        let mut x = pass.between_time_major(sample.shallow_clone());
        let mut skips = Vec::with_capacity(self.down.len());
        for level in &self.down {
            x = level.res1.forward(&x, next(), pass);
            x = level.res2.forward(&x, next(), pass);
            skips.push(x.shallow_clone());
            if let Some(down) = &level.resample {
                x = down.forward(&x, pass);
            }
        }
        for block in &self.mid {
            x = block.forward(&x, next(), pass);
        }
        // The plain and training passes return the quantiser's losses and statistics; serving only codes.
        let (x, latent, codes, quantised) = self.bottleneck(pass.between_time_major(x), pass != Pass::Serving, train);
        let mut x = pass.between_time_major(x);
        for level in &self.up {
            let skip = skips.pop().expect("one skip per down level");
            x = Tensor::cat(&[x, skip], pass.channel_dim());
            x = level.res1.forward(&x, next(), pass);
            x = level.res2.forward(&x, next(), pass);
            if let Some(up) = &level.resample {
                x = up.forward(&x, pass);
            }
        }
        let eps = pass.between_time_major(self.final_conv_forward(&x, pass));
        UnetOutput { eps, codes, latent, quantised }
    }

    fn final_conv_forward(&self, x: &Tensor, pass: Pass) -> Tensor {
        match pass {
            Pass::Plain => self.final_conv.forward(&self.final_block.forward(x)),
            Pass::Training => self.final_conv.forward_training(&self.final_block.forward_training(x)),
            Pass::Serving => self.final_conv.forward_time_major(&self.final_block.forward_time_major(x, None, None)),
        }
    }

    /// The discrete bottleneck on the time-major latent x [B, T, C]: each position's first
    /// `quantised_channels` channels -> nearest code. With `losses`, the training quantiser (losses and
    /// statistics, codebook updates when `train`); without, a bare code lookup.
    /// Returns the latent with its quantised channels replaced, the quantised channels as they came, the
    /// codes, and the quantisation.
    fn bottleneck(&mut self, x: Tensor, losses: bool, train: bool) -> (Tensor, Option<Tensor>, Option<Tensor>, Option<Quantised>) {
        let Some(vq) = self.vq.as_mut() else { return (x, None, None, None) };
        let (b, t, c) = x.size3().expect("bottleneck latent is [B, T, C]");
        let q = self.quantised_channels;
        let z = x.narrow(2, 0, q).reshape([b * t, q]);
        let (z_q, codes, quantised) = if losses {
            let quantised = vq.forward(&z, train);
            (quantised.z_q.shallow_clone(), quantised.indices.shallow_clone(), Some(quantised))
        } else {
            let (z_q, codes) = vq.lookup(&z);
            (z_q, codes, None)
        };
        let head = z_q.view([b, t, q]);
        let x = if q == c { head } else { Tensor::cat(&[head, x.narrow(2, q, c - q)], 2) };
        (x, Some(z), Some(codes), quantised)
    }
}
