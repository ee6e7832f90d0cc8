// Whether this CPU runs the shims' AVX2+FMA kernels (panel_matrix.h, fast_mish.h), F16C for the half
// panels (every CPU with AVX2 has it) and AVX-512F for the panels' widest block, checked once at run time; the builds for other architectures
// compile only the plain loops.
#pragma once

namespace pf {
#if defined(__x86_64__)
inline bool have_avx2_fma() {
  static const bool have = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  return have;
}

inline bool have_avx512f() {
  static const bool have = __builtin_cpu_supports("avx512f");
  return have;
}

inline bool have_f16c() {
  static const bool have = __builtin_cpu_supports("f16c");
  return have;
}
#endif
}  // namespace pf
