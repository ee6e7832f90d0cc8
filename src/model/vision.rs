//! Visual encoder phi_v (paper section 3.1): a ResNet trained from scratch (pre-training did not help,
//! section 4.4), one encoder per camera, applied to each of the T_o frames. BatchNorm is replaced by
//! GroupNorm as in diffusion_policy, so training and serving statistics are the same. Images enter as
//! [N, 3, H, W] floats in [0, 1] and are mapped to [-1, 1] here, once, for training and serving alike.
//! Three passes of one network: the plain pass (`forward`, libtorch's operators in NCHW, the reference);
//! training (`forward_training`), channels-last on libtorch's conv2d with each GroupNorm (+ residual) +
//! ReLU one fused autograd node (group_norm_relu.rs); and serving (`forward_prepacked`), channels-last
//! on prepacked weights (prepacked_conv2d.rs) with the fused norms' bare forward.

use crate::model::config::{VisionBackbone, VisionConfig};
use crate::model::group_norm_relu::Tail;
use crate::model::prepacked_conv2d::{channels_last, Conv2d};
use crate::model::training_kernels;
use tch::{nn, nn::Module, Device, Tensor};

fn conv(p: nn::Path, c_in: i64, c_out: i64, k: i64, stride: i64) -> Conv2d {
    Conv2d::new(p, c_in, c_out, k, stride, false)
}

/// How the encoder runs: libtorch's operators in NCHW (the reference), channels-last with the fused
/// norms as autograd nodes (training), or channels-last on prepacked weights with the fused norms'
/// bare forward (serving).
#[derive(Clone, Copy, PartialEq, Eq)]
enum Pass {
    Plain,
    Training,
    Prepacked,
}

impl Pass {
    /// A convolution and what follows it (its norm, a residual, ReLU).
    fn conv(self, conv: &Conv2d, x: &Tensor, tail: Tail) -> Tensor {
        match self {
            Pass::Plain => tail.reference(&conv.forward(x)),
            Pass::Training => tail.trainable(&conv.forward(x)),
            Pass::Prepacked => tail.serving(&conv.forward_prepacked(x)),
        }
    }
}

fn norm(p: nn::Path, groups: i64, c: i64) -> nn::GroupNorm {
    nn::group_norm(p, groups.min(c), c, Default::default())
}

/// ResNet basic block: two 3x3 convs with GroupNorm, projection shortcut when the shape changes.
struct BasicBlock {
    conv1: Conv2d,
    norm1: nn::GroupNorm,
    conv2: Conv2d,
    norm2: nn::GroupNorm,
    shortcut: Option<(Conv2d, nn::GroupNorm)>,
}

impl BasicBlock {
    fn new(p: nn::Path, c_in: i64, c_out: i64, stride: i64, groups: i64) -> Self {
        let shortcut = (stride != 1 || c_in != c_out)
            .then(|| (conv(&p / "shortcut" / "conv", c_in, c_out, 1, stride), norm(&p / "shortcut" / "norm", groups, c_out)));
        Self {
            conv1: conv(&p / "conv1", c_in, c_out, 3, stride),
            norm1: norm(&p / "norm1", groups, c_out),
            conv2: conv(&p / "conv2", c_out, c_out, 3, 1),
            norm2: norm(&p / "norm2", groups, c_out),
            shortcut,
        }
    }

    fn forward(&self, x: &Tensor, pass: Pass) -> Tensor {
        let h = pass.conv(&self.conv1, x, Tail { norm: &self.norm1, residual: None, relu: true });
        let s = match &self.shortcut {
            Some((c, n)) => pass.conv(c, x, Tail { norm: n, residual: None, relu: false }),
            None => x.shallow_clone(),
        };
        pass.conv(&self.conv2, &h, Tail { norm: &self.norm2, residual: Some(&s), relu: true })
    }
}

/// One camera's encoder: image -> feature vector of `feature_dim`.
pub struct VisionEncoder {
    stem: (Conv2d, nn::GroupNorm),
    stem_pool: bool,
    blocks: Vec<BasicBlock>,
    head: nn::Linear,
}

