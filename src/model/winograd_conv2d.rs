//! The vision encoder's 3 x 3, stride-1 serving convolutions by Winograd's F(m x m, 3 x 3)
//! (winograd_conv2d.cpp), with output tiles of m = 2 or 4: per output and input channel, 4 or 2.25
//! multiplications where a direct convolution does 9. oneDNN's direct convolution already runs the
//! ResNet-18's first three stages near this CPU's FMA peak (docs/benchmarks.md "Winograd for the encoder's 3 x 3
//! convolutions"); Winograd does less arithmetic, for rounding differences of about 2e-7 (m = 2) and 2e-6 (m = 4) of
//! the outputs' scale. The weight is transformed once ([`transformed_weight`]) and kept as a
//! `DerivedWeight` by prepacked_conv2d.rs, which sends convolutions of many positions here
//! (`forward_prepacked`). Inference only: nothing here records autograd.

use super::serving_kernels;
use super::tensor_ffi::{opt, ptr, Cv};
use std::sync::atomic::{AtomicBool, Ordering};
use tch::{Kind, Tensor};

extern "C" {
    fn pf_winograd_conv2d(x: *const Cv, u: *const Cv, bias: *const Cv, c_out: i64) -> *mut Cv;
}

static ENABLED: AtomicBool = AtomicBool::new(true);

/// Whether prepacked_conv2d.rs sends the 3 x 3, stride-1 convolutions of many positions here: true
/// unless `set_enabled(false)`.
pub fn enabled() -> bool {
    ENABLED.load(Ordering::Relaxed)
}

/// Switches those convolutions between Winograd and oneDNN's direct convolution, process-wide:
/// `playfusion bench` times the vision encoder both ways alternately.
pub fn set_enabled(on: bool) {
    ENABLED.store(on, Ordering::Relaxed);
}

/// The output tile for images of `h` x `w`: 4 x 4 from 12 positions a side (the ResNet-18's first two
/// stages at 96 x 96), where a cut last tile wastes little; else 2 x 2. At 6 x 6 (its third stage) both
/// do the same products, and m = 2's weight is 16/36 the size.
pub fn tile_for(h: i64, w: i64) -> i64 {
    if h.min(w) >= 12 {
        4
    } else {
        2
    }
}

/// A Conv2d weight g [C_out, C_in, 3, 3] -> U [E, ceil(C_out / 16), C_in, 16] for output tiles of `m`
/// (2 or 4; E = (m + 2)^2): for each element (r, s) of G g G^T, G the (m + 2) x 3 matrix of F(m, 3),
/// its [C_in, C_out] matrix in column panels. Computed in double and rounded once.
pub fn transformed_weight(weight: &Tensor, m: i64) -> Tensor {
    let (c_out, c_in, kh, kw) = weight.size4().expect("a Conv2d weight is [C_out, C_in, kh, kw]");
    assert!(kh == 3 && kw == 3, "Winograd F(m, 3) takes 3 x 3 kernels, got {kh} x {kw}");
    let g: &[f64] = match m {
        2 => &[1.0, 0.0, 0.0, 0.5, 0.5, 0.5, 0.5, -0.5, 0.5, 0.0, 0.0, 1.0],
        4 => &[
            1.0 / 4.0,
            0.0,
            0.0,
            -1.0 / 6.0,
            -1.0 / 6.0,
            -1.0 / 6.0,
            -1.0 / 6.0,
            1.0 / 6.0,
            -1.0 / 6.0,
            1.0 / 24.0,
            1.0 / 12.0,
            1.0 / 6.0,
            1.0 / 24.0,
            -1.0 / 12.0,
            1.0 / 6.0,
            0.0,
            0.0,
            1.0,
        ],
        _ => panic!("Winograd output tiles are 2 x 2 or 4 x 4, not {m} x {m}"),
    };
    let t = m + 2;
    let g = Tensor::from_slice(g).reshape([t, 3]);
    let u = g.matmul(&weight.to_kind(Kind::Double)).matmul(&g.tr()); // [C_out, C_in, T, T]
    let u = u.permute([2, 3, 1, 0]).reshape([t * t, c_in, c_out]).to_kind(Kind::Float);
    Tensor::stack(&(0..t * t).map(|e| serving_kernels::panels(&u.get(e).contiguous())).collect::<Vec<_>>(), 0)
}

