//! The vision encoder's serving convolutions (prepacked_conv2d.cpp): channels-last activations and
//! weights reordered once into oneDNN's blocked layout. libtorch's eager conv2d reorders every weight on
//! every call and computes in NCHW; this pass is 1.6-1.7x faster for the ResNet-18 at 96x96. Outputs of
//! few positions go instead through im2col and the weight's panels (serving_kernels.rs `conv2d`).
//! Both packed copies are [`DerivedWeight`]s, so they follow every optimiser step and checkpoint load.
//! Inference only: nothing here records autograd.

use super::derived_weight::DerivedWeight;
use super::serving_kernels;
use super::tensor_ffi::{ptr, Cv};
use super::winograd_conv2d;
use tch::{nn, Tensor};

extern "C" {
    fn pf_channels_last(x: *const Cv) -> *mut Cv;
    fn pf_conv2d_prepack(weight: *const Cv, stride: i64, padding: i64, input_size: *const i64) -> *mut Cv;
    fn pf_conv2d_prepacked(x: *const Cv, packed: *const Cv, bias: *const Cv, stride: i64, padding: i64) -> *mut Cv;
}

fn take(result: *mut Cv, what: &str) -> Tensor {
    super::tensor_ffi::take(result, what, "prepacked_conv2d.cpp")
}

/// `x` [N, C, H, W] in channels-last memory order (the same values; strides [HWC, 1, WC, C]).
pub fn channels_last(x: &Tensor) -> Tensor {
    // SAFETY: `x` is a live tch tensor for the duration of the call.
    take(unsafe { pf_channels_last(ptr(x)) }, "channels_last")
}

/// A bias-free or biased 2-D convolution with square stride and padding, as a tch layer (trained and
/// run by libtorch) plus its serving form.
pub struct Conv2d {
    pub layer: nn::Conv2D,
    stride: i64,
    padding: i64,
    packed: DerivedWeight,
    /// The weight as panels of its [k k C_in, C_out] matrix, for outputs of few positions.
    panels: DerivedWeight,
    /// The weight transformed for Winograd's F(2x2, 3x3) and F(4x4, 3x3), for 3 x 3, stride-1 outputs of
    /// many positions.
    winograd: [DerivedWeight; 2],
}

/// Outputs of at most this many positions (images x rows x columns) are computed as im2col times the
/// weight's panels (serving_kernels.rs `conv2d`); more, by oneDNN. With its weights hot in cache the two
/// are on par at these shapes, but in the whole network the ResNet-18's last stage (3 x 3 positions,
/// 9.4 MB a convolution) comes cold from memory, where the panels stream it faster: the encoder on two
/// frames took 11.0 against 12.2 ms at 2 threads, 17.5 against 19.5 ms at 1 (docs/benchmarks.md "The vision encoder
/// channels-last"). Up to 80, which takes in the stage before at two frames, was no faster.
pub const PANEL_POSITIONS_AT_MOST: i64 = 64;

impl Conv2d {
    pub fn new(p: nn::Path, c_in: i64, c_out: i64, k: i64, stride: i64, bias: bool) -> Self {
        let padding = k / 2;
        let cfg = nn::ConvConfig { stride, padding, bias, ..Default::default() };
        Self {
            layer: nn::conv2d(p, c_in, c_out, k, cfg),
            stride,
            padding,
            packed: DerivedWeight::default(),
            panels: DerivedWeight::default(),
            winograd: Default::default(),
        }
    }

    /// libtorch's conv2d (training, and the reference for `forward_prepacked`).
    pub fn forward(&self, x: &Tensor) -> Tensor {
        nn::Module::forward(&self.layer, x)
    }

