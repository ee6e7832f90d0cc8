// The vision encoder's 3 x 3, stride-1 serving convolutions by Winograd's minimal filtering F(2x2, 3x3)
// (Lavin and Gray, "Fast Algorithms for Convolutional Neural Networks", 2016), winograd_conv2d.rs. Each
// 2 x 2 block of outputs is A^T [(G g G^T) . (B^T d B)] A, with d its 4 x 4 input tile: the 16
// element-wise products, summed over the input channels, become 16 independent matrix products
// [tiles, C_in] x [C_in, C_out], 16 multiplications where a direct convolution does 36 (2.25x fewer).
// A direct convolution of the ResNet-18's first three stages already runs near this CPU's FMA peak, so
// fewer multiplications are what is left to gain there.
//   1. input transform: x [N, H, W, C_in] (channels-last) -> V [16, tiles, C_in], zeros outside the
//      image (padding 1);
//   2. 16 products V[e] x U[e], U[e] the [C_in, C_out] matrix of element e of the transformed weight, in
//      column panels (panel_matrix.h) -> M [16, tiles, C_out];
//   3. output transform: M -> y [N, H, W, C_out] (channels-last), plus the bias, the last row or column
//      of tiles cut at odd sizes.
// The transforms run along the channels (vectorised), compiled for AVX2+FMA and plain and picked at run
// time; tiles and products are shared out over libtorch's threads. Inference only. Errors become a
// message for Rust (tensor_ffi.h), never an exception across the boundary.
#include <ATen/ATen.h>
#include <ATen/Parallel.h>

#include <algorithm>
#include <vector>

#include "cpu_features.h"
#include "panel_matrix.h"
#include "tensor_ffi.h"

