// The U-Net's serving pass in time-major layout [B, T, C] (serving_kernels.rs): one call per
// convolution and one per GroupNorm -> Mish (-> FiLM) (-> + residual), where libtorch's operators take
// 4-8 calls each (pad, unfold, permute, copy, product, norm, activation, scale). At batch 1 a chunk is
// 4-16 positions, so the U-Net's time is per-operator overhead and the weights' bandwidth, not arithmetic;
// these loops are short, the products read the weights in column panels (panel_matrix.h) and Mish is one
// exp per value (fast_mish.h). Inputs must be float32 CPU tensors; strided ones are made contiguous.
// Errors become a message for Rust (tensor_ffi.h), never an exception across the boundary.
// Products of a weight of 16 k values or more share its panels out over libtorch's threads
// (at::parallel_for on the wheel's OpenMP runtime, which these units are compiled for): at batch 1 a
// product is the weight's bandwidth, and two cores stream it faster than one. At libtorch's 1 thread,
// the node's default, everything runs on the calling thread.
#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <cmath>
#include <cstring>
#include <string>

#include "fast_mish.h"
#include "panel_matrix.h"
#include "tensor_ffi.h"
#include "time_major.h"

namespace {
using pf::guarded;

// A float32 CPU tensor's contiguous form (the same tensor when it already is).
at::Tensor dense(const at::Tensor* t, const char* what) {
  pf::check_float_cpu(*t, what);
  return t->contiguous();
}
}  // namespace

// A [K, N] weight matrix as the column panels the products below take (panel_matrix.h).
extern "C" at::Tensor* pf_pack_panels(const at::Tensor* rows) {
  return guarded([&] { return pf::panel::pack(dense(rows, "weight matrix")); });
}

// The same panels in half precision, for the largest weights (panel_matrix.h).
extern "C" at::Tensor* pf_pack_panels_half(const at::Tensor* rows) {
  return guarded([&] { return pf::panel::pack_half(dense(rows, "weight matrix")); });
}

// The widest instructions the panel products and the Winograd transforms may use: 0 plain C++, 1 AVX2,
// 2 AVX-512 (the default; each only where the CPU has it). The tests' switch, so every path is held to
// libtorch's, and the benchmark's A/B.
extern "C" void pf_panel_instructions_at_most(int isa) { pf::panel::isa_ceiling().store(isa); }

// With `on` 0, the AVX-512 panel products sum one panel at a time instead of groups of two and four
// (panel_block_avx512.h): the benchmark's A/B. The sums are the same either way.
extern "C" void pf_panel_groups(int on) { pf::panel::panel_groups().store(on != 0); }

// With `on` 1, the panel products stay on the calling thread even when libtorch may use more (the
// benchmark's A/B of the second core, panel_matrix.h).
extern "C" void pf_panel_one_core(int on) { pf::panel::one_core().store(on != 0); }

namespace {
// Checks that `panels` hold a [k, n] matrix.
void check_panels(const at::Tensor& panels, int64_t k, int64_t n, const char* what) {
  TORCH_CHECK(panels.dim() == 3 && panels.size(1) == k && panels.size(2) == pf::panel::kWidth &&
                  panels.size(0) == (n + pf::panel::kWidth - 1) / pf::panel::kWidth,
              what, ": weight panels ", panels.sizes(), " do not hold a ", k, " x ", n, " matrix");
  TORCH_CHECK(panels.is_contiguous() && (panels.scalar_type() == at::kFloat || panels.scalar_type() == at::kHalf), what,
              ": weight panels must be contiguous float32 or half, got ", panels.scalar_type());
}

// y [M, N] = a [M, K] times the [K, N] matrix in `panels` (float32 or half), plus `bias` (may be null).
void multiply(const float* a, int64_t m, int64_t k, const at::Tensor& panels, int64_t n, const at::Tensor* bias,
              float* y) {
  const float* b = bias ? bias->data_ptr<float>() : nullptr;
  if (panels.scalar_type() == at::kHalf) {
    pf::panel::multiply(a, m, k, panels.data_ptr<at::Half>(), n, b, y);
  } else {
    pf::panel::multiply(a, m, k, panels.data_ptr<float>(), n, b, y);
  }
}
}  // namespace

