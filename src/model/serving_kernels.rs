//! The U-Net's serving operators in time-major layout [B, T, C] (serving_kernels.cpp): a convolution,
//! a transposed convolution and GroupNorm -> Mish (-> FiLM) (-> + residual), each one call into the
//! shim; the products run on the weights in column panels (panel_matrix.h). Sampling at batch 1 convolves 4-16 positions, where the time is per-operator overhead:
//! the channel-first path takes 4-8 operators per convolution (pad, unfold, permute, copy, product) and
//! 3-5 per normalisation (norm, activation, scale, shift, sum). In time-major layout an im2col row is
//! k copies of C contiguous channels, and the sample [B, H, A] needs no transposes at either end.
//! Inference only: nothing here records autograd.

use super::tensor_ffi::{opt, ptr, Cv};
use std::sync::atomic::{AtomicBool, Ordering};
use tch::Tensor;

extern "C" {
    fn pf_pack_panels(rows: *const Cv) -> *mut Cv;
    fn pf_pack_panels_half(rows: *const Cv) -> *mut Cv;
    fn pf_panel_one_core(on: i32);
    fn pf_panel_groups(on: i32);
    fn pf_panel_instructions_at_most(isa: i32);
    fn pf_conv1d_time_major(x: *const Cv, w: *const Cv, b: *const Cv, kernel: i64, stride: i64, padding: i64, c_out: i64) -> *mut Cv;
    fn pf_conv2d_channels_last(x: *const Cv, w: *const Cv, b: *const Cv, kernel: i64, stride: i64, padding: i64, c_out: i64) -> *mut Cv;
    fn pf_conv_transpose1d_time_major(
        x: *const Cv,
        w: *const Cv,
        b: *const Cv,
        kernel: i64,
        stride: i64,
        padding: i64,
        c_out: i64,
    ) -> *mut Cv;
    fn pf_group_norm_mish_time_major(
        x: *const Cv,
        gamma: *const Cv,
        beta: *const Cv,
        groups: i64,
        eps: f64,
        film: *const Cv,
        residual: *const Cv,
    ) -> *mut Cv;
}

fn take(result: *mut Cv, what: &str) -> Tensor {
    super::tensor_ffi::take(result, what, "serving_kernels.cpp")
}

/// A [K, N] matrix as column panels [ceil(N / 16), K, 16] (panel_matrix.h): a product of a few rows
/// then streams each panel contiguously, where libtorch's sgemm repacks the whole weight every call.
pub(crate) fn panels(rows: &Tensor) -> Tensor {
    // SAFETY: a live tch tensor for the duration of the call; the result is a new tensor.
    take(unsafe { pf_pack_panels(ptr(rows)) }, "pack_panels")
}

/// Serving weights of at least this many values (1 MiB in float32) are served from half-precision
/// panels (`set_half_panels`), the vision encoder's and the U-Net's alike: at batch 1 their product is
/// the time to stream them from memory. The ResNet-18's last two stages (10.5 M values) outgrow the test
/// machine's 32 MiB L3 in float32, and the vision pass of each new frame evicts the U-Net's weights
/// before the chunk's evaluations read them. Below it the weights stay in cache between calls and
/// float32 costs nothing; the kitchen presets are all under it (their largest U-Net weight has 82 k
/// values), LeRobot's U-Net size has 8 convolutions over it (its 256-channel level, 327 k values each).
pub const HALF_PANELS_FROM_VALUES: i64 = 256 * 1024;

/// The largest magnitude half precision holds; a weight with a larger value stays float32.
const HALF_MAX: f64 = 65504.0;

static HALF_PANELS: AtomicBool = AtomicBool::new(true);

