// A weight matrix kept in column panels for the serving products (serving_kernels.cpp), and the product
// of a few rows with it. At batch 1 a U-Net product has 4-16 rows, so each weight is read once per call:
// MKL's sgemm on an AMD EPYC took its generic path, repacking the whole weight on every call (2x the
// time of the arithmetic in perf), and its packed-B interface was no faster at these shapes. Here the
// weight [K, N] is laid out once as panels [ceil(N / 16), K, 16] (zero-padded), so a product streams
// each panel contiguously, keeping 16 columns of up to 6 rows in AVX2 registers (FMA), and falls back
// to the same loops in plain C++ on a CPU without AVX2 and FMA. Large weights share their panels out
// over libtorch's threads. Inputs are contiguous float32.
#pragma once
#include <ATen/ATen.h>
#include <ATen/Parallel.h>

#include <algorithm>
#include <atomic>
#include <cstring>

#include "cpu_features.h"
#if defined(__x86_64__)
#include <immintrin.h>
#endif

namespace pf::panel {
constexpr int64_t kWidth = 16;
constexpr int kMaxRows = 6;

// rows [K, N] -> panels [ceil(N / 16), K, 16].
inline at::Tensor pack(const at::Tensor& rows) {
  const int64_t k = rows.size(0), n = rows.size(1), p = (n + kWidth - 1) / kWidth;
  at::Tensor panels = at::zeros({p, k, kWidth}, rows.options());
  const float* src = rows.data_ptr<float>();
  float* dst = panels.data_ptr<float>();
  for (int64_t q = 0; q < p; ++q) {
    const int64_t c0 = q * kWidth, width = std::min(kWidth, n - c0);
    for (int64_t i = 0; i < k; ++i) {
      std::memcpy(dst + (q * k + i) * kWidth, src + i * n + c0, sizeof(float) * width);
    }
  }
  return panels;
}

// y[r, c0 + l] = bias[c0 + l] + sum_i a[r, i] panel[i, l] for R rows and the panel's `width` columns.
template <int R>
void block_portable(const float* a, int64_t k, const float* panel, const float* bias, float* y, int64_t ldy,
                    int64_t width) {
  float acc[R][kWidth] = {};
  for (int64_t i = 0; i < k; ++i) {
    const float* w = panel + i * kWidth;
    for (int r = 0; r < R; ++r) {
      const float av = a[r * k + i];
      for (int64_t l = 0; l < kWidth; ++l) acc[r][l] += av * w[l];
    }
  }
  for (int r = 0; r < R; ++r) {
    for (int64_t l = 0; l < width; ++l) y[r * ldy + l] = acc[r][l] + (bias ? bias[l] : 0.0f);
  }
}

#if defined(__x86_64__)
// One row's 16 accumulators (two registers) and its step: acc += a[i] * panel row i.
struct RowAcc {
  __m256 lo, hi;
};

__attribute__((target("avx2,fma"), always_inline)) inline void row_step(RowAcc& c, const float* a, __m256 w0,
                                                                        __m256 w1) {
  const __m256 av = _mm256_broadcast_ss(a);
  c.lo = _mm256_fmadd_ps(av, w0, c.lo);
  c.hi = _mm256_fmadd_ps(av, w1, c.hi);
}

__attribute__((target("avx2,fma"), always_inline)) inline void row_store(const RowAcc& c, const float* bias, float* y,
                                                                         int64_t width) {
  __m256 lo = c.lo, hi = c.hi;
  if (width == kWidth) {
    if (bias) {
      lo = _mm256_add_ps(lo, _mm256_loadu_ps(bias));
      hi = _mm256_add_ps(hi, _mm256_loadu_ps(bias + 8));
    }
    _mm256_storeu_ps(y, lo);
    _mm256_storeu_ps(y + 8, hi);
    return;
  }
  alignas(32) float out[kWidth];
  _mm256_store_ps(out, lo);
  _mm256_store_ps(out + 8, hi);
  for (int64_t l = 0; l < width; ++l) y[l] = out[l] + (bias ? bias[l] : 0.0f);
}

// The accumulators are named registers, not an array: GCC kept an array of them in memory, storing and
// reloading all 2R every step (a third of the FMA rate, and at -O2 it did not unroll over the rows).
template <int R>
__attribute__((target("avx2,fma"))) void block_avx2(const float* a, int64_t k, const float* panel, const float* bias,
                                                     float* y, int64_t ldy, int64_t width) {
  static_assert(R >= 1 && R <= kMaxRows);
  const __m256 zero = _mm256_setzero_ps();
  RowAcc c0{zero, zero}, c1{zero, zero}, c2{zero, zero}, c3{zero, zero}, c4{zero, zero}, c5{zero, zero};
  for (int64_t i = 0; i < k; ++i) {
    const __m256 w0 = _mm256_loadu_ps(panel + i * kWidth), w1 = _mm256_loadu_ps(panel + i * kWidth + 8);
    row_step(c0, a + i, w0, w1);
    if constexpr (R > 1) row_step(c1, a + k + i, w0, w1);
    if constexpr (R > 2) row_step(c2, a + 2 * k + i, w0, w1);
    if constexpr (R > 3) row_step(c3, a + 3 * k + i, w0, w1);
    if constexpr (R > 4) row_step(c4, a + 4 * k + i, w0, w1);
    if constexpr (R > 5) row_step(c5, a + 5 * k + i, w0, w1);
  }
  row_store(c0, bias, y, width);
  if constexpr (R > 1) row_store(c1, bias, y + ldy, width);
  if constexpr (R > 2) row_store(c2, bias, y + 2 * ldy, width);
  if constexpr (R > 3) row_store(c3, bias, y + 3 * ldy, width);
  if constexpr (R > 4) row_store(c4, bias, y + 4 * ldy, width);
  if constexpr (R > 5) row_store(c5, bias, y + 5 * ldy, width);
}

#endif

// Set by a test to run the plain C++ loops on a CPU that has AVX2 (pf_panel_portable_only).
inline std::atomic<bool>& portable_only() {
  static std::atomic<bool> flag{false};
  return flag;
}

// Whether the AVX2+FMA loops run: the CPU has them and no test asked for the plain loops. The panel
// products and winograd_conv2d.cpp's transforms both follow it.
inline bool use_avx2() {
#if defined(__x86_64__)
  return have_avx2_fma() && !portable_only().load(std::memory_order_relaxed);
#else
  return false;
#endif
}

// R rows (1 to kMaxRows) of the product with one panel.
template <int R>
void rows_times_panel(const float* a, int64_t k, const float* panel, const float* bias, float* y, int64_t ldy,
                      int64_t width) {
#if defined(__x86_64__)
  if (use_avx2()) {
    block_avx2<R>(a, k, panel, bias, y, ldy, width);
    return;
  }
#endif
  block_portable<R>(a, k, panel, bias, y, ldy, width);
}

// y [M, N] = a [M, K] times panels [q0, q1) of a [K, N] matrix, plus `bias` [N] (may be null). Panel by
// panel, every row block with one panel before the next, so each panel is read from memory once and
// again from cache.
inline void multiply_panels(const float* a, int64_t m, int64_t k, const float* panels, int64_t n, const float* bias,
                            float* y, int64_t q0, int64_t q1) {
  for (int64_t q = q0; q < q1; ++q) {
    const int64_t c0 = q * kWidth, width = std::min(kWidth, n - c0);
    const float* panel = panels + q * k * kWidth;
    const float* b = bias ? bias + c0 : nullptr;
    int64_t r = 0;
    for (; r + kMaxRows <= m; r += kMaxRows) rows_times_panel<kMaxRows>(a + r * k, k, panel, b, y + r * n + c0, n, width);
    const float* ar = a + r * k;
    float* yr = y + r * n + c0;
    switch (m - r) {
      case 5: rows_times_panel<5>(ar, k, panel, b, yr, n, width); break;
      case 4: rows_times_panel<4>(ar, k, panel, b, yr, n, width); break;
      case 3: rows_times_panel<3>(ar, k, panel, b, yr, n, width); break;
      case 2: rows_times_panel<2>(ar, k, panel, b, yr, n, width); break;
      case 1: rows_times_panel<1>(ar, k, panel, b, yr, n, width); break;
      default: break;
    }
  }
}

// Weights of at least this many values are split by panels over libtorch's threads (OpenMP, with the
// wheel's own runtime): at batch 1 the product is the weight's bandwidth, and each core streams its share.
constexpr int64_t kSplitValues = 16 * 1024;

// Set by the benchmark to keep the products on the calling thread (pf_panel_one_core).
inline std::atomic<bool>& one_core() {
  static std::atomic<bool> flag{false};
  return flag;
}

// y [M, N] = a [M, K] times the panels of a [K, N] matrix, plus `bias` [N] (may be null). Each output
// is summed the same way however the panels are shared out.
inline void multiply(const float* a, int64_t m, int64_t k, const float* panels, int64_t n, const float* bias, float* y) {
  const int64_t p = (n + kWidth - 1) / kWidth;
  if (k * n < kSplitValues || one_core().load(std::memory_order_relaxed)) {
    multiply_panels(a, m, k, panels, n, bias, y, 0, p);
    return;
  }
  at::parallel_for(0, p, 1, [&](int64_t q0, int64_t q1) { multiply_panels(a, m, k, panels, n, bias, y, q0, q1); });
}
}  // namespace pf::panel