// x [B, T, C_in] -> [B, T_out, C_out]: im2col rows of k taps x C_in channels (tap-major, zero outside
// [0, T)), times `weight`, the [k * C_in, C_out] matrix in panels, plus `bias` [C_out] (may be null).
extern "C" at::Tensor* pf_conv1d_time_major(const at::Tensor* input, const at::Tensor* weight,
                                            const at::Tensor* bias, int64_t kernel, int64_t stride, int64_t padding,
                                            int64_t c_out) {
  return guarded([&] {
    const at::Tensor xd = dense(input, "conv1d input"), *x = &xd;
    const int64_t b = x->size(0), t = x->size(1), c = x->size(2);
    const int64_t t_out = pf::time_major::conv_out_len(t, kernel, stride, padding);
    check_panels(*weight, kernel * c, c_out, "conv1d");
    const at::Tensor rows = pf::time_major::im2col(*x, kernel, stride, padding, t_out);
    at::Tensor out = at::empty({b, t_out, c_out}, x->options());
    multiply(rows.data_ptr<float>(), b * t_out, kernel * c, *weight, c_out, bias, out.data_ptr<float>());
    return out;
  });
}

namespace {
// x [N, H, W, C] (a channels-last image batch's memory) -> rows [N OH OW, k k C]: row (n, oy, ox), tap
// (ky, kx) holds the C channels of x[n, oy stride + ky - padding, ox stride + kx - padding], zeros outside
// the image. Rows are shared out over libtorch's threads when there are many.
at::Tensor im2col_2d(const at::Tensor& x, int64_t kernel, int64_t stride, int64_t padding, int64_t oh, int64_t ow) {
  const int64_t n = x.size(0), c = x.size(1), h = x.size(2), w = x.size(3);
  at::Tensor rows = at::empty({n * oh * ow, kernel * kernel * c}, x.options());
  const float* src = x.data_ptr<float>();
  float* dst = rows.data_ptr<float>();
  at::parallel_for(0, n * oh * ow, pf::time_major::kRowsPerTask, [&](int64_t begin, int64_t end) {
    for (int64_t r = begin; r < end; ++r) {
      const int64_t img = r / (oh * ow), oy = (r / ow) % oh, ox = r % ow;
      float* row = dst + r * kernel * kernel * c;
      for (int64_t ky = 0; ky < kernel; ++ky) {
        for (int64_t kx = 0; kx < kernel; ++kx) {
          const int64_t iy = oy * stride + ky - padding, ix = ox * stride + kx - padding;
          float* tap = row + (ky * kernel + kx) * c;
          if (iy >= 0 && iy < h && ix >= 0 && ix < w) {
            std::memcpy(tap, src + ((img * h + iy) * w + ix) * c, sizeof(float) * c);
          } else {
            std::memset(tap, 0, sizeof(float) * c);
          }
        }
      }
    }
  });
  return rows;
}
}  // namespace

// 2-D convolution of x [N, C_in, H, W] (made channels-last) -> [N, C_out, OH, OW] channels-last, with
// square `kernel`, `stride` and `padding`: im2col rows of k x k taps x C_in channels, times `weight`, the
// [k k C_in, C_out] matrix in panels, plus `bias` [C_out] (may be null). For images of few positions
// (the ResNet-18's last stages), where oneDNN's direct convolution reads its weights at a fraction of the
// panels' rate.
extern "C" at::Tensor* pf_conv2d_channels_last(const at::Tensor* input, const at::Tensor* weight,
                                               const at::Tensor* bias, int64_t kernel, int64_t stride, int64_t padding,
                                               int64_t c_out) {
  return guarded([&] {
    pf::check_float_cpu(*input, "conv2d input");
    TORCH_CHECK(input->dim() == 4, "conv2d: the input must be images [N, C, H, W], got ", input->sizes());
    const at::Tensor x = input->contiguous(at::MemoryFormat::ChannelsLast);
    const int64_t n = x.size(0), c = x.size(1);
    const int64_t oh = pf::time_major::conv_out_len(x.size(2), kernel, stride, padding);
    const int64_t ow = pf::time_major::conv_out_len(x.size(3), kernel, stride, padding);
    check_panels(*weight, kernel * kernel * c, c_out, "conv2d");
    const at::Tensor rows = im2col_2d(x, kernel, stride, padding, oh, ow);
    at::Tensor out = at::empty({n, oh, ow, c_out}, x.options());
    multiply(rows.data_ptr<float>(), n * oh * ow, kernel * kernel * c, *weight, c_out, bias, out.data_ptr<float>());
    return out.permute({0, 3, 1, 2});  // [N, C_out, OH, OW] over the same channels-last memory
  });
}

