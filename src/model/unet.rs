//! Conditional 1D U-Net epsilon_theta(g, a^k, k) (diffusion_policy's ConditionalUnet1D) with the
//! PlayFusion discrete bottleneck (paper section 3.3): the encoder psi_eps maps the noisy chunk to a
//! latent, a configured fraction of its channels at every temporal position goes through the U-Net
//! vector quantiser, and the decoder gamma_eps predicts the noise from the quantised latent.
//!
//! Blocks: Conv1d(k, pad k/2) -> GroupNorm -> Mish; residual blocks take FiLM (scale, bias) from the
//! global condition after their first conv; down-sampling Conv1d(3, stride 2), up-sampling
//! ConvTranspose1d(4, 2, 1). The condition is [diffusion-step embedding, g].

use super::vq::{Quantised, VectorQuantiser};
use crate::config::ModelConfig;
use tch::{nn, nn::Module, Kind, Tensor};

struct Conv1dBlock {
    conv: nn::Conv1D,
    norm: nn::GroupNorm,
}

impl Conv1dBlock {
    fn new(p: nn::Path, c_in: i64, c_out: i64, k: i64, groups: i64) -> Self {
        let conv = nn::conv1d(&p / "conv", c_in, c_out, k, nn::ConvConfig { padding: k / 2, ..Default::default() });
        let norm = nn::group_norm(&p / "norm", groups, c_out, Default::default());
        Self { conv, norm }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        self.norm.forward(&self.conv.forward(x)).mish()
    }
}

/// Residual block with FiLM conditioning from the global condition.
struct ResidualBlock {
    block1: Conv1dBlock,
    block2: Conv1dBlock,
    film: nn::Linear,
    residual: Option<nn::Conv1D>,
    c_out: i64,
}

impl ResidualBlock {
    fn new(p: nn::Path, c_in: i64, c_out: i64, cond_dim: i64, k: i64, groups: i64) -> Self {
        let residual = (c_in != c_out).then(|| nn::conv1d(&p / "residual", c_in, c_out, 1, Default::default()));
        Self {
            block1: Conv1dBlock::new(&p / "conv1", c_in, c_out, k, groups),
            block2: Conv1dBlock::new(&p / "conv2", c_out, c_out, k, groups),
            film: nn::linear(&p / "film", cond_dim, 2 * c_out, Default::default()),
            residual,
            c_out,
        }
    }

    fn forward(&self, x: &Tensor, cond: &Tensor) -> Tensor {
        let h = self.block1.forward(x);
        let film = self.film.forward(&cond.mish()).view([-1, 2, self.c_out, 1]);
        let h = &h * film.select(1, 0) + film.select(1, 1);
        let h = self.block2.forward(&h);
        match &self.residual {
            Some(conv) => h + conv.forward(x),
            None => h + x,
        }
    }
}

struct Level {
    res1: ResidualBlock,
    res2: ResidualBlock,
    resample: Option<Box<dyn Module>>,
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
    /// None when the U-Net VQ is disabled (ablation).
    pub quantised: Option<Quantised>,
}

pub struct ConditionalUnet1d {
    timestep: TimestepEncoder,
    down: Vec<Level>,
    mid: Vec<ResidualBlock>,
    up: Vec<Level>,
    final_block: Conv1dBlock,
    final_conv: nn::Conv1D,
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
                let resample: Option<Box<dyn Module>> = (i + 1 < levels).then(|| {
                    let conv = nn::conv1d(&lp / "downsample", c_out, c_out, 3, nn::ConvConfig { stride: 2, padding: 1, ..Default::default() });
                    Box::new(conv) as Box<dyn Module>
                });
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
                let conv = nn::conv_transpose1d(&lp / "upsample", c_in, c_in, 4, nn::ConvTransposeConfig { stride: 2, padding: 1, ..Default::default() });
                Level {
                    res1: ResidualBlock::new(&lp / "res" / 0, 2 * c_out, c_in, cond_dim, k, groups),
                    res2: ResidualBlock::new(&lp / "res" / 1, c_in, c_in, cond_dim, k, groups),
                    resample: Some(Box::new(conv)),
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
            final_conv: nn::conv1d(&p / "final" / "conv", start, config.action_dim, 1, Default::default()),
            vq,
            quantised_channels,
        }
    }

    /// Predicts the noise in `sample` [B, H, action_dim] at diffusion steps `k` [B] given g [B, G].
    pub fn forward(&mut self, sample: &Tensor, k: &Tensor, global_cond: &Tensor, train: bool) -> UnetOutput {
        let cond = Tensor::cat(&[self.timestep.forward(k), global_cond.shallow_clone()], 1);
        let mut x = sample.transpose(1, 2);
        let mut skips = Vec::with_capacity(self.down.len());
        for level in &self.down {
            x = level.res2.forward(&level.res1.forward(&x, &cond), &cond);
            skips.push(x.shallow_clone());
            if let Some(down) = &level.resample {
                x = down.forward(&x);
            }
        }
        for block in &self.mid {
            x = block.forward(&x, &cond);
        }
        let (x, quantised) = self.bottleneck(x, train);
        let mut x = x;
        for level in &self.up {
            let skip = skips.pop().expect("one skip per down level");
            x = Tensor::cat(&[x, skip], 1);
            x = level.res2.forward(&level.res1.forward(&x, &cond), &cond);
            if let Some(up) = &level.resample {
                x = up.forward(&x);
            }
        }
        let eps = self.final_conv.forward(&self.final_block.forward(&x)).transpose(1, 2);
        UnetOutput { eps, quantised }
    }

    /// The discrete bottleneck: each temporal position's first `quantised_channels` channels -> nearest code.
    fn bottleneck(&mut self, x: Tensor, train: bool) -> (Tensor, Option<Quantised>) {
        let Some(vq) = self.vq.as_mut() else { return (x, None) };
        let (b, c, t) = x.size3().expect("bottleneck latent is [B, C, T]");
        let q = self.quantised_channels;
        let head = x.narrow(1, 0, q);
        let z = head.permute([0, 2, 1]).reshape([b * t, q]);
        let quantised = vq.forward(&z, train);
        let head_q = quantised.z_q.view([b, t, q]).permute([0, 2, 1]);
        let x = if q == c { head_q } else { Tensor::cat(&[head_q, x.narrow(1, q, c - q)], 1) };
        (x, Some(quantised))
    }
}