/// The 3 x 3 convolution with stride 1 and padding 1 of images x [N, C_in, H, W] -> [N, C_out, H, W]
/// (channels-last in and out), with `u` from \[`transformed_weight`\] and `bias` \[C_out\].
pub fn conv2d(x: &Tensor, u: &Tensor, bias: Option<&Tensor>, c_out: i64) -> Tensor {
    // SAFETY: the pointers are live tch tensors (or null for no bias) for the duration of the call.
    super::tensor_ffi::take(unsafe { pf_winograd_conv2d(ptr(x), ptr(u), opt(bias), c_out) }, "winograd conv2d", "winograd_conv2d.cpp")
}

#[cfg(test)]
mod tests {
    use super::*;
    use serving_kernels::Instructions;
    use tch::Device;

    fn reference(x: &Tensor, w: &Tensor, b: Option<&Tensor>) -> Tensor {
        x.conv2d(w, b, [1, 1], [1, 1], [1, 1], 1)
    }

    #[test]
    fn equals_libtorchs_convolution_at_every_size_and_on_both_code_paths() {
        // Sizes that the tiles divide and that cut the last row and column of tiles, one-pixel images,
        // channel counts that are not a multiple of the vector width or of the 16-column panels, bias
        // or none; both tile sizes.
        let cases = [
            (2, 64, 64, 24, 24, false),
            (1, 5, 7, 9, 6, true),
            (3, 16, 33, 7, 7, false),
            (1, 3, 4, 1, 1, true),
            (2, 128, 128, 12, 12, true),
            (1, 8, 8, 13, 10, false),
        ];
        for (&(n, c_in, c_out, h, w, bias), m) in cases.iter().flat_map(|c| [(c, 2), (c, 4)]) {
            let x = Tensor::randn([n, c_in, h, w], (Kind::Float, Device::Cpu));
            let wt = Tensor::randn([c_out, c_in, 3, 3], (Kind::Float, Device::Cpu)) / (9.0 * c_in as f64).sqrt();
            let b = bias.then(|| Tensor::randn([c_out], (Kind::Float, Device::Cpu)));
            let expected = reference(&x, &wt, b.as_ref());
            let u = transformed_weight(&wt, m);
            for ceiling in [None, Some(Instructions::Avx2), Some(Instructions::Plain)] {
                let capped = ceiling.map(serving_kernels::instructions_at_most);
                let ours = conv2d(&super::super::prepacked_conv2d::channels_last(&x), &u, b.as_ref(), c_out);
                drop(capped);
                let case = format!("F({m}, 3), N{n} {c_in}->{c_out} {h}x{w} bias {bias}, instructions at most {ceiling:?}");
                assert_eq!(ours.size(), expected.size(), "{case}");
                let err = (&ours - &expected).abs().max().double_value(&[]);
                let scale = expected.abs().max().double_value(&[]);
                assert!(err < 2e-5 * scale.max(1.0), "{case}: max difference {err} at scale {scale}");
                assert_eq!(ours.stride()[1], 1, "{case}: the output is channels-last");
            }
        }
    }

    #[test]
    fn an_nchw_input_gives_the_same_convolution() {
        let x = Tensor::randn([1, 8, 10, 11], (Kind::Float, Device::Cpu));
        let wt = Tensor::randn([16, 8, 3, 3], (Kind::Float, Device::Cpu));
        let expected = reference(&x, &wt, None);
        let scale = expected.abs().max().double_value(&[]);
        for m in [2, 4] {
            // Relative, as above: a test beside this one may hold the transforms to the plain loops.
            let err = (conv2d(&x, &transformed_weight(&wt, m), None, 16) - &expected).abs().max().double_value(&[]);
            assert!(err < 2e-5 * scale.max(1.0), "F({m}, 3): max difference {err} at scale {scale}");
        }
    }

    #[test]
    #[should_panic(expected = "of at least one pixel")]
    fn an_empty_image_is_refused_with_the_reason() {
        let u = transformed_weight(&Tensor::randn([8, 8, 3, 3], (Kind::Float, Device::Cpu)), 2);
        let _ = conv2d(&Tensor::randn([1, 8, 0, 6], (Kind::Float, Device::Cpu)), &u, None, 8);
    }

    #[test]
    #[should_panic(expected = "does not hold 36 8 x 32 matrices in panels")]
    fn a_weight_for_other_channels_is_refused_with_the_reason() {
        let u = transformed_weight(&Tensor::randn([16, 8, 3, 3], (Kind::Float, Device::Cpu)), 4);
        let _ = conv2d(&Tensor::randn([1, 8, 6, 6], (Kind::Float, Device::Cpu)), &u, None, 32);
    }
}
