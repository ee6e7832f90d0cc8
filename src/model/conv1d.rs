//! A 1D convolution in three forms: libtorch's, channel-first [B, C, T], the reference; time-major
//! [B, T, C] with autograd on the training kernels (training_kernels.rs); and, for sampling, the
//! time-major serving kernel (serving_kernels.rs), an im2col times the weight
//! kept as a [k * C_in, C_out] matrix in column panels beside it (derived_weight.rs). At batch 1 the deeper levels
//! convolve 4-8 positions over 128-512 channels, where libtorch's convolution kernel is slow (measured
//! at 1 thread: 117 us for 256 -> 256 channels over 4 positions, against 24 us as one product).

use super::derived_weight::DerivedWeight;
use super::serving_kernels;
use super::training_kernels;
use tch::{nn, nn::Module, Tensor};

pub struct Conv1d {
    inner: nn::Conv1D,
    kernel: i64,
    stride: i64,
    padding: i64,
    rows: DerivedWeight,
}

impl Conv1d {
    pub fn new(p: nn::Path, c_in: i64, c_out: i64, kernel: i64, stride: i64, padding: i64) -> Self {
        let inner = nn::conv1d(p, c_in, c_out, kernel, nn::ConvConfig { stride, padding, ..Default::default() });
        Self { inner, kernel, stride, padding, rows: DerivedWeight::default() }
    }

    /// x [B, C_in, T] -> [B, C_out, T_out].
    pub fn forward(&self, x: &Tensor) -> Tensor {
        self.inner.forward(x)
    }

    /// x [B, T, C_in] -> [B, T_out, C_out] with autograd (the training kernels).
    pub fn forward_training(&self, x: &Tensor) -> Tensor {
        training_kernels::conv1d(x, &self.inner.ws, self.inner.bs.as_ref(), self.stride, self.padding)
    }

    /// x [B, T, C_in] -> [B, T_out, C_out] (inference only: no autograd).
    pub fn forward_time_major(&self, x: &Tensor) -> Tensor {
        let weight = self.rows.get(&self.inner.ws, serving_kernels::conv_weight_rows);
        let c_out = self.inner.ws.size()[0];
        serving_kernels::conv1d(x, &weight, self.inner.bs.as_ref(), self.kernel, self.stride, self.padding, c_out)
    }
}

/// A ConvTranspose1d (kernel 4, stride 2, padding 1: the U-Net's up-sampling) in both forms.
pub struct ConvTranspose1d {
    inner: nn::ConvTranspose1D,
    rows: DerivedWeight,
}

impl ConvTranspose1d {
    const KERNEL: i64 = 4;
    const STRIDE: i64 = 2;
    const PADDING: i64 = 1;

    pub fn new(p: nn::Path, c_in: i64, c_out: i64) -> Self {
        let config = nn::ConvTransposeConfig { stride: Self::STRIDE, padding: Self::PADDING, ..Default::default() };
        Self { inner: nn::conv_transpose1d(p, c_in, c_out, Self::KERNEL, config), rows: DerivedWeight::default() }
    }

    /// x [B, C_in, T] -> [B, C_out, 2 T].
    pub fn forward(&self, x: &Tensor) -> Tensor {
        self.inner.forward(x)
    }

    /// x [B, T, C_in] -> [B, 2 T, C_out] with autograd (the training kernels).
    pub fn forward_training(&self, x: &Tensor) -> Tensor {
        training_kernels::conv_transpose1d(x, &self.inner.ws, self.inner.bs.as_ref(), Self::STRIDE, Self::PADDING)
    }

    /// x [B, T, C_in] -> [B, 2 T, C_out] (inference only).
    pub fn forward_time_major(&self, x: &Tensor) -> Tensor {
        let weight = self.rows.get(&self.inner.ws, serving_kernels::conv_transpose_weight_rows);
        let c_out = self.inner.ws.size()[1];
        serving_kernels::conv_transpose1d(x, &weight, self.inner.bs.as_ref(), Self::KERNEL, Self::STRIDE, Self::PADDING, c_out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    fn both_forms(conv: &Conv1d, x: &Tensor) -> (Tensor, Tensor) {
        tch::no_grad(|| (conv.forward(x), conv.forward_time_major(&x.transpose(1, 2)).transpose(1, 2)))
    }

    #[test]
    fn the_time_major_form_equals_the_convolution() {
        let vs = nn::VarStore::new(Device::Cpu);
        for (i, &(c_in, c_out, k, stride, pad, t)) in
            [(8, 64, 5, 1, 2, 4), (256, 256, 5, 1, 2, 4), (64, 64, 3, 2, 1, 16), (512, 128, 1, 1, 0, 4), (128, 64, 5, 1, 2, 8)]
                .iter()
                .enumerate()
        {
            let conv = Conv1d::new(vs.root() / i, c_in, c_out, k, stride, pad);
            if conv.inner.ws.numel() as i64 >= serving_kernels::HALF_PANELS_FROM_VALUES {
                // Served from half-precision panels (256 -> 256, k 5): both forms on the weight rounded
                // to half precision, so they compare at float32's rounding.
                tch::no_grad(|| conv.inner.ws.shallow_clone().copy_(&conv.inner.ws.to_kind(Kind::Half).to_kind(Kind::Float)));
            }
            let (plain, fast) = both_forms(&conv, &Tensor::randn([1, c_in, t], (Kind::Float, Device::Cpu)));
            assert_eq!(plain.size(), fast.size(), "shape for {c_in}->{c_out} k{k} s{stride} T{t}");
            let err = (&plain - &fast).abs().max().double_value(&[]);
            assert!(err < 1e-4, "{c_in}->{c_out} k{k} s{stride} T{t}: max difference {err}");
        }
        let up = ConvTranspose1d::new(vs.root() / "up", 32, 16);
        let x = Tensor::randn([2, 32, 4], (Kind::Float, Device::Cpu));
        let (plain, fast) = tch::no_grad(|| (up.forward(&x), up.forward_time_major(&x.transpose(1, 2)).transpose(1, 2)));
        assert!((&plain - &fast).abs().max().double_value(&[]) < 1e-4, "transposed convolution");
    }

    #[test]
    fn the_matrix_follows_an_in_place_update_of_the_weight() {
        let vs = nn::VarStore::new(Device::Cpu);
        let conv = Conv1d::new(vs.root(), 16, 16, 5, 1, 2);
        let x = Tensor::randn([1, 16, 4], (Kind::Float, Device::Cpu));
        let before = both_forms(&conv, &x).1;
        tch::no_grad(|| {
            let _ = conv.inner.ws.shallow_clone().g_mul_scalar_(2.0);
        });
        let (plain, fast) = both_forms(&conv, &x);
        assert!((&plain - &fast).abs().max().double_value(&[]) < 1e-4, "stale matrix after the update");
        assert!((&fast - &before).abs().max().double_value(&[]) > 1e-3, "the update changed nothing");
    }
}
