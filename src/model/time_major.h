// The two data movements of a 1D convolution in time-major layout [B, T, C] as a matrix product, and
// GroupNorm's affine pass, shared by the serving kernels (serving_kernels.cpp) and the training kernels
// (training_kernels.cpp). Row (n, o) of im2col holds the k input positions that output position o reads,
// C channels each. Tensors are contiguous float32 CPU tensors (the callers check). Loops over at least
// kRowsPerTask positions share them out over libtorch's threads (training's batches); batch-1 serving
// (4-16 positions) stays on the calling thread. Each output is computed the same way either way.
#pragma once
#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <algorithm>
#include <cmath>
#include <cstring>

namespace pf::time_major {

// A loop over fewer positions (rows of C) than this runs on the calling thread; a longer one is shared
// out over libtorch's threads.
constexpr int64_t kRowsPerTask = 64;

// Output length of a convolution of `t` positions with `kernel` taps, `stride` and `padding`.
inline int64_t conv_out_len(int64_t t, int64_t kernel, int64_t stride, int64_t padding) {
  return (t + 2 * padding - kernel) / stride + 1;
}

// How a row of im2col lays out its k taps x C channels: tap-major (j C + c: each tap a contiguous run of
// channels, the serving kernels' order, with the weight kept as a matching matrix) or channel-major
// (c k + j: libtorch's weight order, so a Conv1d weight [C_out, C_in, k] is the matrix as it stands; the
// training kernels' order, which copies no weight).
enum class Order { TapMajor, ChannelMajor };

// x [B, T, C] -> rows [B * rows_per_batch, k * C]: row (n, r), tap j, channel c holds x[n, r stride + j -
// padding, c], 0 outside [0, T). A pointwise convolution is a view of x, not a copy.
template <Order order = Order::TapMajor>
inline at::Tensor im2col(const at::Tensor& x, int64_t kernel, int64_t stride, int64_t padding, int64_t rows_per_batch) {
  const int64_t b = x.size(0), t = x.size(1), c = x.size(2);
  if (kernel == 1 && stride == 1 && padding == 0 && rows_per_batch == t) {
    return x.view({b * t, c});
  }
  at::Tensor rows = at::empty({b * rows_per_batch, kernel * c}, x.options());
  const float* src = x.data_ptr<float>();
  float* dst = rows.data_ptr<float>();
  at::parallel_for(0, b * rows_per_batch, kRowsPerTask, [&](int64_t begin, int64_t end) {
    for (int64_t r = begin; r < end; ++r) {
      const int64_t n = r / rows_per_batch, o = r % rows_per_batch;
      float* row = dst + r * kernel * c;
      for (int64_t j = 0; j < kernel; ++j) {
        const int64_t i = o * stride + j - padding;
        const bool inside = i >= 0 && i < t;
        const float* from = src + (n * t + i) * c;
        if constexpr (order == Order::TapMajor) {
          if (inside) {
            std::memcpy(row + j * c, from, sizeof(float) * c);
          } else {
            std::memset(row + j * c, 0, sizeof(float) * c);
          }
        } else {
          for (int64_t ch = 0; ch < c; ++ch) row[ch * kernel + j] = inside ? from[ch] : 0.0f;
        }
      }
    }
  });
  return rows;
}

// The adjoint of im2col: out [B, T, C] += rows [B * rows_per_batch, k * C] at positions r stride + j -
// padding (those inside [0, T)). A transposed convolution's output and a convolution's input gradient.
template <Order order = Order::TapMajor>
inline void col2im_add(const at::Tensor& rows, int64_t kernel, int64_t stride, int64_t padding, int64_t rows_per_batch,
                       at::Tensor& out) {
  const int64_t b = out.size(0), t = out.size(1), c = out.size(2);
  const float* src = rows.data_ptr<float>();
  float* dst = out.data_ptr<float>();
  // Rows of one batch element add into the same positions, so the elements, not the rows, are shared out.
  at::parallel_for(0, b, std::max<int64_t>(1, kRowsPerTask / rows_per_batch), [&](int64_t n0, int64_t n1) {
    for (int64_t r = n0 * rows_per_batch; r < n1 * rows_per_batch; ++r) {
      const int64_t n = r / rows_per_batch, o = r % rows_per_batch;
      const float* row = src + r * kernel * c;
      for (int64_t j = 0; j < kernel; ++j) {
        const int64_t i = o * stride + j - padding;
        if (i < 0 || i >= t) continue;
        float* to = dst + (n * t + i) * c;
        if constexpr (order == Order::TapMajor) {
          for (int64_t ch = 0; ch < c; ++ch) to[ch] += row[j * c + ch];
        } else {
          for (int64_t ch = 0; ch < c; ++ch) to[ch] += row[ch * kernel + j];
        }
      }
    }
  });
}

// [B, T_out, C] filled with `bias` [C] at every position, or zeros without one.
inline at::Tensor filled_with_bias(const at::Tensor* bias, int64_t b, int64_t t_out, int64_t c, const at::TensorOptions& options) {
  if (bias == nullptr || !bias->defined()) {
    return at::zeros({b, t_out, c}, options);
  }
  return bias->view({1, 1, c}).expand({b, t_out, c}).contiguous();
}

// GroupNorm's affine output for x [B, T, C]: out = (x - mean) rstd gamma + beta, the statistics taken
// over all T and the C / groups channels of each group; each (n, group)'s mean and 1 / std are written to
// `mean` and `rstd` [B * groups] when given. Sums are taken in double.
inline void group_norm_affine(const at::Tensor& x, const float* gamma, const float* beta, int64_t groups, double eps,
                              float* out, float* mean = nullptr, float* rstd = nullptr) {
  const int64_t b = x.size(0), t = x.size(1), c = x.size(2), width = c / groups;
  const float* src = x.data_ptr<float>();
  const int64_t grain = std::max<int64_t>(1, kRowsPerTask * c / (t * width));  // (n, group)s a task
  at::parallel_for(0, b * groups, grain, [&](int64_t q0, int64_t q1) {
    for (int64_t q = q0; q < q1; ++q) {
      const int64_t n = q / groups, c0 = (q % groups) * width;
      double sum = 0.0, squares = 0.0;
      for (int64_t i = 0; i < t; ++i) {
        const float* row = src + (n * t + i) * c + c0;
        for (int64_t k = 0; k < width; ++k) {
          sum += row[k];
          squares += static_cast<double>(row[k]) * row[k];
        }
      }
      const double count = static_cast<double>(t * width);
      const double mu = sum / count;
      const double var = std::max(squares / count - mu * mu, 0.0);
      const float r = static_cast<float>(1.0 / std::sqrt(var + eps));
      const float m = static_cast<float>(mu);
      if (mean != nullptr) mean[q] = m;
      if (rstd != nullptr) rstd[q] = r;
      for (int64_t i = 0; i < t; ++i) {
        const int64_t at_row = (n * t + i) * c + c0;
        for (int64_t k = 0; k < width; ++k) {
          out[at_row + k] = (src[at_row + k] - m) * r * gamma[c0 + k] + beta[c0 + k];
        }
      }
    }
  });
}

}  // namespace pf::time_major
