// A weight matrix kept in column panels for the serving products (serving_kernels.cpp), and the product
// of a few rows with it. At batch 1 a U-Net product has 4-16 rows, so each weight is read once per call:
// MKL's sgemm on an AMD EPYC took its generic path, repacking the whole weight on every call (2x the
// time of the arithmetic in perf), and its packed-B interface was no faster at these shapes. Here the
// weight [K, N] is laid out once as panels [ceil(N / 16), K, 16] (zero-padded), so a product streams
// each panel contiguously, keeping 16 columns of up to 6 rows in AVX2 registers (FMA), or 64 columns of
// up to 6 rows (32 of up to 12) in AVX-512 ones (panel_block_avx512.h), and falls back to the same loops in plain C++
// on a CPU without AVX2 and FMA. Large weights share their panels out over libtorch's threads. Inputs
// are contiguous float32; the panels are float32 or, for the vision encoder's largest weights, half
// precision (`pack_half`): at batch 1 the ResNet-18's last two stages read 42 MB of weights a frame, more
// than the test machine's 32 MiB L3, and halving the bytes saves more than the conversion to float32
// costs (F16C's or AVX-512's vcvtph2ps; the sums stay float32).
#pragma once
#include <ATen/ATen.h>
#include <ATen/Parallel.h>

#include <algorithm>
#include <atomic>
#include <cstring>

#include "cpu_features.h"
#include "panel_block_avx512.h"
#if defined(__x86_64__)
#include <immintrin.h>
#endif