    /// The same convolution on channels-last `x`, output channels-last, without autograd: by the
    /// weight's panels when the output has at most `PANEL_POSITIONS_AT_MOST` positions; else a 3 x 3,
    /// stride-1 one by Winograd (unless `winograd_conv2d::set_enabled(false)`), and any other by oneDNN.
    pub fn forward_prepacked(&self, x: &Tensor) -> Tensor {
        let (n, _, h, w) = x.size4().expect("conv2d input is [N, C, H, W]");
        let k = self.layer.ws.size()[2];
        let out_len = |len: i64| (len + 2 * self.padding - k) / self.stride + 1;
        if n * out_len(h) * out_len(w) <= PANEL_POSITIONS_AT_MOST {
            self.forward_panels(x)
        } else if k == 3 && self.stride == 1 && self.padding == 1 && winograd_conv2d::enabled() {
            self.forward_winograd(x)
        } else {
            self.forward_onednn(x)
        }
    }

    /// By Winograd's F(m x m, 3 x 3) (winograd_conv2d.rs), m = `winograd_conv2d::tile_for` the image
    /// size; the weight must be 3 x 3 and the stride 1.
    pub fn forward_winograd(&self, x: &Tensor) -> Tensor {
        let (_, _, h, w) = x.size4().expect("conv2d input is [N, C, H, W]");
        let m = winograd_conv2d::tile_for(h, w);
        let u = self.winograd[usize::from(m == 4)].get(&self.layer.ws, |w| winograd_conv2d::transformed_weight(w, m));
        winograd_conv2d::conv2d(x, &u, self.layer.bs.as_ref(), self.layer.ws.size()[0])
    }

    /// By im2col and the weight's panels (serving_kernels.rs `conv2d`).
    pub fn forward_panels(&self, x: &Tensor) -> Tensor {
        let weight = self.panels.get(&self.layer.ws, serving_kernels::conv2d_weight_rows);
        let (c_out, _, k, _) = self.layer.ws.size4().expect("a Conv2d weight is [C_out, C_in, k, k]");
        serving_kernels::conv2d(x, &weight, self.layer.bs.as_ref(), k, self.stride, self.padding, c_out)
    }