namespace {
using pf::guarded;

constexpr int64_t kElements = 16;      // a 4 x 4 tile's transformed values

// Eight channels as one value (GCC's vector extension: AVX registers in the AVX2 build, SSE pairs in
// the plain one), or one channel, for the transforms below. An explicit vector type, because GCC left
// `omp simd` loops over the tile's 4 x 4 local arrays scalar.
typedef float Lanes8 __attribute__((vector_size(32)));
typedef float Lanes8Unaligned __attribute__((vector_size(32), aligned(4)));

template <typename V>
__attribute__((always_inline)) inline V load(const float* p) {
  if constexpr (sizeof(V) == sizeof(float)) {
    return *p;
  } else {
    return *reinterpret_cast<const Lanes8Unaligned*>(p);
  }
}

template <typename V>
__attribute__((always_inline)) inline void store(float* p, V x) {
  if constexpr (sizeof(V) == sizeof(float)) {
    *p = x;
  } else {
    *reinterpret_cast<Lanes8Unaligned*>(p) = x;
  }
}

// Channels [i, i + lanes) of one tile: its 16 input rows d[r 4 + s] (a row of zeros outside the image)
// -> the 16 transformed rows v[r s] = (B^T d B)[r][s], at
// v + (r 4 + s) * stride.
template <typename V>
__attribute__((always_inline)) inline void input_tile_step(const float* const* d, int64_t i, float* v, int64_t stride) {
  V t[4][4];
  for (int s = 0; s < 4; ++s) {  // B^T d: rows d0 - d2, d1 + d2, d2 - d1, d1 - d3
    const V x0 = load<V>(d[0 * 4 + s] + i), x1 = load<V>(d[1 * 4 + s] + i);
    const V x2 = load<V>(d[2 * 4 + s] + i), x3 = load<V>(d[3 * 4 + s] + i);
    t[0][s] = x0 - x2;
    t[1][s] = x1 + x2;
    t[2][s] = x2 - x1;
    t[3][s] = x1 - x3;
  }
  for (int r = 0; r < 4; ++r) {  // (.) B: the same on the columns
    store<V>(v + (r * 4 + 0) * stride + i, t[r][0] - t[r][2]);
    store<V>(v + (r * 4 + 1) * stride + i, t[r][1] + t[r][2]);
    store<V>(v + (r * 4 + 2) * stride + i, t[r][2] - t[r][1]);
    store<V>(v + (r * 4 + 3) * stride + i, t[r][1] - t[r][3]);
  }
}

__attribute__((always_inline)) inline void input_tile_body(const float* const* d, int64_t c, float* v,
                                                           int64_t stride) {
  int64_t i = 0;
  for (; i + 8 <= c; i += 8) input_tile_step<Lanes8>(d, i, v, stride);
  for (; i < c; ++i) input_tile_step<float>(d, i, v, stride);
}

// Channels [i, i + lanes) of one tile's 16 product rows m[e] (at m + e * stride) -> its 2 x 2 outputs
// y[r 2 + s] = (A^T m A)[r][s] + bias, written to out[r 2 + s].
template <typename V>
__attribute__((always_inline)) inline void output_tile_step(const float* m, int64_t stride, const float* bias,
                                                            int64_t i, float* const* out) {
  V t[2][4];
  for (int s = 0; s < 4; ++s) {  // A^T m: rows m0 + m1 + m2, m1 - m2 - m3
    const V m0 = load<V>(m + (0 * 4 + s) * stride + i), m1 = load<V>(m + (1 * 4 + s) * stride + i);
    const V m2 = load<V>(m + (2 * 4 + s) * stride + i), m3 = load<V>(m + (3 * 4 + s) * stride + i);
    t[0][s] = m0 + m1 + m2;
    t[1][s] = m1 - m2 - m3;
  }
  const V b = bias ? load<V>(bias + i) : V{};
  for (int r = 0; r < 2; ++r) {
    store<V>(out[r * 2 + 0] + i, t[r][0] + t[r][1] + t[r][2] + b);
    store<V>(out[r * 2 + 1] + i, t[r][1] - t[r][2] - t[r][3] + b);
  }
}

__attribute__((always_inline)) inline void output_tile_body(const float* m, int64_t stride, const float* bias,
                                                            int64_t c, float* const* out) {
  int64_t i = 0;
  for (; i + 8 <= c; i += 8) output_tile_step<Lanes8>(m, stride, bias, i, out);
  for (; i < c; ++i) output_tile_step<float>(m, stride, bias, i, out);
}

__attribute__((target("avx2,fma"))) void input_tile_avx2(const float* const* d, int64_t c, float* v, int64_t stride) {
  input_tile_body(d, c, v, stride);
}
void input_tile_plain(const float* const* d, int64_t c, float* v, int64_t stride) { input_tile_body(d, c, v, stride); }

__attribute__((target("avx2,fma"))) void output_tile_avx2(const float* m, int64_t stride, const float* bias, int64_t c,
                                                          float* const* out) {
  output_tile_body(m, stride, bias, c, out);
}
void output_tile_plain(const float* m, int64_t stride, const float* bias, int64_t c, float* const* out) {
  output_tile_body(m, stride, bias, c, out);
}

bool use_avx2() {
#if defined(__x86_64__)
  return pf::have_avx2_fma() && !pf::panel::portable_only().load(std::memory_order_relaxed);
#else
  return false;
#endif
}

// The convolution's geometry: N images of H x W, C_in -> C_out channels, th x tw tiles of 2 x 2 outputs.
struct Shape {
  int64_t n, h, w, c_in, c_out, th, tw;
  int64_t tiles() const { return n * th * tw; }
  int64_t panels() const { return (c_out + pf::panel::kWidth - 1) / pf::panel::kWidth; }
};

// Where tile t sits: image, and its top-left output position.
struct Tile {
  int64_t img, y, x;
};
Tile tile_at(const Shape& g, int64_t t) { return {t / (g.th * g.tw), (t / g.tw) % g.th * 2, t % g.tw * 2}; }

// x [N, H, W, C_in] -> V [16, t1 - t0, C_in] for tiles [t0, t1).
void input_transform(const Shape& g, const float* x, int64_t t0, int64_t t1, float* v) {
  const std::vector<float> zeros(g.c_in, 0.0f);
  const bool avx2 = use_avx2();
  const float* d[kElements];
  for (int64_t t = t0; t < t1; ++t) {
    const Tile p = tile_at(g, t);
    for (int r = 0; r < 4; ++r) {
      for (int s = 0; s < 4; ++s) {
        const int64_t iy = p.y - 1 + r, ix = p.x - 1 + s;
        const bool inside = iy >= 0 && iy < g.h && ix >= 0 && ix < g.w;
        d[r * 4 + s] = inside ? x + ((p.img * g.h + iy) * g.w + ix) * g.c_in : zeros.data();
      }
    }
    (avx2 ? input_tile_avx2 : input_tile_plain)(d, g.c_in, v + (t - t0) * g.c_in, (t1 - t0) * g.c_in);
  }
}

// M[e] = V[e] U[e] for elements [e0, e1), over `rows` tiles.
void products(const Shape& g, const float* v, const float* u, int64_t rows, float* m, int64_t e0, int64_t e1) {
  for (int64_t e = e0; e < e1; ++e) {
    pf::panel::multiply_panels(v + e * rows * g.c_in, rows, g.c_in, u + e * g.panels() * g.c_in * pf::panel::kWidth,
                               g.c_out, nullptr, m + e * rows * g.c_out, 0, g.panels());
  }
}

// M [16, rows, C_out] of the tiles from `first` -> their outputs in y [N, H, W, C_out], plus `bias` (may
// be null), for M's tiles [r0, r1).
void output_transform(const Shape& g, const float* m, int64_t rows, int64_t first, const float* bias, int64_t r0,
                      int64_t r1, float* y) {
  const bool avx2 = use_avx2();
  std::vector<float> spill(g.c_out);  // where the outputs past an odd edge go
  float* out[4];
  for (int64_t r = r0; r < r1; ++r) {
    const Tile p = tile_at(g, first + r);
    for (int i = 0; i < 2; ++i) {
      for (int j = 0; j < 2; ++j) {
        const int64_t oy = p.y + i, ox = p.x + j;
        out[i * 2 + j] = oy < g.h && ox < g.w ? y + ((p.img * g.h + oy) * g.w + ox) * g.c_out : spill.data();
      }
    }
    (avx2 ? output_tile_avx2 : output_tile_plain)(m + r * g.c_out, rows * g.c_out, bias, g.c_out, out);
  }
}

// Tiles per block, so that a block's V and M (16 x tiles x (C_in + C_out) values) stay within this many
// bytes, in a core's share of the L2 cache, from one phase to the next.
constexpr int64_t kBlockBytes = 256 * 1024;

// The whole convolution, block by block: each block's three phases run on one thread, blocks shared
// out over libtorch's threads. With fewer than a microkernel's rows per block (the ResNet-18's third
// stage at two frames has 18 tiles), one block of all tiles, each phase shared out instead.
void convolve(const Shape& g, const float* x, const float* u, const float* bias, float* y) {
  const int64_t tiles = g.tiles(), threads = at::get_num_threads();
  const int64_t most = std::max<int64_t>(1, kBlockBytes / (kElements * (g.c_in + g.c_out) * 4));
  int64_t blocks = std::max((tiles + most - 1) / most, threads);
  blocks = (blocks + threads - 1) / threads * threads;
  const int64_t per_block = (tiles + blocks - 1) / blocks;
  if (per_block >= pf::panel::kMaxRows || threads == 1) {
    at::parallel_for(0, (tiles + per_block - 1) / per_block, 1, [&](int64_t b0, int64_t b1) {
      std::vector<float> v(kElements * per_block * g.c_in), m(kElements * per_block * g.c_out);
      for (int64_t b = b0; b < b1; ++b) {
        const int64_t t0 = b * per_block, t1 = std::min(tiles, t0 + per_block);
        input_transform(g, x, t0, t1, v.data());
        products(g, v.data(), u, t1 - t0, m.data(), 0, kElements);
        output_transform(g, m.data(), t1 - t0, t0, bias, 0, t1 - t0, y);
      }
    });
    return;
  }
  std::vector<float> v(kElements * tiles * g.c_in), m(kElements * tiles * g.c_out);
  input_transform(g, x, 0, tiles, v.data());  // few tiles: cheap next to the products
  at::parallel_for(0, kElements, 1, [&](int64_t e0, int64_t e1) { products(g, v.data(), u, tiles, m.data(), e0, e1); });
  at::parallel_for(0, tiles, 1, [&](int64_t r0, int64_t r1) { output_transform(g, m.data(), tiles, 0, bias, r0, r1, y); });
}
}  // namespace