/// Whether the serving weights of `HALF_PANELS_FROM_VALUES` or more (vision encoder and U-Net) are
/// served from half-precision panels (the default) or from float32 ones. Process-wide, the benchmark's A/B: every
/// serving weight is derived again at its next use. Half precision keeps 11 significant bits, so a
/// product differs from float32's by about 1e-3 of its magnitude or less (the sums stay float32).
pub fn set_half_panels(on: bool) {
    if HALF_PANELS.swap(on, Ordering::Relaxed) != on {
        super::derived_weight::derive_all_again();
    }
}

/// A serving weight's [K, N] matrix as the panels the products take: half precision when it has at
/// least `HALF_PANELS_FROM_VALUES` values, all within half precision's range, and `set_half_panels` is
/// on; else float32.
fn serving_panels(rows: &Tensor) -> Tensor {
    let large = rows.numel() as i64 >= HALF_PANELS_FROM_VALUES;
    if large && HALF_PANELS.load(Ordering::Relaxed) && rows.abs().max().double_value(&[]) <= HALF_MAX {
        // SAFETY: as in `panels`.
        take(unsafe { pf_pack_panels_half(ptr(rows)) }, "pack_panels_half")
    } else {
        panels(rows)
    }
}

/// Convolution of x [B, T, C_in] -> [B, T_out, C_out] with `weight` the [k * C_in, C_out] matrix in
/// panels (tap-major: `conv_weight_rows`) and `bias` \[C_out\].
pub fn conv1d(x: &Tensor, weight: &Tensor, bias: Option<&Tensor>, kernel: i64, stride: i64, padding: i64, c_out: i64) -> Tensor {
    // SAFETY: the pointers are live tch tensors for the duration of the call; the kernel copies nothing out.
    take(unsafe { pf_conv1d_time_major(ptr(x), ptr(weight), opt(bias), kernel, stride, padding, c_out) }, "conv1d")
}

/// A Conv1d weight [C_out, C_in, k] as the [k * C_in, C_out] matrix `conv1d` takes, in panels
/// (`serving_panels`).
pub fn conv_weight_rows(weight: &Tensor) -> Tensor {
    serving_panels(&conv_weight_matrix(weight))
}

/// A Conv1d weight [C_out, C_in, k] as the [k * C_in, C_out] matrix (tap-major), in float32.
fn conv_weight_matrix(weight: &Tensor) -> Tensor {
    let (c_out, c_in, k) = weight.size3().expect("a Conv1d weight is [C_out, C_in, k]");
    weight.permute([2, 1, 0]).reshape([k * c_in, c_out]).contiguous()
}

/// 2-D convolution of images x [N, C_in, H, W] -> [N, C_out, OH, OW] (channels-last in and out) with
/// `weight` the \[k * k * C_in, C_out\] matrix in panels (`conv2d_weight_rows`) and `bias` \[C_out\].
pub fn conv2d(x: &Tensor, weight: &Tensor, bias: Option<&Tensor>, kernel: i64, stride: i64, padding: i64, c_out: i64) -> Tensor {
    // SAFETY: as in `conv1d`.
    take(unsafe { pf_conv2d_channels_last(ptr(x), ptr(weight), opt(bias), kernel, stride, padding, c_out) }, "conv2d")
}

/// A Conv2d weight [C_out, C_in, k, k] as the [k * k * C_in, C_out] matrix `conv2d` takes, in panels
/// (`serving_panels`).
pub fn conv2d_weight_rows(weight: &Tensor) -> Tensor {
    let (c_out, c_in, kh, kw) = weight.size4().expect("a Conv2d weight is [C_out, C_in, kh, kw]");
    serving_panels(&weight.permute([2, 3, 1, 0]).reshape([kh * kw * c_in, c_out]).contiguous())
}

