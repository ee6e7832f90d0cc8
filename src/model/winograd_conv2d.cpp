// The vision encoder's 3 x 3, stride-1 serving convolutions by Winograd's minimal filtering F(m x m, 3 x 3)
// (Lavin and Gray, "Fast Algorithms for Convolutional Neural Networks", 2016), winograd_conv2d.rs, with
// output tiles of m = 2 or 4. Each m x m block of outputs is A^T [(G g G^T) . (B^T d B)] A, with d its
// (m + 2) x (m + 2) input tile: the E = (m + 2)^2 element-wise products, summed over the input channels,
// become E independent matrix products [tiles, C_in] x [C_in, C_out]. Per output and input channel that
// is 4 multiplications (m = 2) or 2.25 (m = 4) where a direct convolution does 9. A direct convolution
// of the ResNet-18's first three stages already runs near this CPU's FMA peak, so fewer multiplications
// are what is left to gain there. m = 4 rounds more (about 2e-6 of the outputs' scale against 2e-7).
//   1. input transform: x [N, H, W, C_in] (channels-last) -> V [E, tiles, C_in], zeros outside the
//      image (padding 1);
//   2. E products V[e] x U[e], U[e] the [C_in, C_out] matrix of element e of the transformed weight, in
//      column panels (panel_matrix.h) -> M [E, tiles, C_out];
//   3. output transform: M -> y [N, H, W, C_out] (channels-last), plus the bias, the last row or column
//      of tiles cut where m does not divide the size.
// The transforms run along the channels (vectorised), compiled for AVX2+FMA and plain and picked at run
// time; blocks of tiles, or the products, are shared out over libtorch's threads. Inference only. Errors
// become a message for Rust (tensor_ffi.h), never an exception across the boundary.
#include <ATen/ATen.h>
#include <ATen/Parallel.h>

#include <algorithm>
#include <vector>

#include "cpu_features.h"
#include "panel_matrix.h"
#include "tensor_ffi.h"

