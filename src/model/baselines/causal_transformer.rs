//! A GPT-style causal transformer (pre-LayerNorm blocks of masked multi-head self-attention and a GELU
//! MLP, as the minGPT that Behavior Transformers use): token t attends to tokens 0..=t only.

use tch::{nn, nn::Module, Kind, Tensor};

struct Block {
    ln1: nn::LayerNorm,
    qkv: nn::Linear,
    proj: nn::Linear,
    ln2: nn::LayerNorm,
    fc: nn::Linear,
    out: nn::Linear,
    heads: i64,
}

impl Block {
    fn new(p: nn::Path, width: i64, heads: i64) -> Self {
        Self {
            ln1: nn::layer_norm(&p / "ln1", vec![width], Default::default()),
            qkv: nn::linear(&p / "qkv", width, 3 * width, Default::default()),
            proj: nn::linear(&p / "proj", width, width, Default::default()),
            ln2: nn::layer_norm(&p / "ln2", vec![width], Default::default()),
            fc: nn::linear(&p / "fc", width, 4 * width, Default::default()),
            out: nn::linear(&p / "out", 4 * width, width, Default::default()),
            heads,
        }
    }

    /// x [B, T, width]; `mask` [T, T] is 0 where attention is allowed and -inf elsewhere.
    fn forward(&self, x: &Tensor, mask: &Tensor) -> Tensor {
        let (b, t, w) = x.size3().expect("tokens are [B, T, width]");
        let head = w / self.heads;
        let qkv = self.qkv.forward(&self.ln1.forward(x)).view([b, t, 3, self.heads, head]).permute([2, 0, 3, 1, 4]);
        let (q, k, v) = (qkv.get(0), qkv.get(1), qkv.get(2)); // [B, heads, T, head]
        let scores = q.matmul(&k.transpose(-2, -1)) / (head as f64).sqrt() + mask;
        let attended = scores.softmax(-1, Kind::Float).matmul(&v).transpose(1, 2).contiguous().view([b, t, w]);
        self.finish(x, &attended)
    }

    /// One new token x [B, 1, width] attending to itself and the tokens before it, whose keys and values
    /// `cache` holds ([B, heads, T, head] each; the new ones are appended): the same output as `forward`
    /// over the whole sequence gives at its last position.
    fn step(&self, x: &Tensor, cache: &mut Option<(Tensor, Tensor)>) -> Tensor {
        let (b, _, w) = x.size3().expect("a token is [B, 1, width]");
        let head = w / self.heads;
        let qkv = self.qkv.forward(&self.ln1.forward(x)).view([b, 1, 3, self.heads, head]).permute([2, 0, 3, 1, 4]);
        let (q, k, v) = (qkv.get(0), qkv.get(1), qkv.get(2));
        let (k, v) = match cache.take() {
            Some((pk, pv)) => (Tensor::cat(&[pk, k], 2), Tensor::cat(&[pv, v], 2)),
            None => (k, v),
        };
        let scores = q.matmul(&k.transpose(-2, -1)) / (head as f64).sqrt();
        let attended = scores.softmax(-1, Kind::Float).matmul(&v).transpose(1, 2).contiguous().view([b, 1, w]);
        *cache = Some((k, v));
        self.finish(x, &attended)
    }

    /// The residual projection and the MLP after attention.
    fn finish(&self, x: &Tensor, attended: &Tensor) -> Tensor {
        let x = x + self.proj.forward(attended);
        let hidden = self.ln2.forward(&x).apply(&self.fc).gelu("none");
        &x + self.out.forward(&hidden)
    }
}

/// The keys and values of the tokens an autoregressive draw has fed so far, one pair per block.
pub struct KvCache(Vec<Option<(Tensor, Tensor)>>);

pub struct CausalTransformer {
    blocks: Vec<Block>,
    ln_f: nn::LayerNorm,
}

impl CausalTransformer {
    pub fn new(p: nn::Path, width: i64, layers: i64, heads: i64) -> Self {
        let blocks = (0..layers).map(|i| Block::new(&p / "blocks" / i, width, heads)).collect();
        Self { blocks, ln_f: nn::layer_norm(&p / "ln_f", vec![width], Default::default()) }
    }

    /// tokens [B, T, width] to outputs [B, T, width]; output t depends on tokens 0..=t only.
    pub fn forward(&self, tokens: &Tensor) -> Tensor {
        let t = tokens.size()[1];
        let allowed = Tensor::ones([t, t], (Kind::Bool, tokens.device())).tril(0);
        let mask = Tensor::zeros([t, t], (Kind::Float, tokens.device())).masked_fill(&allowed.logical_not(), f64::NEG_INFINITY);
        let x = self.blocks.iter().fold(tokens.shallow_clone(), |x, b| b.forward(&x, &mask));
        self.ln_f.forward(&x)
    }

    pub fn empty_cache(&self) -> KvCache {
        KvCache(self.blocks.iter().map(|_| None).collect())
    }

    /// The output [B, 1, width] for one more token [B, 1, width] after those `cache` has seen: what
    /// `forward` over all of them gives at the last position, at the cost of one token (no recomputation).
    pub fn step(&self, token: &Tensor, cache: &mut KvCache) -> Tensor {
        let x = self.blocks.iter().zip(cache.0.iter_mut()).fold(token.shallow_clone(), |x, (b, c)| b.step(&x, c));
        self.ln_f.forward(&x)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outputs_do_not_depend_on_later_tokens() {
        tch::manual_seed(3);
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let net = CausalTransformer::new(vs.root(), 16, 2, 4);
        let x = Tensor::randn([2, 5, 16], (Kind::Float, tch::Device::Cpu));
        let changed = x.copy();
        let _ = changed.narrow(1, 3, 2).normal_(0.0, 1.0);
        let (a, b) = (net.forward(&x), net.forward(&changed));
        let early = (a.narrow(1, 0, 3) - b.narrow(1, 0, 3)).abs().max().double_value(&[]);
        let late = (a.narrow(1, 3, 2) - b.narrow(1, 3, 2)).abs().max().double_value(&[]);
        assert!(early < 1e-6, "tokens 0..3 unchanged by tokens 3..5: {early}");
        assert!(late > 1e-3, "tokens 3..5 do change: {late}");
    }

    #[test]
    fn cached_steps_equal_the_full_pass() {
        tch::manual_seed(4);
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let net = CausalTransformer::new(vs.root(), 16, 2, 4);
        let x = Tensor::randn([3, 6, 16], (Kind::Float, tch::Device::Cpu));
        let full = net.forward(&x);
        let mut cache = net.empty_cache();
        let stepped: Vec<Tensor> = (0..6).map(|t| net.step(&x.narrow(1, t, 1), &mut cache)).collect();
        let worst = (Tensor::cat(&stepped, 1) - full).abs().max().double_value(&[]);
        assert!(worst < 1e-5, "cached and full outputs differ by {worst}");
    }
}
