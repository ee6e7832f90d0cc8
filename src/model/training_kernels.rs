//! The U-Net's training operators in time-major layout [B, T, C] (training_kernels.cpp): a convolution,
//! a transposed convolution and Mish(GroupNorm(x)), each one autograd node with a hand-written backward.
//! The convolutions are im2col and matrix products, where libtorch's conv1d (oneDNN) pays reorders and a
//! direct kernel: at batch 32 over the cpu preset's shapes its forward and backward took 2.7x the time of
//! the products they amount to. Weights keep libtorch's layouts, so parameters and checkpoints are the
//! same as the channel-first pass's.

use super::tensor_ffi::{opt, ptr, Cv};
use std::sync::atomic::{AtomicBool, Ordering};
use tch::Tensor;

static ENABLED: AtomicBool = AtomicBool::new(true);

/// Whether the U-Net trains on these kernels (on the CPU) rather than on libtorch's channel-first
/// operators, and the vision encoder channels-last with its fused norms (vision.rs `forward_training`)
/// rather than in NCHW on libtorch's: true unless `set_enabled(false)`.
pub fn enabled() -> bool {
    ENABLED.load(Ordering::Relaxed)
}

/// Switches training between these kernels and libtorch's operators, process-wide: `playfusion bench`
/// times updates both ways alternately. The parameters are the same either way.
pub fn set_enabled(on: bool) {
    ENABLED.store(on, Ordering::Relaxed);
}

extern "C" {
    fn pf_conv1d_time_major_trainable(x: *const Cv, w: *const Cv, b: *const Cv, kernel: i64, stride: i64, padding: i64) -> *mut Cv;
    fn pf_conv_transpose1d_time_major_trainable(
        x: *const Cv,
        w: *const Cv,
        b: *const Cv,
        kernel: i64,
        stride: i64,
        padding: i64,
    ) -> *mut Cv;
    fn pf_group_norm_mish_time_major_trainable(x: *const Cv, gamma: *const Cv, beta: *const Cv, groups: i64, eps: f64) -> *mut Cv;
}

fn take(result: *mut Cv, what: &str) -> Tensor {
    super::tensor_ffi::take(result, what, "training_kernels.cpp")
}

/// Convolution of x [B, T, C_in] -> [B, T_out, C_out] with a Conv1d `weight` [C_out, C_in, k] and `bias`
/// \[C_out\], differentiable in all three.
pub fn conv1d(x: &Tensor, weight: &Tensor, bias: Option<&Tensor>, stride: i64, padding: i64) -> Tensor {
    let kernel = weight.size()[2];
    // SAFETY: the pointers are live tch tensors for the duration of the call; the result is a new tensor.
    take(unsafe { pf_conv1d_time_major_trainable(ptr(x), ptr(weight), opt(bias), kernel, stride, padding) }, "conv1d")
}

/// Transposed convolution of x [B, T, C_in] -> [B, (T - 1) stride - 2 padding + k, C_out] with a
/// ConvTranspose1d `weight` \[C_in, C_out, k\] and `bias` \[C_out\], differentiable in all three.
pub fn conv_transpose1d(x: &Tensor, weight: &Tensor, bias: Option<&Tensor>, stride: i64, padding: i64) -> Tensor {
    let kernel = weight.size()[2];
    // SAFETY: as in `conv1d`.
    take(unsafe { pf_conv_transpose1d_time_major_trainable(ptr(x), ptr(weight), opt(bias), kernel, stride, padding) }, "conv_transpose1d")
}

