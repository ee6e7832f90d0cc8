// Mish in place over a contiguous float32 run, for the serving GroupNorm (serving_kernels.cpp). At batch 1
// a U-Net activation is 1-4 k values, where libtorch's mish_ pays its TensorIterator set-up and two
// transcendental functions (Sleef's log1p and tanh) per value. With e = exp(u), tanh(softplus(u)) =
// ((1 + e)^2 - 1) / ((1 + e)^2 + 1) = n / (n + 2) with n = e (e + 2), so Mish is u n / (n + 2): one exp.
// The exp is the Cephes single-precision one (range reduction by ln 2 in two parts, a degree-6
// polynomial), within 2 ulp of the exact value; u is capped at 20 first, where n / (n + 2) is 1 in
// float32. AVX2 and FMA where the CPU has them, libtorch's mish_ elsewhere. Training's GroupNorm + Mish
// (training_kernels.cpp) takes Mish and its derivative from here too: the derivative t + u (1 - t^2)
// sigmoid(u), t = tanh(softplus(u)), comes from the same exp, with sigmoid(u) = e / (1 + e) and
// 1 - t^2 = 2 / (n + 2) (1 + t), where libtorch's mish_backward pays Sleef's log1p and tanh again.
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

// grad x Mish'(u): t + u (1 - t^2) sigmoid(u), as above.
__attribute__((target("avx2,fma"))) inline __m256 mish_grad8(__m256 g, __m256 u) {
  const __m256 one = _mm256_set1_ps(1.0f), two = _mm256_set1_ps(2.0f);
  const __m256 e = exp8(_mm256_min_ps(u, _mm256_set1_ps(20.0f)));
  const __m256 n = _mm256_mul_ps(e, _mm256_add_ps(e, two));
  const __m256 inv = _mm256_div_ps(one, _mm256_add_ps(n, two));
  const __m256 t = _mm256_mul_ps(n, inv);
  const __m256 one_minus_t2 = _mm256_mul_ps(_mm256_mul_ps(two, inv), _mm256_add_ps(one, t));
  const __m256 sigmoid = _mm256_div_ps(e, _mm256_add_ps(one, e));
  return _mm256_mul_ps(g, _mm256_fmadd_ps(_mm256_mul_ps(u, one_minus_t2), sigmoid, t));
}

// out = grad x Mish'(u) over `count` values, 8 at a time, the tail through a padded block.
__attribute__((target("avx2,fma"))) inline void mish_backward_avx2(const float* grad, const float* u, float* out,
                                                                   int64_t count) {
  int64_t i = 0;
  for (; i + 8 <= count; i += 8) _mm256_storeu_ps(out + i, mish_grad8(_mm256_loadu_ps(grad + i), _mm256_loadu_ps(u + i)));
  if (i < count) {
    alignas(32) float g[8] = {}, v[8] = {}, o[8];
    for (int64_t j = i; j < count; ++j) g[j - i] = grad[j], v[j - i] = u[j];
    _mm256_store_ps(o, mish_grad8(_mm256_load_ps(g), _mm256_load_ps(v)));
    for (int64_t j = i; j < count; ++j) out[j] = o[j - i];
  }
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

// Mish(u) as a new tensor; `u` contiguous float32.
inline at::Tensor mish(const at::Tensor& u) {
  at::Tensor y = u.clone();
  mish_inplace(y);
  return y;
}

// grad x Mish'(u), libtorch's mish_backward; both contiguous float32 of one shape.
inline at::Tensor mish_backward(const at::Tensor& grad, const at::Tensor& u) {
#if defined(__x86_64__)
  if (pf::have_avx2_fma()) {
    at::Tensor out = at::empty_like(u);
    mish_backward_avx2(grad.data_ptr<float>(), u.data_ptr<float>(), out.data_ptr<float>(), u.numel());
    return out;
  }
#endif
  return at::mish_backward(grad, u);
}
}  // namespace pf::fast_mish