/// Transposed convolution of x [B, T, C_in] -> [B, (T - 1) stride - 2 padding + k, C_out] with `weight`
/// the \[C_in, k * C_out\] matrix in panels (`conv_transpose_weight_rows`) and `bias` \[C_out\].
pub fn conv_transpose1d(x: &Tensor, weight: &Tensor, bias: Option<&Tensor>, kernel: i64, stride: i64, padding: i64, c_out: i64) -> Tensor {
    // SAFETY: as in `conv1d`.
    take(unsafe { pf_conv_transpose1d_time_major(ptr(x), ptr(weight), opt(bias), kernel, stride, padding, c_out) }, "conv_transpose1d")
}

/// A ConvTranspose1d weight [C_in, C_out, k] as the [C_in, k * C_out] matrix `conv_transpose1d` takes,
/// in panels (`serving_panels`).
pub fn conv_transpose_weight_rows(weight: &Tensor) -> Tensor {
    let (c_in, c_out, k) = weight.size3().expect("a ConvTranspose1d weight is [C_in, C_out, k]");
    serving_panels(&weight.permute([0, 2, 1]).reshape([c_in, k * c_out]).contiguous())
}

/// Mish(GroupNorm(x)) for x \[B, T, C\] with `groups` groups and affine `gamma`, `beta` \[C\]; then, when
/// given, FiLM with `film` [B, 2, C, 1] (scale, bias); then + `residual` [B, T, C].
pub fn group_norm_mish(
    x: &Tensor,
    gamma: &Tensor,
    beta: &Tensor,
    groups: i64,
    eps: f64,
    film: Option<&Tensor>,
    residual: Option<&Tensor>,
) -> Tensor {
    // SAFETY: as in `conv1d`.
    take(unsafe { pf_group_norm_mish_time_major(ptr(x), ptr(gamma), ptr(beta), groups, eps, opt(film), opt(residual)) }, "group_norm_mish")
}

/// Whether the serving products share their panels out over libtorch's threads (the default; it takes
/// effect only when `tch::get_num_threads()` is above 1) or stay on the calling thread. Process-wide;
/// the benchmark's A/B. Results are the same either way: each output is summed in the same order.
pub fn set_split_products(on: bool) {
    // SAFETY: a plain integer; the shim only stores it.
    unsafe { pf_panel_one_core(i32::from(!on)) };
}

/// Whether the AVX-512 products sum groups of four and two neighbouring panels at once (the default) or
/// one panel at a time (panel_block_avx512.h). Process-wide; the benchmark's A/B. Results are the same
/// either way, bit for bit: each output is one sum over the inputs in order.
pub fn set_panel_groups(on: bool) {
    // SAFETY: a plain integer; the shim only stores it.
    unsafe { pf_panel_groups(i32::from(on)) };
}

/// The instruction sets the serving products can be held to (`instructions_at_most`).
#[derive(Clone, Copy, Debug)]
pub enum Instructions {
    /// The plain C++ loops.
    Plain = 0,
    /// The AVX2 block, never the AVX-512 one.
    Avx2 = 1,
    /// The widest the CPU has (the default).
    Avx512 = 2,
}

/// While the returned guard lives, the panel products and the Winograd transforms use no wider
/// instructions than `isa`, even where the CPU has them: the tests' switch, so every path is held to
/// libtorch's, and the benchmark's A/B. It is switched back when the guard drops, a failing test's panic
/// included. Process-wide; all paths compute the same values to rounding, so a test running beside it
/// is unaffected.
pub fn instructions_at_most(isa: Instructions) -> InstructionCeiling {
    // SAFETY: a plain integer; the shim only stores it.
    unsafe { pf_panel_instructions_at_most(isa as i32) };
    InstructionCeiling
}

/// Lifts the ceiling of `instructions_at_most` when dropped.
pub struct InstructionCeiling;