impl VisionEncoder {
    pub fn new(p: nn::Path, config: &VisionConfig) -> Self {
        let (c, g) = (config.base_channels, config.group_norm_groups);
        let (stem_k, stem_stride, stem_pool, stages): (i64, i64, bool, Vec<(i64, i64, usize)>) = match config.backbone {
            // ResNet-18: 7x7/2 stem, max-pool, four stages of two blocks at C, 2C, 4C, 8C.
            VisionBackbone::Resnet18 => (7, 2, true, vec![(c, 1, 2), (2 * c, 2, 2), (4 * c, 2, 2), (8 * c, 2, 2)]),
            // Small: 3x3/2 stem and three single-block stages: ~40x fewer FLOPs at 96x96.
            VisionBackbone::Small => (3, 2, false, vec![(c, 2, 1), (2 * c, 2, 1), (4 * c, 2, 1)]),
        };
        let stem = (conv(&p / "stem" / "conv", 3, c, stem_k, stem_stride), norm(&p / "stem" / "norm", g, c));
        let mut blocks = Vec::new();
        let mut c_in = c;
        for (s, &(c_out, stride, n)) in stages.iter().enumerate() {
            for b in 0..n {
                let stride = if b == 0 { stride } else { 1 };
                blocks.push(BasicBlock::new(&p / "stage" / s / b, c_in, c_out, stride, g));
                c_in = c_out;
            }
        }
        let head = nn::linear(&p / "head", c_in, config.feature_dim, Default::default());
        Self { stem, stem_pool, blocks, head }
    }

    /// Identifies the current weights: the sum of every parameter's version counter and address, which
    /// moves with any in-place update (optimiser step, checkpoint load) or replacement.
    pub fn weights_version(&self) -> i64 {
        let mut tensors: Vec<&Tensor> = vec![&self.stem.0.layer.ws, &self.head.ws];
        fn norm(n: &nn::GroupNorm) -> Vec<&Tensor> {
            n.ws.iter().chain(n.bs.iter()).collect()
        }
        tensors.extend(norm(&self.stem.1));
        tensors.extend(self.head.bs.iter());
        for b in &self.blocks {
            tensors.extend([&b.conv1.layer.ws, &b.conv2.layer.ws]);
            tensors.extend(norm(&b.norm1));
            tensors.extend(norm(&b.norm2));
            if let Some((c, n)) = &b.shortcut {
                tensors.push(&c.layer.ws);
                tensors.extend(norm(n));
            }
        }
        tensors.iter().map(|t| t.internal_version().wrapping_add(t.data_ptr() as i64)).fold(0i64, i64::wrapping_add)
    }

    /// Images [N, 3, H, W] in [0, 1] -> features [N, feature_dim], on libtorch's operators in NCHW:
    /// the reference the other passes are held to.
    pub fn forward(&self, images: &Tensor) -> Tensor {
        self.walk(images * 2.0 - 1.0, Pass::Plain)
    }

    /// `forward` for training: channels-last, with each GroupNorm (+ residual) + ReLU one autograd node
    /// (group_norm_relu.rs); libtorch's convolutions then skip their layout reorders. The plain pass
    /// off the CPU (the kernels are CPU code) and when the training kernels are switched off
    /// (`training_kernels::set_enabled`).
    pub fn forward_training(&self, images: &Tensor) -> Tensor {
        if images.device() != Device::Cpu || !training_kernels::enabled() {
            return self.forward(images);
        }
        self.walk(channels_last(&(images * 2.0 - 1.0)), Pass::Training)
    }

    /// `forward` for serving, without autograd: channels-last on prepacked weights, 1.6-1.7x faster
    /// for the ResNet-18 at 96x96 (docs/benchmarks.md "What the serving kernels bought").
    pub fn forward_prepacked(&self, images: &Tensor) -> Tensor {
        if images.device() != Device::Cpu {
            return self.forward(images); // oneDNN's and the panels' kernels are CPU code
        }
        self.walk(channels_last(&(images * 2.0 - 1.0)), Pass::Prepacked)
    }

