// The panel product's row block with AVX-512 (panel_matrix.h): one 16-column panel row is one zmm
// register, so a block keeps up to 12 rows' sums in 12 registers, twice the AVX2 block's 6, and each
// FMA does 16 columns. On an AMD EPYC (Zen 5, full-width AVX-512) the ResNet-18's last two stages took
// 1.8 ms against 3.3 ms for the AVX2 block, and 1.1-1.3 ms from half-precision panels, whose 16 weights
// are one vcvtph2ps from 32 bytes.
#pragma once
#include <ATen/ATen.h>

#if defined(__x86_64__)
#include <immintrin.h>

namespace pf::panel {
constexpr int kMaxRowsAvx512 = 12;

__attribute__((target("avx512f"), always_inline)) inline __m512 load_row_avx512(const float* w) {
  return _mm512_loadu_ps(w);
}

__attribute__((target("avx512f"), always_inline)) inline __m512 load_row_avx512(const at::Half* w) {
  return _mm512_cvtph_ps(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(w)));
}

// y[r, l] = bias[l] + sum_i a[r, i] panel[i, l] for R rows and the panel's `width` (<= 16) columns.
// The sums are a fixed array of registers: GCC keeps them in registers once the loops over R unroll.
template <int R, typename W>
__attribute__((target("avx512f"))) void block_avx512(const float* a, int64_t k, const W* panel, const float* bias,
                                                      float* y, int64_t ldy, int64_t width) {
  static_assert(R >= 1 && R <= kMaxRowsAvx512);
  __m512 c[R];
#pragma GCC unroll 12
  for (int r = 0; r < R; ++r) c[r] = _mm512_setzero_ps();
  for (int64_t i = 0; i < k; ++i) {
    const __m512 w = load_row_avx512(panel + i * 16);
#pragma GCC unroll 12
    for (int r = 0; r < R; ++r) c[r] = _mm512_fmadd_ps(_mm512_set1_ps(a[r * k + i]), w, c[r]);
  }
  const __mmask16 mask = static_cast<__mmask16>((1u << width) - 1u);
  const __m512 b = bias ? _mm512_maskz_loadu_ps(mask, bias) : _mm512_setzero_ps();
#pragma GCC unroll 12
  for (int r = 0; r < R; ++r) _mm512_mask_storeu_ps(y + r * ldy, mask, _mm512_add_ps(c[r], b));
}
}  // namespace pf::panel
#endif