// x [N, C_in, H, W] (made channels-last) -> [N, C_out, H, W] channels-last: the 3 x 3 convolution with
// stride 1 and padding 1 whose transformed weight `u` is [16, ceil(C_out / 16), C_in, 16] (element e's
// [C_in, C_out] matrix in panels, winograd_conv2d.rs), plus `bias` [C_out] (may be null).
extern "C" at::Tensor* pf_winograd_conv2d(const at::Tensor* input, const at::Tensor* u, const at::Tensor* bias,
                                          int64_t c_out) {
  return guarded([&] {
    pf::check_float_cpu(*input, "winograd conv2d input");
    TORCH_CHECK(input->dim() == 4, "winograd conv2d: the input must be images [N, C, H, W], got ", input->sizes());
    const at::Tensor x = input->contiguous(at::MemoryFormat::ChannelsLast);
    const int64_t h = x.size(2), w = x.size(3);
    const Shape g{x.size(0), h, w, x.size(1), c_out, (h + 1) / 2, (w + 1) / 2};
    TORCH_CHECK(u->dim() == 4 && u->size(0) == kElements && u->size(1) == g.panels() && u->size(2) == g.c_in &&
                    u->size(3) == pf::panel::kWidth && u->is_contiguous(),
                "winograd conv2d: the transformed weight ", u->sizes(), " does not hold 16 ", g.c_in, " x ", c_out,
                " matrices in panels; make it with winograd_conv2d.rs `transformed_weight`");
    TORCH_CHECK(!bias || (bias->numel() == c_out && bias->is_contiguous()), "winograd conv2d: the bias must be [",
                c_out, "]");
    at::Tensor out = at::empty({g.n, h, w, c_out}, x.options());
    convolve(g, x.data_ptr<float>(), u->data_ptr<float>(), bias ? bias->data_ptr<float>() : nullptr,
             out.data_ptr<float>());
    return out.permute({0, 3, 1, 2});  // [N, C_out, H, W] over the same channels-last memory
  });
}