namespace {
using pf::guarded;

// Eight channels as one value (GCC's vector extension: AVX registers in the AVX2 build, SSE pairs in
// the plain one), or one channel, for the transforms below. An explicit vector type, because GCC left
// `omp simd` loops over a tile's local arrays scalar.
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

// The one-dimensional transforms of F(m, 3): B^T on m + 2 inputs, A^T on m + 2 products -> m outputs.
// The 2-D ones apply them to the columns, then to the rows. (G, for the weight, is in winograd_conv2d.rs.)
template <int M>
struct Transform;

template <>
struct Transform<2> {
  template <typename V>
  __attribute__((always_inline)) static void input(const V* x, V* t) {
    t[0] = x[0] - x[2];
    t[1] = x[1] + x[2];
    t[2] = x[2] - x[1];
    t[3] = x[1] - x[3];
  }
  template <typename V>
  __attribute__((always_inline)) static void output(const V* m, V* y) {
    y[0] = m[0] + m[1] + m[2];
    y[1] = m[1] - m[2] - m[3];
  }
};

template <>
struct Transform<4> {
  template <typename V>
  __attribute__((always_inline)) static void input(const V* x, V* t) {
    const V four = V{} + 4.0f, five = V{} + 5.0f, two = V{} + 2.0f;
    t[0] = four * x[0] - five * x[2] + x[4];
    t[1] = x[3] + x[4] - four * (x[1] + x[2]);
    t[2] = x[4] - x[3] + four * (x[1] - x[2]);
    t[3] = x[4] - x[2] + two * (x[3] - x[1]);
    t[4] = x[4] - x[2] + two * (x[1] - x[3]);
    t[5] = four * x[1] - five * x[3] + x[5];
  }
  template <typename V>
  __attribute__((always_inline)) static void output(const V* m, V* y) {
    const V two = V{} + 2.0f, four = V{} + 4.0f, eight = V{} + 8.0f;
    const V a = m[1] + m[2], b = m[1] - m[2], c = m[3] + m[4], d = m[3] - m[4];
    y[0] = m[0] + a + c;
    y[1] = b + two * d;
    y[2] = a + four * c;
    y[3] = b + eight * d + m[5];
  }
};

// Channels [i, i + lanes) of one tile: its input rows d[r T + s] (T = m + 2; a row of zeros outside the
// image) -> its E transformed rows v[r T + s] = (B^T d B)[r][s], at v + (r T + s) * stride.
template <int M, typename V>
__attribute__((always_inline)) inline void input_tile_step(const float* const* d, int64_t i, float* v, int64_t stride) {
  constexpr int T = M + 2;
  V col[T][T];  // col[r][s] = (B^T d)[r][s]
  for (int s = 0; s < T; ++s) {
    V x[T], t[T];
    for (int r = 0; r < T; ++r) x[r] = load<V>(d[r * T + s] + i);
    Transform<M>::input(x, t);
    for (int r = 0; r < T; ++r) col[r][s] = t[r];
  }
  for (int r = 0; r < T; ++r) {
    V t[T];
    Transform<M>::input(col[r], t);
    for (int s = 0; s < T; ++s) store<V>(v + (r * T + s) * stride + i, t[s]);
  }
}

// Channels [i, i + lanes) of one tile's E product rows m[e] (at m + e * stride) -> its m x m outputs
// y[r m + s] = (A^T m A)[r][s] + bias, written to out[r m + s].
template <int M, typename V>
__attribute__((always_inline)) inline void output_tile_step(const float* m, int64_t stride, const float* bias,
                                                            int64_t i, float* const* out) {
  constexpr int T = M + 2;
  V col[M][T];  // col[r][s] = (A^T m)[r][s]
  for (int s = 0; s < T; ++s) {
    V x[T], y[M];
    for (int r = 0; r < T; ++r) x[r] = load<V>(m + (r * T + s) * stride + i);
    Transform<M>::output(x, y);
    for (int r = 0; r < M; ++r) col[r][s] = y[r];
  }
  const V b = bias ? load<V>(bias + i) : V{};
  for (int r = 0; r < M; ++r) {
    V y[M];
    Transform<M>::output(col[r], y);
    for (int s = 0; s < M; ++s) store<V>(out[r * M + s] + i, y[s] + b);
  }
}

template <int M>
__attribute__((always_inline)) inline void input_tile_body(const float* const* d, int64_t c, float* v,
                                                           int64_t stride) {
  int64_t i = 0;
  for (; i + 8 <= c; i += 8) input_tile_step<M, Lanes8>(d, i, v, stride);
  for (; i < c; ++i) input_tile_step<M, float>(d, i, v, stride);
}

template <int M>
__attribute__((always_inline)) inline void output_tile_body(const float* m, int64_t stride, const float* bias,
                                                            int64_t c, float* const* out) {
  int64_t i = 0;
  for (; i + 8 <= c; i += 8) output_tile_step<M, Lanes8>(m, stride, bias, i, out);
  for (; i < c; ++i) output_tile_step<M, float>(m, stride, bias, i, out);
}

template <int M>
__attribute__((target("avx2,fma"))) void input_tile_avx2(const float* const* d, int64_t c, float* v, int64_t stride) {
  input_tile_body<M>(d, c, v, stride);
}
template <int M>
void input_tile_plain(const float* const* d, int64_t c, float* v, int64_t stride) {
  input_tile_body<M>(d, c, v, stride);
}
template <int M>
__attribute__((target("avx2,fma"))) void output_tile_avx2(const float* m, int64_t stride, const float* bias, int64_t c,
                                                          float* const* out) {
  output_tile_body<M>(m, stride, bias, c, out);
}
template <int M>
void output_tile_plain(const float* m, int64_t stride, const float* bias, int64_t c, float* const* out) {
  output_tile_body<M>(m, stride, bias, c, out);
}

using pf::panel::use_avx2;

// The convolution's geometry: N images of H x W, C_in -> C_out channels, th x tw tiles of M x M outputs.
template <int M>
struct Shape {
  static constexpr int kTile = M + 2;
  static constexpr int64_t kElements = kTile * kTile;
  int64_t n, h, w, c_in, c_out, th, tw;
  int64_t tiles() const { return n * th * tw; }
  int64_t panels() const { return (c_out + pf::panel::kWidth - 1) / pf::panel::kWidth; }
};

// Where tile t sits: image, and its top-left output position.
struct Tile {
  int64_t img, y, x;
};
template <int M>
Tile tile_at(const Shape<M>& g, int64_t t) {
  return {t / (g.th * g.tw), (t / g.tw) % g.th * M, t % g.tw * M};
}

// x [N, H, W, C_in] -> V [E, t1 - t0, C_in] for tiles [t0, t1).
template <int M>
void input_transform(const Shape<M>& g, const float* x, int64_t t0, int64_t t1, float* v) {
  constexpr int T = Shape<M>::kTile;
  const std::vector<float> zeros(g.c_in, 0.0f);
  const auto tile = use_avx2() ? input_tile_avx2<M> : input_tile_plain<M>;
  const float* d[Shape<M>::kElements];
  for (int64_t t = t0; t < t1; ++t) {
    const Tile p = tile_at(g, t);
    for (int r = 0; r < T; ++r) {
      for (int s = 0; s < T; ++s) {
        const int64_t iy = p.y - 1 + r, ix = p.x - 1 + s;
        const bool inside = iy >= 0 && iy < g.h && ix >= 0 && ix < g.w;
        d[r * T + s] = inside ? x + ((p.img * g.h + iy) * g.w + ix) * g.c_in : zeros.data();
      }
    }
    tile(d, g.c_in, v + (t - t0) * g.c_in, (t1 - t0) * g.c_in);
  }
}

// M[e] = V[e] U[e] for elements [e0, e1), over `rows` tiles.
template <int M>
void products(const Shape<M>& g, const float* v, const float* u, int64_t rows, float* m, int64_t e0, int64_t e1) {
  for (int64_t e = e0; e < e1; ++e) {
    pf::panel::multiply_panels(v + e * rows * g.c_in, rows, g.c_in, u + e * g.panels() * g.c_in * pf::panel::kWidth,
                               g.c_out, nullptr, m + e * rows * g.c_out, 0, g.panels());
  }
}

// M [E, rows, C_out] of the tiles from `first` -> their outputs in y [N, H, W, C_out], plus `bias` (may
// be null), for M's tiles [r0, r1).
template <int M>
void output_transform(const Shape<M>& g, const float* m, int64_t rows, int64_t first, const float* bias, int64_t r0,
                      int64_t r1, float* y) {
  const auto tile = use_avx2() ? output_tile_avx2<M> : output_tile_plain<M>;
  std::vector<float> spill(g.c_out);  // where the outputs past the image's edge go
  float* out[M * M];
  for (int64_t r = r0; r < r1; ++r) {
    const Tile p = tile_at(g, first + r);
    for (int i = 0; i < M; ++i) {
      for (int j = 0; j < M; ++j) {
        const int64_t oy = p.y + i, ox = p.x + j;
        out[i * M + j] = oy < g.h && ox < g.w ? y + ((p.img * g.h + oy) * g.w + ox) * g.c_out : spill.data();
      }
    }
    tile(m + r * g.c_out, rows * g.c_out, bias, g.c_out, out);
  }
}

// Tiles per block, so that a block's V and M (E x tiles x (C_in + C_out) values) stay within this many
// bytes, in a core's share of the L2 cache, from one phase to the next.
constexpr int64_t kBlockBytes = 256 * 1024;

// The whole convolution, block by block: each block's three phases run on one thread, blocks shared
// out over libtorch's threads. With fewer than a microkernel's rows per block (the ResNet-18's third
// stage at two frames has 18 tiles of 2 x 2), one block of all tiles, each phase shared out instead.
template <int M>
void convolve(const Shape<M>& g, const float* x, const float* u, const float* bias, float* y) {
  constexpr int64_t E = Shape<M>::kElements;
  const int64_t tiles = g.tiles(), threads = at::get_num_threads();
  const int64_t most = std::max<int64_t>(1, kBlockBytes / (E * (g.c_in + g.c_out) * 4));
  int64_t blocks = std::max((tiles + most - 1) / most, threads);
  blocks = (blocks + threads - 1) / threads * threads;
  const int64_t per_block = (tiles + blocks - 1) / blocks;
  if (per_block >= pf::panel::kMaxRows || threads == 1) {
    at::parallel_for(0, (tiles + per_block - 1) / per_block, 1, [&](int64_t b0, int64_t b1) {
      std::vector<float> v(E * per_block * g.c_in), m(E * per_block * g.c_out);
      for (int64_t b = b0; b < b1; ++b) {
        const int64_t t0 = b * per_block, t1 = std::min(tiles, t0 + per_block);
        input_transform(g, x, t0, t1, v.data());
        products(g, v.data(), u, t1 - t0, m.data(), 0, E);
        output_transform(g, m.data(), t1 - t0, t0, bias, 0, t1 - t0, y);
      }
    });
    return;
  }
  std::vector<float> v(E * tiles * g.c_in), m(E * tiles * g.c_out);
  input_transform(g, x, 0, tiles, v.data());  // few tiles: cheap next to the products
  at::parallel_for(0, E, 1, [&](int64_t e0, int64_t e1) { products(g, v.data(), u, tiles, m.data(), e0, e1); });
  at::parallel_for(0, tiles, 1, [&](int64_t r0, int64_t r1) { output_transform(g, m.data(), tiles, 0, bias, r0, r1, y); });
}

template <int M>
void run(const at::Tensor& x, const at::Tensor& u, const float* bias, int64_t c_out, float* y) {
  const int64_t h = x.size(2), w = x.size(3);
  const Shape<M> g{x.size(0), h, w, x.size(1), c_out, (h + M - 1) / M, (w + M - 1) / M};
  TORCH_CHECK(u.size(1) == g.panels() && u.size(2) == g.c_in,
              "winograd conv2d: the transformed weight ", u.sizes(), " does not hold ", u.size(0), " ", g.c_in, " x ",
              c_out, " matrices in panels; make it with winograd_conv2d.rs `transformed_weight`");
  convolve(g, x.data_ptr<float>(), u.data_ptr<float>(), bias, y);
}
}  // namespace