impl Drop for InstructionCeiling {
    fn drop(&mut self) {
        // SAFETY: as in `instructions_at_most`.
        unsafe { pf_panel_instructions_at_most(Instructions::Avx512 as i32) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Device, Kind};

    fn randn(shape: &[i64]) -> Tensor {
        Tensor::randn(shape, (Kind::Float, Device::Cpu))
    }

    fn max_diff(a: &Tensor, b: &Tensor) -> f64 {
        assert_eq!(a.size(), b.size());
        (a - b).abs().max().double_value(&[])
    }

    #[test]
    fn the_convolution_equals_libtorchs() {
        convolutions_equal_libtorchs();
    }

    #[test]
    fn the_convolution_equals_libtorchs_on_the_portable_loops() {
        let _plain = instructions_at_most(Instructions::Plain);
        convolutions_equal_libtorchs();
    }

    #[test]
    fn the_convolution_equals_libtorchs_on_the_avx2_block() {
        let _avx2 = instructions_at_most(Instructions::Avx2);
        convolutions_equal_libtorchs();
    }

    fn convolutions_equal_libtorchs() {
        for &(b, c_in, c_out, k, stride, pad, t) in &[
            (1, 8, 64, 5, 1, 2, 4),
            (1, 256, 256, 5, 1, 2, 4),
            (2, 64, 64, 3, 2, 1, 16),
            (3, 512, 128, 1, 1, 0, 4),
            (1, 7, 5, 3, 2, 1, 9),
            (8, 64, 64, 5, 1, 2, 16),
            (1, 16, 40, 3, 1, 1, 3), // 1, 2 and 3 rows, a panel 1 column wide
            (1, 32, 17, 3, 1, 1, 2),
            (1, 16, 24, 3, 1, 1, 1),
            (1, 64, 40, 3, 1, 1, 9),   // 9 rows, 3 panels: AVX-512 groups of 2 and 1 panels, AVX2 blocks of 6 and 3
            (1, 32, 24, 3, 1, 1, 30),  // 30 rows, 2 panels: AVX-512 blocks of 10
            (1, 16, 100, 3, 1, 1, 13), // 7 panels, the last 4 columns wide: groups of 4, 2 and 1; blocks of 5, 5 and 3
            (1, 32, 64, 5, 1, 2, 16),  // 16 rows, one group of 4 panels: blocks of 6, 5 and 5
        ] {
            let (x, w, bias) = (randn(&[b, c_in, t]), randn(&[c_out, c_in, k]), randn(&[c_out]));
            let plain = x.conv1d(&w, Some(&bias), [stride], [pad], [1], 1);
            // Float32 panels, to hold the products to libtorch's (the half ones: the test below).
            let rows = panels(&conv_weight_matrix(&w));
            let ours = conv1d(&x.transpose(1, 2), &rows, Some(&bias), k, stride, pad, c_out).transpose(1, 2);
            let err = max_diff(&plain, &ours);
            assert!(err < 1e-3, "B{b} {c_in}->{c_out} k{k} s{stride} T{t}: max difference {err}");
        }
    }

    #[test]
    fn a_large_vision_weights_half_panels_round_it_and_no_more() {
        // The ResNet-18's last stage, [4608, 512]: its product from half panels against float32 panels
        // of the same weight rounded to half precision, which must agree to float32 rounding; and
        // against the float32 weight, to half precision's.
        let (x, w) = (randn(&[1, 512, 3, 3]), randn(&[512, 512, 3, 3]));
        let rows = conv2d_weight_rows(&w);
        assert_eq!(rows.kind(), Kind::Half);
        let rounded = w.to_kind(Kind::Half).to_kind(Kind::Float).permute([2, 3, 1, 0]).reshape([4608, 512]).contiguous();
        let ours = conv2d(&x, &rows, None, 3, 1, 1, 512);
        let of_rounded = conv2d(&x, &panels(&rounded), None, 3, 1, 1, 512);
        let scale = of_rounded.abs().max().double_value(&[]);
        let err = max_diff(&ours, &of_rounded);
        assert!(err < 1e-5 * scale, "differs from the rounded weight's float32 product by {err} of {scale}");
        let plain = x.conv2d(&w, None::<Tensor>, [1, 1], [1, 1], [1, 1], 1);
        let err = max_diff(&plain, &ours);
        assert!(err < 2e-3 * scale && err > 0.0, "half precision moved the product by {err} of {scale}");
        let small = conv2d_weight_rows(&randn(&[64, 64, 3, 3]));
        assert_eq!(small.kind(), Kind::Float, "a weight of 36 k values stays float32");
        let beyond = conv2d_weight_rows(&(w * 1e5));
        assert_eq!(beyond.kind(), Kind::Float, "a weight beyond half precision's range stays float32");
    }

    #[test]
    fn a_large_unet_weights_half_panels_round_it_and_no_more() {
        // LeRobot's U-Net size at its 256-channel level, [1280, 256]: as for the vision weight above.
        let (x, w) = (randn(&[1, 4, 256]), randn(&[256, 256, 5]));
        let rows = conv_weight_rows(&w);
        assert_eq!(rows.kind(), Kind::Half, "a weight of 327 k values is served in half precision");
        let ours = conv1d(&x, &rows, None, 5, 1, 2, 256);
        let of_rounded = conv1d(&x, &panels(&conv_weight_matrix(&w.to_kind(Kind::Half).to_kind(Kind::Float))), None, 5, 1, 2, 256);
        let scale = of_rounded.abs().max().double_value(&[]);
        let err = max_diff(&ours, &of_rounded);
        assert!(err < 1e-5 * scale, "differs from the rounded weight's float32 product by {err} of {scale}");
        let plain = conv1d(&x, &panels(&conv_weight_matrix(&w)), None, 5, 1, 2, 256);
        let err = max_diff(&plain, &ours);
        assert!(err < 2e-3 * scale && err > 0.0, "half precision moved the product by {err} of {scale}");
        // The kitchen presets' largest U-Net weight, [1280, 64] (82 k values), stays float32.
        assert_eq!(conv_weight_rows(&randn(&[64, 256, 5])).kind(), Kind::Float);
    }

    #[test]
    fn the_transposed_convolution_equals_libtorchs() {
        for &(b, c_in, c_out, k, stride, pad, t) in &[(1, 64, 64, 4, 2, 1, 4), (2, 128, 32, 4, 2, 1, 8), (1, 5, 3, 3, 1, 0, 6)] {
            let (x, w, bias) = (randn(&[b, c_in, t]), randn(&[c_in, c_out, k]), randn(&[c_out]));
            let plain = x.conv_transpose1d(&w, Some(&bias), [stride], [pad], [0], 1, [1]);
            let ours =
                conv_transpose1d(&x.transpose(1, 2), &conv_transpose_weight_rows(&w), Some(&bias), k, stride, pad, c_out).transpose(1, 2);
            let err = max_diff(&plain, &ours);
            assert!(err < 1e-3, "B{b} {c_in}->{c_out} k{k} s{stride} T{t}: max difference {err}");
        }
    }

    #[test]
    fn the_norm_equals_libtorchs_with_film_and_residual() {
        let (b, c, t, groups) = (2, 64, 8, 8);
        let (x, gamma, beta, film, residual) = (randn(&[b, c, t]), randn(&[c]), randn(&[c]), randn(&[b, 2, c, 1]), randn(&[b, c, t]));
        let normed = x.group_norm(groups, Some(&gamma), Some(&beta), 1e-5, false).mish();
        let plain = film.select(1, 1).addcmul(&normed, &film.select(1, 0)) + &residual;
        let tm = |t: &Tensor| t.transpose(1, 2);
        let ours = group_norm_mish(&tm(&x), &gamma, &beta, groups, 1e-5, Some(&film), Some(&tm(&residual)));
        let err = max_diff(&plain, &tm(&ours));
        assert!(err < 1e-5, "max difference {err}");
        let bare = group_norm_mish(&tm(&x), &gamma, &beta, groups, 1e-5, None, None);
        assert!(max_diff(&normed, &tm(&bare)) < 1e-5);
    }

    #[test]
    fn the_norms_mish_holds_far_out_on_both_sides() {
        // gamma ~ 40 puts the affine output across about +-150: exp's range reduction, its lower clamp
        // and the cap at 20 are all crossed.
        let (b, c, t, groups) = (1, 64, 16, 8);
        let (x, gamma, beta) = (randn(&[b, c, t]), randn(&[c]) * 40.0, randn(&[c]));
        let reference = x.group_norm(groups, Some(&gamma), Some(&beta), 1e-5, false).mish();
        let ours = group_norm_mish(&x.transpose(1, 2), &gamma, &beta, groups, 1e-5, None, None).transpose(1, 2);
        let err = ((&reference - &ours).abs() / (reference.abs() + 1.0)).max().double_value(&[]);
        assert!(err < 1e-5, "relative difference {err:.2e}");
        assert!(ours.isfinite().all().int64_value(&[]) == 1, "a non-finite value");
    }

    #[test]
    #[should_panic(expected = "must be a dense float32 CPU tensor")]
    fn a_double_input_is_refused_with_libtorchs_message() {
        let x = randn(&[1, 4, 8]).to_kind(Kind::Double);
        let _ = group_norm_mish(&x, &randn(&[8]), &randn(&[8]), 2, 1e-5, None, None);
    }

    #[test]
    fn products_shared_over_two_threads_equal_one_threads_bit_for_bit() {
        // 2 threads, so the split path runs even where libtorch's default is 1 (a 1-core machine). Other
        // tests only run faster or slower for it: the split changes no result, which is what this holds.
        tch::set_num_threads(2);
        for &(c_in, c_out, t) in &[(256, 256, 4), (512, 128, 8), (128, 40, 16)] {
            let (x, w, bias) = (randn(&[1, t, c_in]), randn(&[c_out, c_in, 5]), randn(&[c_out]));
            let rows = conv_weight_rows(&w);
            let run = |split: bool| {
                set_split_products(split);
                conv1d(&x, &rows, Some(&bias), 5, 1, 2, c_out)
            };
            let (one, shared) = (run(false), run(true));
            set_split_products(true);
            assert!(one.equal(&shared), "{c_in}->{c_out}, T {t}: the shared product differs by {}", max_diff(&one, &shared));
        }
    }

    #[test]
    fn grouped_panels_equal_one_panel_at_a_time_bit_for_bit() {
        // Every group size (4, 2, 1), a narrow last panel inside a group and alone, and row counts from
        // 1 to 37 (one block to several, even and uneven). Where the CPU has no AVX-512 both runs take
        // the AVX2 block and agree trivially.
        for &(c_in, c_out, t) in &[(64, 100, 13), (32, 17, 1), (48, 40, 5), (256, 256, 4), (128, 64, 16), (16, 33, 37), (24, 112, 7)] {
            let (x, w, bias) = (randn(&[1, t, c_in]), randn(&[c_out, c_in, 3]), randn(&[c_out]));
            let rows = conv_weight_rows(&w);
            let run = |groups: bool| {
                set_panel_groups(groups);
                conv1d(&x, &rows, Some(&bias), 3, 1, 1, c_out)
            };
            let (one, grouped) = (run(false), run(true));
            set_panel_groups(true);
            assert!(one.equal(&grouped), "{c_in}->{c_out}, T {t}: grouped panels differ by {}", max_diff(&one, &grouped));
        }
    }

    #[test]
    #[should_panic(expected = "do not hold a 15 x 17 matrix")]
    fn panels_of_another_shape_are_refused() {
        let rows = conv_weight_rows(&randn(&[40, 5, 3])); // 3 panels for 40 columns
        let _ = conv1d(&randn(&[1, 4, 5]), &rows, None, 3, 1, 1, 17); // 17 columns need 2
    }
}
