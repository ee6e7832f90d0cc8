// The panel product's row block with AVX-512 (panel_matrix.h): one 16-column panel row is one zmm
// register, and a block sums R rows times P neighbouring panels at once, R x P sums in registers. Each
// broadcast of an input value then feeds P FMAs: with one panel a block did one broadcast per FMA and ran
// at about a third of the FMA rate, far from the memory's bandwidth (on the test machine, an AMD EPYC
// Zen 5, the ResNet-18's last stage read its weights at about 10 GB/s where a plain read streams 30-40).
// P panels also give the short U-Net products (4-8 rows) P times as many independent sums to hide the
// FMA's latency. Each output is still one register
// summed over the inputs in order, so the sums are the one-panel block's and the AVX2 block's, bit for
// bit. Half-precision panels load their 16 weights with one vcvtph2ps from 32 bytes.
#pragma once
#include <ATen/ATen.h>

#include <algorithm>
#include <atomic>
#include <type_traits>

#if defined(__x86_64__)
#include <immintrin.h>

namespace pf::panel {
// At most this many rows in one block: R x P sums plus P weights and a broadcast fit the 32 zmm
// registers (P = 4 at 6 rows; P = 1 and 2 at 12).
constexpr int max_rows_avx512(int panels) { return panels >= 4 ? 6 : 12; }

__attribute__((target("avx512f"), always_inline)) inline __m512 load_row_avx512(const float* w) {
  return _mm512_loadu_ps(w);
}

__attribute__((target("avx512f"), always_inline)) inline __m512 load_row_avx512(const at::Half* w) {
  return _mm512_cvtph_ps(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(w)));
}

// y[r, 16 p + l] = bias[16 p + l] + sum_i a[r, i] panel_p[i, l] for R rows and P panels `stride` values
// apart; every panel but the last is 16 columns wide, the last `last_width` (<= 16). The sums are a
// fixed array of registers: GCC keeps them in registers once the loops over R and P unroll.
template <int R, int P, typename W>
__attribute__((target("avx512f"))) void block_avx512(const float* a, int64_t k, const W* panel, int64_t stride,
                                                      const float* bias, float* y, int64_t ldy, int64_t last_width) {
  static_assert(R >= 1 && R <= max_rows_avx512(P) && (P == 1 || P == 2 || P == 4));
  __m512 c[P][R];
#pragma GCC unroll 4
  for (int p = 0; p < P; ++p) {
#pragma GCC unroll 12
    for (int r = 0; r < R; ++r) c[p][r] = _mm512_setzero_ps();
  }
  for (int64_t i = 0; i < k; ++i) {
    __m512 w[P];
#pragma GCC unroll 4
    for (int p = 0; p < P; ++p) w[p] = load_row_avx512(panel + p * stride + i * 16);
#pragma GCC unroll 12
    for (int r = 0; r < R; ++r) {
      const __m512 av = _mm512_set1_ps(a[r * k + i]);
#pragma GCC unroll 4
      for (int p = 0; p < P; ++p) c[p][r] = _mm512_fmadd_ps(av, w[p], c[p][r]);
    }
  }
#pragma GCC unroll 4
  for (int p = 0; p < P; ++p) {
    const int64_t width = p == P - 1 ? last_width : 16;
    const __mmask16 mask = static_cast<__mmask16>((1u << width) - 1u);
    const __m512 b = bias ? _mm512_maskz_loadu_ps(mask, bias + p * 16) : _mm512_setzero_ps();
#pragma GCC unroll 12
    for (int r = 0; r < R; ++r) _mm512_mask_storeu_ps(y + r * ldy + p * 16, mask, _mm512_add_ps(c[p][r], b));
  }
}

// A block of `rows` (1 to R) rows times P panels, by the instance for exactly that many.
template <int R, int P, typename W>
void block_of_rows_avx512(int64_t rows, const float* a, int64_t k, const W* panel, int64_t stride, const float* b,
                          float* y, int64_t ldy, int64_t last_width) {
  if constexpr (R > 0) {
    if (rows == R) {
      block_avx512<R, P, W>(a, k, panel, stride, b, y, ldy, last_width);
    } else {
      block_of_rows_avx512<R - 1, P, W>(rows, a, k, panel, stride, b, y, ldy, last_width);
    }
  }
}

// All M rows times P panels, in blocks as even as the block's row limit allows (at 12 rows a block, 16
// rows as 8 + 8, not 12 + 4), so that no block is short of independent sums.
template <int P, typename W>
void rows_times_panels_avx512(const float* a, int64_t m, int64_t k, const W* panel, int64_t stride, const float* b,
                              float* y, int64_t n, int64_t last_width) {
  constexpr int64_t kMax = max_rows_avx512(P);
  const int64_t blocks = (m + kMax - 1) / kMax, per_block = blocks ? (m + blocks - 1) / blocks : 0;
  for (int64_t r = 0; r < m; r += per_block) {
    const int64_t rows = std::min(per_block, m - r);
    block_of_rows_avx512<kMax, P, W>(rows, a + r * k, k, panel, stride, b, y + r * n, n, last_width);
  }
}

// Whether the AVX-512 products sum several panels at once (the default) or one at a time, as before
// the groups (pf_panel_groups): the benchmark's A/B.
inline std::atomic<bool>& panel_groups() {
  static std::atomic<bool> on{true};
  return on;
}

// The panels [q0, q1) of a product with M rows (panel_matrix.h `multiply_panels`): in groups of four
// panels, then of two, then one at a time. In a probe of the 2-step chunk at LeRobot's size, four at every
// row count beat one, two for products of more than 6 rows, three, and six; the benchmark's A/B gives 1.13x over one panel at 2 threads
// and 1.30x at 1 (docs/benchmarks.md "Groups of panels in the AVX-512 block").
template <typename W>
void multiply_panels_avx512(const float* a, int64_t m, int64_t k, const W* panels, int64_t n, const float* bias,
                            float* y, int64_t q0, int64_t q1) {
  const int64_t stride = k * 16;
  const auto group = [&](auto panels_per_group, int64_t q) {
    constexpr int P = decltype(panels_per_group)::value;
    const int64_t c0 = q * 16, last_width = std::min<int64_t>(16, n - (c0 + 16 * (P - 1)));
    rows_times_panels_avx512<P, W>(a, m, k, panels + q * stride, stride, bias ? bias + c0 : nullptr, y + c0, n,
                                   last_width);
  };
  int64_t q = q0;
  if (panel_groups().load(std::memory_order_relaxed)) {
    for (; q + 4 <= q1; q += 4) group(std::integral_constant<int, 4>{}, q);
    for (; q + 2 <= q1; q += 2) group(std::integral_constant<int, 2>{}, q);
  }
  for (; q < q1; ++q) group(std::integral_constant<int, 1>{}, q);
}
}  // namespace pf::panel
#endif