// x [N, C_in, H, W] (made channels-last) -> [N, C_out, H, W] channels-last: the 3 x 3 convolution with
// stride 1 and padding 1 whose transformed weight `u` is [E, ceil(C_out / 16), C_in, 16] (element e's
// [C_in, C_out] matrix in panels, winograd_conv2d.rs; E = 16 for tiles of 2 x 2 outputs, 36 for 4 x 4),
// plus `bias` [C_out] (may be null).
extern "C" at::Tensor* pf_winograd_conv2d(const at::Tensor* input, const at::Tensor* u, const at::Tensor* bias,
                                          int64_t c_out) {
  return guarded([&] {
    pf::check_float_cpu(*input, "winograd conv2d input");
    TORCH_CHECK(input->dim() == 4 && input->size(2) > 0 && input->size(3) > 0,
                "winograd conv2d: the input must be images [N, C, H, W] of at least one pixel, got ", input->sizes());
    TORCH_CHECK(u->dim() == 4 && (u->size(0) == 16 || u->size(0) == 36) && u->size(3) == pf::panel::kWidth &&
                    u->is_contiguous(),
                "winograd conv2d: the transformed weight ", u->sizes(),
                " is not [16 or 36, panels, C_in, 16]; make it with winograd_conv2d.rs `transformed_weight`");
    TORCH_CHECK(!bias || (bias->numel() == c_out && bias->is_contiguous()), "winograd conv2d: the bias must be [",
                c_out, "]");
    const at::Tensor x = input->contiguous(at::MemoryFormat::ChannelsLast);
    at::Tensor out = at::empty({x.size(0), x.size(2), x.size(3), c_out}, x.options());
    const float* b = bias ? bias->data_ptr<float>() : nullptr;
    (u->size(0) == 16 ? run<2> : run<4>)(x, *u, b, c_out, out.data_ptr<float>());
    return out.permute({0, 3, 1, 2});  // [N, C_out, H, W] over the same channels-last memory
  });
}