    fn walk(&self, x: Tensor, pass: Pass) -> Tensor {
        let mut x = pass.conv(&self.stem.0, &x, Tail { norm: &self.stem.1, residual: None, relu: true });
        if self.stem_pool {
            x = x.max_pool2d([3, 3], [2, 2], [1, 1], [1, 1], false);
        }
        for block in &self.blocks {
            x = block.forward(&x, pass);
        }
        let pooled = x.adaptive_avg_pool2d([1, 1]).flatten(1, -1);
        self.head.forward(&pooled)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn the_training_pass_and_its_gradients_equal_the_plain_ones() {
        for backbone in [VisionBackbone::Resnet18, VisionBackbone::Small] {
            let vs = nn::VarStore::new(Device::Cpu);
            let config = VisionConfig { backbone, base_channels: 16, feature_dim: 32, group_norm_groups: 8 };
            let encoder = VisionEncoder::new(vs.root(), &config);
            let images = Tensor::rand([3, 3, 64, 64], (Kind::Float, Device::Cpu));
            let weights = Tensor::randn([3, 32], (Kind::Float, Device::Cpu));
            let mut passes = Vec::new();
            for training in [true, false] {
                vs.trainable_variables().iter_mut().for_each(|v| v.zero_grad());
                let features = if training { encoder.forward_training(&images) } else { encoder.forward(&images) };
                (&features * &weights).sum(Kind::Float).backward();
                let grads: Vec<Tensor> = vs.trainable_variables().iter().map(|v| v.grad().copy()).collect();
                passes.push((features.detach(), grads));
            }
            let rel = |a: &Tensor, b: &Tensor| (a - b).abs().max().double_value(&[]) / b.abs().max().double_value(&[]).max(1e-6);
            assert!(rel(&passes[0].0, &passes[1].0) < 1e-4, "{backbone:?}: features differ");
            // Each gradient's difference against its own scale, but no smaller a scale than 1 % of the
            // largest gradient's: a parameter whose gradient nearly cancels (a GroupNorm-ed layer's) can
            // have a scale near float32's rounding of the others (this test once failed so on float32 rounding).
            let largest = passes[1].1.iter().map(|g| g.abs().max().double_value(&[])).fold(0.0, f64::max);
            let rel_grad = |a: &Tensor, b: &Tensor| {
                (a - b).abs().max().double_value(&[]) / b.abs().max().double_value(&[]).max(1e-2 * largest).max(1e-6)
            };
            let worst = passes[0].1.iter().zip(&passes[1].1).map(|(a, b)| rel_grad(a, b)).fold(0.0, f64::max);
            assert!(worst < 1e-3, "{backbone:?}: a parameter's gradient differs by {worst:.2e} of its scale");
        }
    }

    #[test]
    fn the_prepacked_pass_equals_the_plain_one() {
        tch::manual_seed(5);
        for backbone in [VisionBackbone::Resnet18, VisionBackbone::Small] {
            let vs = nn::VarStore::new(Device::Cpu);
            let config = VisionConfig { backbone, base_channels: 16, feature_dim: 32, group_norm_groups: 8 };
            let encoder = VisionEncoder::new(vs.root(), &config);
            for n in [2, 1, 3] {
                let images = Tensor::rand([n, 3, 96, 96], (Kind::Float, Device::Cpu));
                let (plain, prepacked) = tch::no_grad(|| (encoder.forward(&images), encoder.forward_prepacked(&images)));
                assert_eq!(plain.size(), prepacked.size());
                let err = (&plain - &prepacked).abs().max().double_value(&[]);
                let scale = plain.abs().max().double_value(&[]);
                assert!(err < 1e-4 * scale.max(1.0), "{backbone:?}, {n} images: features differ by {err:.2e} (scale {scale:.2})");
            }
        }
    }
}