    /// By oneDNN on the weight reordered into its blocked layout. The weight is packed for the first
    /// input size seen; other sizes are correct, and oneDNN reorders for them if it must.
    pub fn forward_onednn(&self, x: &Tensor) -> Tensor {
        let size = x.size();
        let packed = self.packed.get(&self.layer.ws, |w| {
            // SAFETY: `w` is live and `size` holds the 4 input dimensions the kernel reads.
            take(unsafe { pf_conv2d_prepack(ptr(w), self.stride, self.padding, size.as_ptr()) }, "conv2d prepack")
        });
        let bias = super::tensor_ffi::opt(self.layer.bs.as_ref());
        // SAFETY: the pointers are live tch tensors (or null for no bias) for the duration of the call.
        take(unsafe { pf_conv2d_prepacked(ptr(x), ptr(&packed), bias, self.stride, self.padding) }, "conv2d")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    fn max_diff(a: &Tensor, b: &Tensor) -> f64 {
        assert_eq!(a.size(), b.size());
        (a - b).abs().max().double_value(&[])
    }

    #[test]
    fn both_serving_paths_equal_libtorchs_convolution() {
        tch::manual_seed(3);
        // The stem, strided, pointwise and biased cases, and the last stages' few positions (3 x 3, odd
        // sizes at stride 2), which `forward_prepacked` sends to the panels.
        for &(n, c_in, c_out, k, stride, hw, bias) in &[
            (2, 3, 64, 7, 2, 96, false),
            (1, 64, 128, 3, 2, 24, false),
            (3, 32, 32, 3, 1, 12, true),
            (2, 64, 128, 1, 2, 24, false),
            (1, 5, 7, 3, 1, 9, true),
            (2, 64, 64, 3, 1, 3, false),
            (1, 32, 48, 3, 2, 7, true),
            (2, 16, 24, 1, 2, 6, false),
        ] {
            let vs = nn::VarStore::new(Device::Cpu);
            let conv = Conv2d::new(vs.root(), c_in, c_out, k, stride, bias);
            let x = Tensor::rand([n, c_in, hw, hw], (Kind::Float, Device::Cpu));
            let plain = tch::no_grad(|| conv.forward(&x));
            let case = format!("N{n} {c_in}->{c_out} k{k} s{stride} {hw}x{hw}");
            for (path, ours) in [
                ("oneDNN", tch::no_grad(|| conv.forward_onednn(&channels_last(&x)))),
                ("panels", tch::no_grad(|| conv.forward_panels(&channels_last(&x)))),
                ("panels, NCHW input", tch::no_grad(|| conv.forward_panels(&x))),
                ("dispatched", tch::no_grad(|| conv.forward_prepacked(&channels_last(&x)))),
            ] {
                let err = max_diff(&plain, &ours);
                assert!(err < 1e-4, "{case}, {path}: max difference {err}");
                assert_eq!(ours.stride()[1], 1, "{case}, {path}: the output is channels-last");
            }
            // Another batch size than the one packed for still computes the same convolution.
            let x = Tensor::rand([n + 1, c_in, hw, hw], (Kind::Float, Device::Cpu));
            let err = max_diff(&tch::no_grad(|| conv.forward(&x)), &tch::no_grad(|| conv.forward_prepacked(&channels_last(&x))));
            assert!(err < 1e-4, "N{} after packing for N{n}: max difference {err}", n + 1);
        }
    }

    #[test]
    fn the_last_stages_weights_are_served_in_half_precision_to_its_rounding() {
        // The ResNet-18's last stage at 96 x 96 input: 512 -> 512 channels over 3 x 3 positions, a
        // weight of 2.4 M values, which the panels hold in half precision.
        tch::manual_seed(5);
        let vs = nn::VarStore::new(Device::Cpu);
        let conv = Conv2d::new(vs.root(), 512, 512, 3, 1, false);
        let x = channels_last(&Tensor::rand([1, 512, 3, 3], (Kind::Float, Device::Cpu)));
        let plain = tch::no_grad(|| conv.forward(&x));
        let ours = tch::no_grad(|| conv.forward_prepacked(&x));
        let (err, scale) = (max_diff(&plain, &ours), plain.abs().max().double_value(&[]));
        assert!(err < 2e-3 * scale, "max difference {err} of {scale}");
        assert!(err > 1e-6 * scale, "the product is float32's to {err}: its panels are not half precision");
    }

    #[test]
    fn every_packed_weight_follows_an_in_place_update() {
        let vs = nn::VarStore::new(Device::Cpu);
        let conv = Conv2d::new(vs.root(), 8, 16, 3, 1, false);
        let x = channels_last(&Tensor::rand([1, 8, 10, 10], (Kind::Float, Device::Cpu)));
        let x_wide = channels_last(&Tensor::rand([1, 8, 12, 12], (Kind::Float, Device::Cpu)));
        let run = || {
            tch::no_grad(|| [conv.forward_onednn(&x), conv.forward_panels(&x), conv.forward_winograd(&x), conv.forward_winograd(&x_wide)])
        };
        let before = run();
        tch::no_grad(|| {
            let _ = conv.layer.ws.shallow_clone().g_mul_scalar_(2.0);
        });
        let after = run();
        for (i, what) in ["oneDNN's packed weight", "the panels", "Winograd's F(2x2) weight", "Winograd's F(4x4) weight"].iter().enumerate()
        {
            assert!(max_diff(&(&before[i] * 2.0), &after[i]) < 1e-4, "{what} was not derived again after the update");
        }
    }

    #[test]
    fn a_double_input_is_refused_with_the_reason() {
        let vs = nn::VarStore::new(Device::Cpu);
        let conv = Conv2d::new(vs.root(), 3, 4, 3, 1, false);
        let x = Tensor::rand([1, 3, 8, 8], (Kind::Double, Device::Cpu));
        let err = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| tch::no_grad(|| conv.forward_prepacked(&x))))
            .expect_err("a double input must be refused");
        let message = err.downcast_ref::<String>().cloned().unwrap_or_default();
        assert!(message.contains("must be a dense float32 CPU tensor"), "{message}");
    }
}