namespace pf::panel {
constexpr int64_t kWidth = 16;
constexpr int kMaxRows = 6;

// rows [K, N] (float32) -> panels [ceil(N / 16), K, 16] of element type W (float or at::Half).
template <typename W>
at::Tensor pack_as(const at::Tensor& rows, at::ScalarType kind) {
  const int64_t k = rows.size(0), n = rows.size(1), p = (n + kWidth - 1) / kWidth;
  at::Tensor panels = at::zeros({p, k, kWidth}, rows.options().dtype(kind));
  const float* src = rows.data_ptr<float>();
  W* dst = panels.data_ptr<W>();
  for (int64_t q = 0; q < p; ++q) {
    const int64_t c0 = q * kWidth, width = std::min(kWidth, n - c0);
    for (int64_t i = 0; i < k; ++i) {
      std::copy(src + i * n + c0, src + i * n + c0 + width, dst + (q * k + i) * kWidth);
    }
  }
  return panels;
}

inline at::Tensor pack(const at::Tensor& rows) { return pack_as<float>(rows, at::kFloat); }

// The same panels in half precision (round to nearest even; beyond 65504 in magnitude, infinity).
inline at::Tensor pack_half(const at::Tensor& rows) { return pack_as<at::Half>(rows, at::kHalf); }

// y[r, c0 + l] = bias[c0 + l] + sum_i a[r, i] panel[i, l] for R rows and the panel's `width` columns.
template <int R, typename W>
void block_portable(const float* a, int64_t k, const W* panel, const float* bias, float* y, int64_t ldy,
                    int64_t width) {
  float acc[R][kWidth] = {};
  for (int64_t i = 0; i < k; ++i) {
    const W* w = panel + i * kWidth;
    for (int r = 0; r < R; ++r) {
      const float av = a[r * k + i];
      for (int64_t l = 0; l < kWidth; ++l) acc[r][l] += av * static_cast<float>(w[l]);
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

// Panel row i's 16 weights as float32, from float32 or from half precision.
__attribute__((target("avx2,fma,f16c"), always_inline)) inline void load_row(const float* w, __m256& w0, __m256& w1) {
  w0 = _mm256_loadu_ps(w);
  w1 = _mm256_loadu_ps(w + 8);
}

__attribute__((target("avx2,fma,f16c"), always_inline)) inline void load_row(const at::Half* w, __m256& w0,
                                                                             __m256& w1) {
  const __m256i h = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(w));
  w0 = _mm256_cvtph_ps(_mm256_castsi256_si128(h));
  w1 = _mm256_cvtph_ps(_mm256_extracti128_si256(h, 1));
}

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
// The float32 instance emits no F16C instruction; `use_avx2` requires F16C for both all the same.
template <int R, typename W>
__attribute__((target("avx2,fma,f16c"))) void block_avx2(const float* a, int64_t k, const W* panel,
                                                          const float* bias, float* y, int64_t ldy, int64_t width) {
  static_assert(R >= 1 && R <= kMaxRows);
  const __m256 zero = _mm256_setzero_ps();
  RowAcc c0{zero, zero}, c1{zero, zero}, c2{zero, zero}, c3{zero, zero}, c4{zero, zero}, c5{zero, zero};
  for (int64_t i = 0; i < k; ++i) {
    __m256 w0, w1;
    load_row(panel + i * kWidth, w0, w1);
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

// The widest instructions the products may use (pf_panel_instructions_at_most): the tests' ceiling, so
// each path is held to libtorch's on a CPU that has them all, and the benchmark's A/B.
enum class Isa : int { kPlain = 0, kAvx2 = 1, kAvx512 = 2 };

inline std::atomic<int>& isa_ceiling() {
  static std::atomic<int> ceiling{static_cast<int>(Isa::kAvx512)};
  return ceiling;
}

inline bool allowed(Isa isa) { return isa_ceiling().load(std::memory_order_relaxed) >= static_cast<int>(isa); }

// Whether the AVX2+FMA loops run: the CPU has them (and F16C, for the half panels) and no test capped
// the products below them. The panel products and winograd_conv2d.cpp's transforms both follow it.
inline bool use_avx2() {
#if defined(__x86_64__)
  return have_avx2_fma() && have_f16c() && allowed(Isa::kAvx2);
#else
  return false;
#endif
}

// Whether the AVX-512 block runs (the CPU has AVX-512F and no test capped the products below it).
inline bool use_avx512() {
#if defined(__x86_64__)
  return have_avx512f() && allowed(Isa::kAvx512);
#else
  return false;
#endif
}

// A row block's loops for R = 1 to Max rows, one instance per R; `Block<R, W>::run` computes R rows.
template <int R, typename W>
struct PlainBlock {
  static void run(const float* a, int64_t k, const W* p, const float* b, float* y, int64_t ldy, int64_t width) {
    block_portable<R, W>(a, k, p, b, y, ldy, width);
  }
};

#if defined(__x86_64__)
template <int R, typename W>
struct Avx2Block {
  static void run(const float* a, int64_t k, const W* p, const float* b, float* y, int64_t ldy, int64_t width) {
    block_avx2<R, W>(a, k, p, b, y, ldy, width);
  }
};
#endif

// The last `rows` (< R + 1) rows of a panel's product, by the block for exactly that many.
template <template <int, typename> class Block, int R, typename W>
void tail_rows(int64_t rows, const float* a, int64_t k, const W* p, const float* b, float* y, int64_t ldy,
               int64_t width) {
  if constexpr (R > 0) {
    if (rows == R) {
      Block<R, W>::run(a, k, p, b, y, ldy, width);
    } else {
      tail_rows<Block, R - 1, W>(rows, a, k, p, b, y, ldy, width);
    }
  }
}

// All M rows of the product with one panel, in blocks of Max rows and then the rest.
template <template <int, typename> class Block, int Max, typename W>
void rows_times_panel(const float* a, int64_t m, int64_t k, const W* panel, const float* b, float* y, int64_t n,
                      int64_t width) {
  int64_t r = 0;
  for (; r + Max <= m; r += Max) Block<Max, W>::run(a + r * k, k, panel, b, y + r * n, n, width);
  tail_rows<Block, Max - 1, W>(m - r, a + r * k, k, panel, b, y + r * n, n, width);
}

// y [M, N] = a [M, K] times panels [q0, q1) of a [K, N] matrix, plus `bias` [N] (may be null). Panel by
// panel (AVX-512: by groups of panels), every row block with one panel before the next, so each panel
// is read from memory once and again from cache.
template <typename W>
void multiply_panels(const float* a, int64_t m, int64_t k, const W* panels, int64_t n, const float* bias, float* y,
                     int64_t q0, int64_t q1) {
#if defined(__x86_64__)
  if (use_avx512()) {
    multiply_panels_avx512(a, m, k, panels, n, bias, y, q0, q1);
    return;
  }
#endif
  const bool avx2 = use_avx2();
  for (int64_t q = q0; q < q1; ++q) {
    const int64_t c0 = q * kWidth, width = std::min(kWidth, n - c0);
    const W* panel = panels + q * k * kWidth;
    const float* b = bias ? bias + c0 : nullptr;
#if defined(__x86_64__)
    if (avx2) {
      rows_times_panel<Avx2Block, kMaxRows>(a, m, k, panel, b, y + c0, n, width);
      continue;
    }
#endif
    rows_times_panel<PlainBlock, kMaxRows>(a, m, k, panel, b, y + c0, n, width);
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
template <typename W>
void multiply(const float* a, int64_t m, int64_t k, const W* panels, int64_t n, const float* bias, float* y) {
  const int64_t p = (n + kWidth - 1) / kWidth;
  if (k * n < kSplitValues || one_core().load(std::memory_order_relaxed)) {
    multiply_panels(a, m, k, panels, n, bias, y, 0, p);
    return;
  }
  at::parallel_for(0, p, 1, [&](int64_t q0, int64_t q1) { multiply_panels(a, m, k, panels, n, bias, y, q0, q1); });
}
}  // namespace pf::panel
