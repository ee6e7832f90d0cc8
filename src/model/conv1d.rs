//! A 1D convolution that, at inference, runs as one matrix product when the output is short.
//!
//! At serving time the U-Net sees one chunk: the deeper levels convolve 4-8 temporal positions with
//! 128-512 channels. libtorch's convolution kernel is slow for such a short output (measured at 1 thread:
//! 117 us for 256 -> 256 channels over 4 positions), while the same arithmetic as
//! [B * T_out, C_in * k] x [C_in * k, C_out], on the im2col of the input (a padded, unfolded view,
//! copied once), takes 24 us with the weight stored as a contiguous [C_in * k, C_out] matrix (32 us
//! reading the [C_out, C_in * k] weight transposed). That matrix is kept beside the weight and rebuilt
//! whenever the weight changes (its version counter moves with every in-place update: an optimiser
//! step, a checkpoint load, an EMA copy). Training batches are long in B * T and keep the convolution
//! kernel.

use std::sync::Mutex;
use tch::{nn, nn::Module, Tensor};

/// Above this many output rows (B * T_out) the convolution kernel is at least as fast as the product.
const GEMM_MAX_ROWS: i64 = 16;

pub struct Conv1d {
    inner: nn::Conv1D,
    kernel: i64,
    stride: i64,
    padding: i64,
    gemm_weight: Mutex<Option<GemmWeight>>,
}

/// The weight as [C_in * k, C_out], and which state of the weight it was made from.
struct GemmWeight {
    version: i64,
    data: usize,
    matrix: Tensor,
}

impl Conv1d {
    pub fn new(p: nn::Path, c_in: i64, c_out: i64, kernel: i64, stride: i64, padding: i64) -> Self {
        let inner = nn::conv1d(p, c_in, c_out, kernel, nn::ConvConfig { stride, padding, ..Default::default() });
        Self { inner, kernel, stride, padding, gemm_weight: Mutex::new(None) }
    }

    /// The weight as a contiguous [C_in * k, C_out] matrix, current with the weight.
    fn gemm_weight(&self) -> Tensor {
        let ws = &self.inner.ws;
        let (version, data) = (ws.internal_version(), ws.data_ptr() as usize);
        let mut cached = self.gemm_weight.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        match cached.as_ref() {
            Some(g) if g.version == version && g.data == data => g.matrix.shallow_clone(),
            _ => {
                let c_out = ws.size()[0];
                let matrix = tch::no_grad(|| ws.view([c_out, -1]).tr().contiguous());
                *cached = Some(GemmWeight { version, data, matrix: matrix.shallow_clone() });
                matrix
            }
        }
    }

    /// x [B, C_in, T] -> [B, C_out, T_out]. `fast` (no autograd needed) allows the matrix-product form;
    /// its result may be a non-contiguous view.
    pub fn forward(&self, x: &Tensor, fast: bool) -> Tensor {
        let (b, c_in, t) = x.size3().expect("Conv1d input is [B, C, T]");
        let t_out = (t + 2 * self.padding - self.kernel) / self.stride + 1;
        if !fast || b * t_out > GEMM_MAX_ROWS {
            return self.inner.forward(x);
        }
        let padded = if self.padding > 0 { x.constant_pad_nd([self.padding, self.padding]) } else { x.shallow_clone() };
        // [B, C_in, T_out, k] -> [B, T_out, C_in, k]: each row is one output position's receptive field,
        // in the (channel, tap) order of the weight's [C_out, C_in, k] layout.
        let cols = padded.unfold(2, self.kernel, self.stride).permute([0, 2, 1, 3]).reshape([b * t_out, c_in * self.kernel]);
        let weight = self.gemm_weight();
        let c_out = weight.size()[1];
        let out = match &self.inner.bs {
            Some(bias) => bias.addmm(&cols, &weight),
            None => cols.mm(&weight),
        };
        out.view([b, t_out, c_out]).permute([0, 2, 1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    #[test]
    fn the_matrix_product_form_equals_the_convolution() {
        let vs = nn::VarStore::new(Device::Cpu);
        for (i, &(c_in, c_out, k, stride, pad, t)) in
            [(8, 64, 5, 1, 2, 4), (256, 256, 5, 1, 2, 4), (64, 64, 3, 2, 1, 16), (512, 128, 1, 1, 0, 4), (128, 64, 5, 1, 2, 8)]
                .iter()
                .enumerate()
        {
            let conv = Conv1d::new(vs.root() / i, c_in, c_out, k, stride, pad);
            let x = Tensor::randn([1, c_in, t], (Kind::Float, Device::Cpu));
            let (plain, fast) = tch::no_grad(|| (conv.forward(&x, false), conv.forward(&x, true)));
            assert_eq!(plain.size(), fast.size(), "shape for {c_in}->{c_out} k{k} s{stride} T{t}");
            let err = (&plain - &fast).abs().max().double_value(&[]);
            assert!(err < 1e-4, "{c_in}->{c_out} k{k} s{stride} T{t}: max difference {err}");
        }
    }

    #[test]
    fn the_matrix_follows_an_in_place_update_of_the_weight() {
        let vs = nn::VarStore::new(Device::Cpu);
        let conv = Conv1d::new(vs.root(), 16, 16, 5, 1, 2);
        let x = Tensor::randn([1, 16, 4], (Kind::Float, Device::Cpu));
        let before = tch::no_grad(|| conv.forward(&x, true));
        tch::no_grad(|| {
            let _ = conv.inner.ws.shallow_clone().g_mul_scalar_(2.0);
        });
        let (plain, fast) = tch::no_grad(|| (conv.forward(&x, false), conv.forward(&x, true)));
        assert!((&plain - &fast).abs().max().double_value(&[]) < 1e-4, "stale matrix after the update");
        assert!((&fast - &before).abs().max().double_value(&[]) > 1e-3, "the update changed nothing");
    }
}