/// Mish(GroupNorm(x)) for x \[B, T, C\] with `groups` groups and affine `gamma`, `beta` \[C\], differentiable
/// in all three.
pub fn group_norm_mish(x: &Tensor, gamma: &Tensor, beta: &Tensor, groups: i64, eps: f64) -> Tensor {
    // SAFETY: as in `conv1d`.
    take(unsafe { pf_group_norm_mish_time_major_trainable(ptr(x), ptr(gamma), ptr(beta), groups, eps) }, "group_norm_mish")
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    fn param(shape: &[i64]) -> Tensor {
        Tensor::randn(shape, (Kind::Float, Device::Cpu)).set_requires_grad(true)
    }

    fn tm(t: &Tensor) -> Tensor {
        t.transpose(1, 2)
    }

    /// Largest difference relative to the reference's scale.
    fn rel(a: &Tensor, b: &Tensor) -> f64 {
        assert_eq!(a.size(), b.size());
        let scale = b.abs().max().double_value(&[]).max(1e-6);
        (a - b).abs().max().double_value(&[]) / scale
    }

    /// Runs `ours` and `reference` on the same leaves with the same output gradient; returns the
    /// relative differences of the outputs and of each leaf's gradient.
    fn compare(leaves: &[&Tensor], ours: impl Fn() -> Tensor, reference: impl Fn() -> Tensor) -> Vec<f64> {
        let mut grads = Vec::new();
        let mut outs = Vec::new();
        // One output gradient for both, drawn once (tests in parallel share libtorch's generator).
        let mut gy: Option<Tensor> = None;
        for f in [&ours as &dyn Fn() -> Tensor, &reference] {
            for l in leaves {
                let mut g = l.grad();
                if g.defined() {
                    let _ = g.zero_();
                }
            }
            let y = f();
            let gy = gy.get_or_insert_with(|| Tensor::randn(y.size(), (Kind::Float, Device::Cpu)));
            (&y * &*gy).sum(Kind::Float).backward();
            grads.push(leaves.iter().map(|l| l.grad().copy()).collect::<Vec<_>>());
            outs.push(y.detach());
        }
        let mut diffs = vec![rel(&outs[0], &outs[1])];
        diffs.extend(grads[0].iter().zip(&grads[1]).map(|(a, b)| rel(a, b)));
        diffs
    }

    #[test]
    fn the_convolution_and_its_gradients_equal_libtorchs() {
        for &(b, c_in, c_out, k, stride, pad, t) in
            // The last is long enough for im2col and its adjoint to share rows out over threads.
            &[
                (2, 8, 16, 5, 1, 2, 16),
                (3, 16, 16, 3, 2, 1, 8),
                (2, 12, 6, 1, 1, 0, 4),
                (1, 5, 7, 3, 2, 1, 9),
                (8, 16, 16, 5, 1, 2, 16),
            ]
        {
            let (x, w, bias) = (param(&[b, c_in, t]), param(&[c_out, c_in, k]), param(&[c_out]));
            let diffs = compare(
                &[&x, &w, &bias],
                || tm(&conv1d(&tm(&x), &w, Some(&bias), stride, pad)),
                || x.conv1d(&w, Some(&bias), [stride], [pad], [1], 1),
            );
            assert!(diffs.iter().all(|&d| d < 1e-5), "B{b} {c_in}->{c_out} k{k} s{stride} T{t}: output, dx, dw, db differ by {diffs:?}");
        }
    }

    #[test]
    fn the_transposed_convolution_and_its_gradients_equal_libtorchs() {
        for &(b, c_in, c_out, k, stride, pad, t) in &[(2, 16, 8, 4, 2, 1, 4), (3, 6, 10, 3, 1, 0, 5), (1, 4, 4, 4, 2, 1, 1)] {
            let (x, w, bias) = (param(&[b, c_in, t]), param(&[c_in, c_out, k]), param(&[c_out]));
            let diffs = compare(
                &[&x, &w, &bias],
                || tm(&conv_transpose1d(&tm(&x), &w, Some(&bias), stride, pad)),
                || x.conv_transpose1d(&w, Some(&bias), [stride], [pad], [0], 1, [1]),
            );
            assert!(diffs.iter().all(|&d| d < 1e-5), "B{b} {c_in}->{c_out} k{k} s{stride} T{t}: output, dx, dw, db differ by {diffs:?}");
        }
    }

    #[test]
    fn the_norm_and_its_gradients_equal_libtorchs() {
        for &(b, c, t, groups) in &[(2, 16, 8, 8), (3, 32, 4, 4), (1, 8, 16, 1), (8, 32, 16, 8)] {
            let (x, gamma, beta) = (param(&[b, c, t]), param(&[c]), param(&[c]));
            let diffs = compare(
                &[&x, &gamma, &beta],
                || tm(&group_norm_mish(&tm(&x), &gamma, &beta, groups, 1e-5)),
                || x.group_norm(groups, Some(&gamma), Some(&beta), 1e-5, false).mish(),
            );
            assert!(diffs.iter().all(|&d| d < 1e-4), "B{b} C{c} T{t} G{groups}: output, dx, dgamma, dbeta differ by {diffs:?}");
        }
    }

    #[test]
    fn without_a_bias_or_an_input_gradient_the_weight_still_learns() {
        let (x, w) = (Tensor::randn([2, 8, 4], (Kind::Float, Device::Cpu)), param(&[4, 4, 3]));
        let y = conv1d(&x, &w, None, 1, 1);
        y.sum(Kind::Float).backward();
        assert!(w.grad().abs().sum(Kind::Float).double_value(&[]) > 0.0);
        assert!(!x.grad().defined(), "an input that needs no gradient gets none");
    }

    #[test]
    #[should_panic(expected = "must be a dense float32 CPU tensor")]
    fn a_double_input_is_refused_with_a_message() {
        let x = Tensor::randn([1, 4, 8], (Kind::Double, Device::Cpu));
        let _ = group_norm_mish(&x, &param(&[8]), &param(&[8]), 2, 1e-5);
    }
}
