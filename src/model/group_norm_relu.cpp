// GroupNorm over channels-last images, then an optional residual add and ReLU (group_norm_relu.rs): the
// vision encoder's normalisations as one pass forward and two backward, an autograd node for training
// and a bare pass for serving. A channels-last [N, C, H, W] tensor is [N, H W, C] in memory, so each
// image is P = H W rows of C channels and every loop runs along the channels, vectorised.
// Why: on channels-last activations oneDNN's convolutions skip the reorders that cost a third of the
// small encoder's training time in NCHW, but libtorch's channels-last GroupNorm and ReLU backward then
// took 3x their NCHW time (docs/benchmarks.md "The vision encoder channels-last").
// Errors become a message for Rust (tensor_ffi.h), never an exception across the boundary.
#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <torch/csrc/autograd/custom_function.h>

#include <cmath>
#include <limits>
#include <vector>

#include "cpu_features.h"
#include "tensor_ffi.h"

namespace {
using pf::check_float_cpu;
using pf::guarded;
using torch::autograd::AutogradContext;
using torch::autograd::Function;
using torch::autograd::variable_list;

// What every image shares: C channels in `groups` groups, the affine parameters, and the activation.
struct Norm {
  int64_t p, c, groups;
  const float *gamma, *beta;
  double eps;
  // ReLU is max(v, floor): 0 with ReLU, -inf (no change) without.
  float floor;
};

// One image's forward: y = max((x - mean) rstd gamma + beta [+ residual], floor), with each (group)'s
// mean and 1 / std written to mean_g, rstd_g. Sums are taken in double, per channel, then per group.
__attribute__((always_inline)) inline void forward_body(const Norm& k, const float* x, const float* residual,
                                                         float* y, float* mean_g, float* rstd_g) {
  std::vector<double> sum(k.c, 0.0), squares(k.c, 0.0);
  for (int64_t i = 0; i < k.p; ++i) {
    const float* row = x + i * k.c;
#pragma omp simd
    for (int64_t ch = 0; ch < k.c; ++ch) {
      sum[ch] += row[ch];
      squares[ch] += static_cast<double>(row[ch]) * row[ch];
    }
  }
  const int64_t width = k.c / k.groups;
  const double count = static_cast<double>(k.p * width);
  std::vector<float> scale(k.c), shift(k.c);
  for (int64_t g = 0; g < k.groups; ++g) {
    double s = 0.0, q = 0.0;
    for (int64_t ch = g * width; ch < (g + 1) * width; ++ch) {
      s += sum[ch];
      q += squares[ch];
    }
    const double mu = s / count, var = std::max(q / count - mu * mu, 0.0);
    const float r = static_cast<float>(1.0 / std::sqrt(var + k.eps)), m = static_cast<float>(mu);
    mean_g[g] = m;
    rstd_g[g] = r;
    for (int64_t ch = g * width; ch < (g + 1) * width; ++ch) {
      scale[ch] = r * k.gamma[ch];
      shift[ch] = k.beta[ch] - m * scale[ch];
    }
  }
  const float floor = k.floor;
  for (int64_t i = 0; i < k.p; ++i) {
    const float* row = x + i * k.c;
    float* out = y + i * k.c;
    if (residual != nullptr) {
      const float* res = residual + i * k.c;
#pragma omp simd
      for (int64_t ch = 0; ch < k.c; ++ch) out[ch] = std::max(row[ch] * scale[ch] + shift[ch] + res[ch], floor);
    } else {
#pragma omp simd
      for (int64_t ch = 0; ch < k.c; ++ch) out[ch] = std::max(row[ch] * scale[ch] + shift[ch], floor);
    }
  }
}

// One image's backward. du = dy where y > floor (ReLU's gradient; all of dy without ReLU), also the
// residual's gradient; with xh the normalised input and d = du gamma, dx = rstd (d - mean(d) - xh
// mean(d xh)), the means over each group. dgamma_dbeta gets this image's sum(du xh) and sum(du) per channel.
__attribute__((always_inline)) inline void backward_body(const Norm& k, const float* x, const float* y, const float* dy,
                                                          const float* mean_g, const float* rstd_g, float* dx,
                                                          float* d_residual, float* dgamma_dbeta) {
  const int64_t width = k.c / k.groups;
  std::vector<float> m(k.c), r(k.c);
  for (int64_t ch = 0; ch < k.c; ++ch) {
    m[ch] = mean_g[ch / width];
    r[ch] = rstd_g[ch / width];
  }
  std::vector<double> sum_du(k.c, 0.0), sum_du_xh(k.c, 0.0);
  const float floor = k.floor;
  // One row's du, then its sums: the select and the double sums in one loop do not vectorise.
  std::vector<float> du_row(k.c);
  float* du = d_residual != nullptr ? nullptr : du_row.data();
  for (int64_t i = 0; i < k.p; ++i) {
    const float *xs = x + i * k.c, *ys = y + i * k.c, *ds = dy + i * k.c;
    float* d = du != nullptr ? du : d_residual + i * k.c;
#pragma omp simd
    for (int64_t ch = 0; ch < k.c; ++ch) {
      const float g = ds[ch];  // read unconditionally: a conditional read becomes a masked load, slow on AMD
      d[ch] = ys[ch] > floor ? g : 0.0f;
    }
#pragma omp simd
    for (int64_t ch = 0; ch < k.c; ++ch) {
      sum_du[ch] += d[ch];
      sum_du_xh[ch] += d[ch] * ((xs[ch] - m[ch]) * r[ch]);
    }
  }
  const double count = static_cast<double>(k.p * width);
  // dx = du a + (x - m) b + c per channel: a = rstd gamma, b = -rstd mean(d xh) rstd, c = -rstd mean(d).
  std::vector<float> a(k.c), b(k.c), c(k.c);
  for (int64_t g = 0; g < k.groups; ++g) {
    double sd = 0.0, sdxh = 0.0;
    for (int64_t ch = g * width; ch < (g + 1) * width; ++ch) {
      sd += k.gamma[ch] * sum_du[ch];
      sdxh += k.gamma[ch] * sum_du_xh[ch];
    }
    const float rs = rstd_g[g], mean_d = static_cast<float>(sd / count), mean_dxh = static_cast<float>(sdxh / count);
    for (int64_t ch = g * width; ch < (g + 1) * width; ++ch) {
      a[ch] = rs * k.gamma[ch];
      b[ch] = -rs * mean_dxh * rs;
      c[ch] = -rs * mean_d;
    }
  }
  for (int64_t ch = 0; ch < k.c; ++ch) {
    dgamma_dbeta[ch] = static_cast<float>(sum_du_xh[ch]);
    dgamma_dbeta[k.c + ch] = static_cast<float>(sum_du[ch]);
  }
  for (int64_t i = 0; i < k.p; ++i) {
    const float *xs = x + i * k.c, *ys = y + i * k.c, *ds = dy + i * k.c;
    float* out = dx + i * k.c;
#pragma omp simd
    for (int64_t ch = 0; ch < k.c; ++ch) {
      const float g = ds[ch], du = ys[ch] > floor ? g : 0.0f;
      out[ch] = du * a[ch] + (xs[ch] - m[ch]) * b[ch] + c[ch];
    }
  }
}

// The same loops compiled twice, with AVX2 and FMA where the CPU has them and plain otherwise.
#if defined(__x86_64__)
__attribute__((target("avx2,fma"))) void forward_avx2(const Norm& k, const float* x, const float* res, float* y,
                                                      float* mean_g, float* rstd_g) {
  forward_body(k, x, res, y, mean_g, rstd_g);
}
__attribute__((target("avx2,fma"))) void backward_avx2(const Norm& k, const float* x, const float* y, const float* dy,
                                                       const float* mean_g, const float* rstd_g, float* dx,
                                                       float* d_residual, float* dgamma_dbeta) {
  backward_body(k, x, y, dy, mean_g, rstd_g, dx, d_residual, dgamma_dbeta);
}
#endif
void forward_plain(const Norm& k, const float* x, const float* res, float* y, float* mean_g, float* rstd_g) {
  forward_body(k, x, res, y, mean_g, rstd_g);
}
void backward_plain(const Norm& k, const float* x, const float* y, const float* dy, const float* mean_g,
                    const float* rstd_g, float* dx, float* d_residual, float* dgamma_dbeta) {
  backward_body(k, x, y, dy, mean_g, rstd_g, dx, d_residual, dgamma_dbeta);
}

at::Tensor channels_last(const at::Tensor& t) {
  return t.contiguous(at::MemoryFormat::ChannelsLast);
}

// Checks the operands and describes them; `x` is the channels-last input.
Norm describe(const at::Tensor& x, const at::Tensor& gamma, const at::Tensor& beta, const at::Tensor* residual,
              int64_t groups, double eps, bool relu) {
  check_float_cpu(x, "group norm input");
  TORCH_CHECK(x.dim() == 4, "group norm: the input must be images [N, C, H, W], got ", x.sizes());
  const int64_t c = x.size(1);
  TORCH_CHECK(groups > 0 && c % groups == 0, "group norm: ", c, " channels do not split into ", groups, " groups");
  check_float_cpu(gamma, "group norm gamma");
  check_float_cpu(beta, "group norm beta");
  TORCH_CHECK(gamma.numel() == c && beta.numel() == c, "group norm: affine parameters of ", gamma.numel(), " and ",
              beta.numel(), " values for ", c, " channels");
  if (residual != nullptr) {
    check_float_cpu(*residual, "group norm residual");
    TORCH_CHECK(residual->sizes() == x.sizes(), "group norm: the residual ", residual->sizes(),
                " is not the input's shape ", x.sizes());
  }
  const float floor = relu ? 0.0f : -std::numeric_limits<float>::infinity();
  return Norm{x.size(2) * x.size(3), c, groups, gamma.data_ptr<float>(), beta.data_ptr<float>(), eps, floor};
}

// y (channels-last, x's shape) with mean and rstd [N, groups]; the images are shared out over threads.
at::Tensor run_forward(const Norm& k, const at::Tensor& x, const at::Tensor* residual, at::Tensor& mean, at::Tensor& rstd) {
  const int64_t n = x.size(0), image = k.p * k.c;
  at::Tensor y = at::empty_like(x, at::MemoryFormat::ChannelsLast);
  mean = at::empty({n, k.groups}, x.options());
  rstd = at::empty({n, k.groups}, x.options());
  const float* xs = x.data_ptr<float>();
  const float* res = residual != nullptr ? residual->data_ptr<float>() : nullptr;
  float *ys = y.data_ptr<float>(), *ms = mean.data_ptr<float>(), *rs = rstd.data_ptr<float>();
  at::parallel_for(0, n, 1, [&](int64_t i0, int64_t i1) {
    for (int64_t i = i0; i < i1; ++i) {
      const float* r = res != nullptr ? res + i * image : nullptr;
#if defined(__x86_64__)
      if (pf::have_avx2_fma()) {
        forward_avx2(k, xs + i * image, r, ys + i * image, ms + i * k.groups, rs + i * k.groups);
        continue;
      }
#endif
      forward_plain(k, xs + i * image, r, ys + i * image, ms + i * k.groups, rs + i * k.groups);
    }
  });
  return y;
}

// The operands in the kernel's layout (checked) and the forward's outputs.
struct Forwarded {
  at::Tensor x, gamma, beta, y, mean, rstd;
};

// The forward, training's and serving's: the operands made channels-last / contiguous, checked, then run.
Forwarded normalise(const at::Tensor& input, const at::Tensor& gamma, const at::Tensor& beta,
                    const at::Tensor* residual, int64_t groups, double eps, bool relu) {
  Forwarded f{channels_last(input), gamma.contiguous(), beta.contiguous()};
  const at::Tensor res = residual != nullptr ? channels_last(*residual) : at::Tensor();
  const at::Tensor* r = residual != nullptr ? &res : nullptr;
  const Norm k = describe(f.x, f.gamma, f.beta, r, groups, eps, relu);
  f.y = run_forward(k, f.x, r, f.mean, f.rstd);
  return f;
}

// relu(GroupNorm(x) + residual) or GroupNorm(x) (+ residual), differentiable in x, gamma, beta and the
// residual. `residual` with no values stands for none (autograd refuses an undefined input).
struct GroupNormRelu : public Function<GroupNormRelu> {
  static at::Tensor forward(AutogradContext* ctx, const at::Tensor& input, const at::Tensor& gamma,
                            const at::Tensor& beta, const at::Tensor& residual, int64_t groups, double eps, bool relu) {
    const bool has_residual = residual.numel() > 0;
    const Forwarded f = normalise(input, gamma, beta, has_residual ? &residual : nullptr, groups, eps, relu);
    ctx->save_for_backward({f.x, f.gamma, f.beta, f.y, f.mean, f.rstd});
    ctx->saved_data["groups"] = groups;
    ctx->saved_data["eps"] = eps;
    ctx->saved_data["relu"] = relu;
    ctx->saved_data["residual"] = has_residual;
    return f.y;
  }

  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const at::Tensor &x = saved[0], &y = saved[3], &mean = saved[4], &rstd = saved[5];
    const bool has_residual = ctx->saved_data["residual"].toBool();
    const Norm k = describe(x, saved[1], saved[2], nullptr, ctx->saved_data["groups"].toInt(),
                            ctx->saved_data["eps"].toDouble(), ctx->saved_data["relu"].toBool());
    const at::Tensor dy = channels_last(grads[0]);
    const int64_t n = x.size(0), image = k.p * k.c;
    at::Tensor dx = at::empty_like(x, at::MemoryFormat::ChannelsLast);
    at::Tensor d_residual = has_residual ? at::empty_like(x, at::MemoryFormat::ChannelsLast) : at::Tensor();
    at::Tensor partial = at::empty({n, 2 * k.c}, x.options());  // per image: sum(du xh), sum(du)
    const float *xs = x.data_ptr<float>(), *ys = y.data_ptr<float>(), *ds = dy.data_ptr<float>();
    const float *ms = mean.data_ptr<float>(), *rs = rstd.data_ptr<float>();
    float *dxs = dx.data_ptr<float>(), *ps = partial.data_ptr<float>();
    float* drs = has_residual ? d_residual.data_ptr<float>() : nullptr;
    at::parallel_for(0, n, 1, [&](int64_t i0, int64_t i1) {
      for (int64_t i = i0; i < i1; ++i) {
        const int64_t off = i * image, q = i * k.groups;
        float* dr = drs != nullptr ? drs + off : nullptr;
#if defined(__x86_64__)
        if (pf::have_avx2_fma()) {
          backward_avx2(k, xs + off, ys + off, ds + off, ms + q, rs + q, dxs + off, dr, ps + i * 2 * k.c);
          continue;
        }
#endif
        backward_plain(k, xs + off, ys + off, ds + off, ms + q, rs + q, dxs + off, dr, ps + i * 2 * k.c);
      }
    });
    const at::Tensor sums = partial.sum(0);
    return {dx, sums.slice(0, 0, k.c), sums.slice(0, k.c), d_residual, at::Tensor(), at::Tensor(), at::Tensor()};
  }
};
}  // namespace

extern "C" {
// relu(GroupNorm(x) [+ residual]), or without the ReLU; `residual` may be null. `trainable`: as an
// autograd node (training); else the same forward with no autograd record (serving).
at::Tensor* pf_group_norm_relu(const at::Tensor* input, const at::Tensor* gamma, const at::Tensor* beta,
                               const at::Tensor* residual, int64_t groups, double eps, bool relu, bool trainable) {
  return guarded([&] {
    if (trainable) {
      const at::Tensor none = at::empty({0}, input->options().requires_grad(false));
      return GroupNormRelu::apply(*input, *gamma, *beta, residual != nullptr ? *residual : none, groups, eps, relu);
    }
    return normalise(*input, *gamma, *beta, residual, groups, eps, relu).y;
  });
}
}