// Transposed convolution, x [B, T, C_in] -> [B, T_out, C_out] with T_out = (T - 1) stride - 2 padding +
// k: the product x times `weight`, the [C_in, k * C_out] matrix in panels, gives each input position's k
// contributions, which are added at output positions i stride - padding + j, on top of `bias` [C_out]
// (may be null).
extern "C" at::Tensor* pf_conv_transpose1d_time_major(const at::Tensor* input, const at::Tensor* weight,
                                                      const at::Tensor* bias, int64_t kernel, int64_t stride,
                                                      int64_t padding, int64_t c_out) {
  return guarded([&] {
    const at::Tensor xd = dense(input, "conv_transpose1d input"), *x = &xd;
    const int64_t b = x->size(0), t = x->size(1), c = x->size(2);
    check_panels(*weight, c, kernel * c_out, "conv_transpose1d");
    const int64_t t_out = (t - 1) * stride - 2 * padding + kernel;
    at::Tensor parts = at::empty({b * t, kernel * c_out}, x->options());  // [B T, k C_out]
    multiply(x->data_ptr<float>(), b * t, c, *weight, kernel * c_out, nullptr, parts.data_ptr<float>());
    at::Tensor out = pf::time_major::filled_with_bias(bias, b, t_out, c_out, x->options());
    pf::time_major::col2im_add(parts, kernel, stride, padding, t, out);  // input position i, tap j -> i stride - padding + j
    return out;
  });
}

// y = Mish(GroupNorm(x)) for x [B, T, C] (groups of C / groups channels over all T, affine `gamma`,
// `beta` [C]); then, when given, FiLM y * film[b, 0, c] + film[b, 1, c] (`film` [B, 2, C]), then
// + `residual` [B, T, C]. The statistics are summed in double.
extern "C" at::Tensor* pf_group_norm_mish_time_major(const at::Tensor* input, const at::Tensor* gamma,
                                                     const at::Tensor* beta, int64_t groups, double eps,
                                                     const at::Tensor* film_in, const at::Tensor* residual_in) {
  return guarded([&] {
    const at::Tensor xd = dense(input, "group norm input"), *x = &xd;
    const at::Tensor film_d = film_in ? dense(film_in, "FiLM") : at::Tensor();
    const at::Tensor res_d = residual_in ? dense(residual_in, "residual") : at::Tensor();
    const at::Tensor* film = film_in ? &film_d : nullptr;
    const at::Tensor* residual = residual_in ? &res_d : nullptr;
    TORCH_CHECK(!film || film->numel() == x->size(0) * 2 * x->size(2), "FiLM has ", film ? film->numel() : 0,
                " values for ", x->size(0), " x 2 x ", x->size(2));
    TORCH_CHECK(!residual || residual->sizes() == x->sizes(), "residual ", residual ? residual->sizes() : x->sizes(),
                " differs from the input ", x->sizes());
    const int64_t b = x->size(0), t = x->size(1), c = x->size(2);
    TORCH_CHECK(c % groups == 0, "group norm: ", c, " channels in ", groups, " groups");
    at::Tensor out = at::empty_like(*x);
    float* dst = out.data_ptr<float>();
    pf::time_major::group_norm_affine(*x, gamma->data_ptr<float>(), beta->data_ptr<float>(), groups, eps, dst);
    const float* f = film ? film->data_ptr<float>() : nullptr;
    const float* res = residual ? residual->data_ptr<float>() : nullptr;
    pf::fast_mish::mish_inplace(out);  // one pass over the whole tensor (fast_mish.h)
    if (film || res) {
      at::parallel_for(0, b * t, 64, [&](int64_t begin, int64_t end) {
        for (int64_t r = begin; r < end; ++r) {
          const int64_t n = r / t;
          float* y = dst + r * c;
          if (f) {
            const float *scale = f + (n * 2) * c, *shift = f + (n * 2 + 1) * c;
            for (int64_t ch = 0; ch < c; ++ch) y[ch] = y[ch] * scale[ch] + shift[ch];
          }
          if (res) {
            const float* add = res + r * c;
            for (int64_t ch = 0; ch < c; ++ch) y[ch] += add[ch];
          }
        }
      });
    }
    return out;
  });
}
