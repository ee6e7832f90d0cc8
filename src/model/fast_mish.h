// Mish in place over a contiguous float32 run, for the serving GroupNorm (serving_kernels.cpp). At batch 1
// a U-Net activation is 1-4 k values, where libtorch's mish_ pays its TensorIterator set-up and two
// transcendental functions (Sleef's log1p and tanh) per value. With e = exp(u), tanh(softplus(u)) =
// ((1 + e)^2 - 1) / ((1 + e)^2 + 1) = n / (n + 2) with n = e (e + 2), so Mish is u n / (n + 2): one exp.
// The exp is the Cephes single-precision one (range reduction by ln 2 in two parts, a degree-6
// polynomial), within 2 ulp of the exact value; u is capped at 20 first, where n / (n + 2) is 1 in
// float32. AVX2 and FMA where the CPU has them, libtorch's mish_ elsewhere.
#pragma once
#include <ATen/ATen.h>

#include <cstdint>

#include "cpu_features.h"
#if defined(__x86_64__)
#include <immintrin.h>
#endif

namespace pf::fast_mish {
#if defined(__x86_64__)
__attribute__((target("avx2,fma"))) inline __m256 exp8(__m256 x) {
  x = _mm256_max_ps(x, _mm256_set1_ps(-87.0f));
  const __m256 n = _mm256_round_ps(_mm256_mul_ps(x, _mm256_set1_ps(1.44269504088896341f)),
                                   _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
  __m256 r = _mm256_fnmadd_ps(n, _mm256_set1_ps(0.693359375f), x);
  r = _mm256_fnmadd_ps(n, _mm256_set1_ps(-2.12194440e-4f), r);
  __m256 p = _mm256_set1_ps(1.9875691500e-4f);
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.3981999507e-3f));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(8.3334519073e-3f));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(4.1665795894e-2f));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.6666665459e-1f));
  p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(5.0000001201e-1f));
  p = _mm256_fmadd_ps(p, _mm256_mul_ps(r, r), _mm256_add_ps(r, _mm256_set1_ps(1.0f)));
  const __m256i scale = _mm256_slli_epi32(_mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127)), 23);
  return _mm256_mul_ps(p, _mm256_castsi256_ps(scale));
}

__attribute__((target("avx2,fma"))) inline __m256 mish8(__m256 u) {
  const __m256 e = exp8(_mm256_min_ps(u, _mm256_set1_ps(20.0f)));
  const __m256 n = _mm256_mul_ps(e, _mm256_add_ps(e, _mm256_set1_ps(2.0f)));
  return _mm256_mul_ps(u, _mm256_div_ps(n, _mm256_add_ps(n, _mm256_set1_ps(2.0f))));
}

__attribute__((target("avx2,fma"))) inline void mish_avx2(float* y, int64_t count) {
  int64_t i = 0;
  for (; i + 8 <= count; i += 8) _mm256_storeu_ps(y + i, mish8(_mm256_loadu_ps(y + i)));
  if (i < count) {
    alignas(32) float tail[8] = {};
    for (int64_t j = i; j < count; ++j) tail[j - i] = y[j];
    _mm256_store_ps(tail, mish8(_mm256_load_ps(tail)));
    for (int64_t j = i; j < count; ++j) y[j] = tail[j - i];
  }
}
#endif

// Mish over `t`'s values in place; `t` contiguous float32.
inline void mish_inplace(at::Tensor& t) {
#if defined(__x86_64__)
  if (pf::have_avx2_fma()) {
    mish_avx2(t.data_ptr<float>(), t.numel());
    return;
  }
#endif
  at::mish_(t);
}
}  // namespace pf::fast_mish
