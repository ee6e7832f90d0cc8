// The U-Net's training operators in time-major layout [B, T, C] (training_kernels.rs), each one autograd
// node with a hand-written backward: a convolution and a transposed convolution as im2col and matrix
// products (time_major.h), and Mish(GroupNorm(x)). libtorch's conv1d goes through oneDNN, which pays
// reorders and a direct kernel around products that are small at these shapes: measured at batch 32 on
// the cpu preset's convolutions, its forward and backward took 2.7x the time of the three products they
// amount to. Here each convolution is its three products plus one copy (im2col) forward and one add
// (its adjoint) backward. Weights keep libtorch's layouts ([C_out, C_in, k], [C_in, C_out, k]) so
// checkpoints are unchanged; im2col lays its rows out in the weights' own channel-major order, so the
// products take the weights as they stand (a tap-major copy of every weight, made per call, was 14 % of
// the forward pass).
// Errors become a message for Rust (tensor_ffi.h), never an exception across the boundary.
#include <ATen/ATen.h>
#include <ATen/Parallel.h>
#include <torch/csrc/autograd/custom_function.h>

#include "fast_mish.h"
#include "tensor_ffi.h"
#include "time_major.h"

namespace {
using pf::guarded;
using torch::autograd::AutogradContext;
using torch::autograd::Function;
using torch::autograd::variable_list;
namespace tm = pf::time_major;

using pf::check_float_cpu;

// y [B, T_out, C_out] = conv1d(x [B, T, C_in], weight [C_out, C_in, k], bias [C_out]).
struct Conv1dTimeMajor : public Function<Conv1dTimeMajor> {
  static at::Tensor forward(AutogradContext* ctx, const at::Tensor& input, const at::Tensor& weight,
                            const at::Tensor& bias, int64_t kernel, int64_t stride, int64_t padding) {
    check_float_cpu(input, "conv1d input");
    const at::Tensor x = input.contiguous();
    const int64_t b = x.size(0), t = x.size(1), c = x.size(2), c_out = weight.size(0);
    TORCH_CHECK(weight.dim() == 3 && weight.size(1) == c && weight.size(2) == kernel, "conv1d: weight ",
                weight.sizes(), " does not take ", c, " channels with ", kernel, " taps");
    const int64_t t_out = tm::conv_out_len(t, kernel, stride, padding);
    const at::Tensor w = weight.contiguous().view({c_out, c * kernel});  // channel-major rows, as im2col's
    const at::Tensor cols = tm::im2col<tm::Order::ChannelMajor>(x, kernel, stride, padding, t_out);
    const at::Tensor y = at::addmm(bias, cols, w.t());
    ctx->save_for_backward({cols, w});
    ctx->saved_data["shape"] = std::vector<int64_t>{b, t, c, kernel, stride, padding, t_out};
    return y.view({b, t_out, c_out});
  }

  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const at::Tensor &cols = saved[0], &w = saved[1];
    const auto s = ctx->saved_data["shape"].toIntVector();
    const int64_t b = s[0], t = s[1], c = s[2], kernel = s[3], stride = s[4], padding = s[5], t_out = s[6];
    const int64_t c_out = w.size(0);
    const at::Tensor g = grads[0].contiguous().view({b * t_out, c_out});
    at::Tensor grad_x, grad_w, grad_b;
    if (ctx->needs_input_grad(0)) {
      const at::Tensor grad_cols = at::mm(g, w);  // [B T_out, C_in k]
      if (kernel == 1 && stride == 1 && padding == 0) {
        grad_x = grad_cols.view({b, t, c});
      } else {
        grad_x = at::zeros({b, t, c}, g.options());
        tm::col2im_add<tm::Order::ChannelMajor>(grad_cols, kernel, stride, padding, t_out, grad_x);
      }
    }
    if (ctx->needs_input_grad(1)) {
      grad_w = at::mm(g.t(), cols).view({c_out, c, kernel});
    }
    if (ctx->needs_input_grad(2)) {
      grad_b = g.sum(0);
    }
    return {grad_x, grad_w, grad_b, at::Tensor(), at::Tensor(), at::Tensor()};
  }
};

// y [B, (T - 1) stride - 2 padding + k, C_out] = conv_transpose1d(x [B, T, C_in], weight [C_in, C_out, k],
// bias [C_out]): each input position's k contributions (one product) added at output
// positions i stride + j - padding (col2im); its backward gathers them back with im2col.
struct ConvTranspose1dTimeMajor : public Function<ConvTranspose1dTimeMajor> {
  static at::Tensor forward(AutogradContext* ctx, const at::Tensor& input, const at::Tensor& weight,
                            const at::Tensor& bias, int64_t kernel, int64_t stride, int64_t padding) {
    check_float_cpu(input, "conv_transpose1d input");
    const at::Tensor x = input.contiguous();
    const int64_t b = x.size(0), t = x.size(1), c = x.size(2);
    TORCH_CHECK(weight.dim() == 3 && weight.size(0) == c && weight.size(2) == kernel, "conv_transpose1d: weight ",
                weight.sizes(), " does not take ", c, " channels with ", kernel, " taps");
    const int64_t c_out = weight.size(1);
    const int64_t t_out = (t - 1) * stride - 2 * padding + kernel;
    const at::Tensor w = weight.contiguous().view({c, c_out * kernel});  // channel-major, as col2im's
    const at::Tensor flat = x.view({b * t, c});
    const at::Tensor parts = at::mm(flat, w);  // [B T, C_out k]
    at::Tensor y = tm::filled_with_bias(&bias, b, t_out, c_out, x.options());
    tm::col2im_add<tm::Order::ChannelMajor>(parts, kernel, stride, padding, t, y);
    ctx->save_for_backward({flat, w});
    ctx->saved_data["shape"] = std::vector<int64_t>{b, t, kernel, stride, padding};
    return y;
  }

  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const at::Tensor &flat = saved[0], &w = saved[1];
    const auto s = ctx->saved_data["shape"].toIntVector();
    const int64_t b = s[0], t = s[1], kernel = s[2], stride = s[3], padding = s[4];
    const int64_t c = flat.size(1), c_out = w.size(1) / kernel;
    const at::Tensor g = grads[0].contiguous();
    const at::Tensor grad_parts = tm::im2col<tm::Order::ChannelMajor>(g, kernel, stride, padding, t);  // [B T, C_out k]
    at::Tensor grad_x, grad_w, grad_b;
    if (ctx->needs_input_grad(0)) {
      grad_x = at::mm(grad_parts, w.t()).view({b, t, c});
    }
    if (ctx->needs_input_grad(1)) {
      grad_w = at::mm(flat.t(), grad_parts).view({c, c_out, kernel});
    }
    if (ctx->needs_input_grad(2)) {
      grad_b = g.sum({0, 1});
    }
    return {grad_x, grad_w, grad_b, at::Tensor(), at::Tensor(), at::Tensor()};
  }
};

// y = Mish(GroupNorm(x)) for x [B, T, C], affine gamma, beta [C]. The backward recomputes the normalised
// input from x and the saved statistics; Mish and its derivative take one exp each (fast_mish.h).
struct GroupNormMishTimeMajor : public Function<GroupNormMishTimeMajor> {
  static at::Tensor forward(AutogradContext* ctx, const at::Tensor& input, const at::Tensor& gamma,
                            const at::Tensor& beta, int64_t groups, double eps) {
    check_float_cpu(input, "group norm input");
    const at::Tensor x = input.contiguous();
    const int64_t b = x.size(0), c = x.size(2);
    TORCH_CHECK(c % groups == 0, "group norm: ", c, " channels in ", groups, " groups");
    TORCH_CHECK(gamma.numel() == c && beta.numel() == c, "group norm: affine parameters of ", gamma.numel(), " and ",
                beta.numel(), " values for ", c, " channels");
    const at::Tensor g = gamma.contiguous(), be = beta.contiguous();
    at::Tensor affine = at::empty_like(x);
    at::Tensor mean = at::empty({b * groups}, x.options()), rstd = at::empty({b * groups}, x.options());
    tm::group_norm_affine(x, g.data_ptr<float>(), be.data_ptr<float>(), groups, eps, affine.data_ptr<float>(),
                          mean.data_ptr<float>(), rstd.data_ptr<float>());
    ctx->save_for_backward({x, g, affine, mean, rstd});
    ctx->saved_data["groups"] = groups;
    return pf::fast_mish::mish(affine);
  }

  static variable_list backward(AutogradContext* ctx, variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const at::Tensor &x = saved[0], &gamma = saved[1], &affine = saved[2], &mean = saved[3], &rstd = saved[4];
    const int64_t groups = ctx->saved_data["groups"].toInt();
    const int64_t b = x.size(0), t = x.size(1), c = x.size(2), width = c / groups;
    // The gradient at the affine output, then GroupNorm's: with xh the normalised input and d = du gamma,
    // dx = rstd (d - mean(d) - xh mean(d xh)), the means over each (n, group).
    const at::Tensor du = pf::fast_mish::mish_backward(grads[0].contiguous(), affine);
    at::Tensor grad_x = at::empty_like(x);
    at::Tensor grad_gamma = at::zeros({c}, x.options()), grad_beta = at::zeros({c}, x.options());
    const float *xs = x.data_ptr<float>(), *gs = gamma.data_ptr<float>(), *ds = du.data_ptr<float>();
    const float *ms = mean.data_ptr<float>(), *rs = rstd.data_ptr<float>();
    float *dx = grad_x.data_ptr<float>(), *dg = grad_gamma.data_ptr<float>(), *db = grad_beta.data_ptr<float>();
    const float count = static_cast<float>(t * width);
    // Groups, which own their channels' dgamma and dbeta, are shared out over threads; each channel
    // still sums over the batch in order.
    at::parallel_for(0, groups, 1, [&](int64_t g0, int64_t g1) {
      for (int64_t group = g0; group < g1; ++group) {
        for (int64_t n = 0; n < b; ++n) {
          const int64_t q = n * groups + group, c0 = group * width;
          const float m = ms[q], r = rs[q];
          double sum_d = 0.0, sum_d_xh = 0.0;
          for (int64_t i = 0; i < t; ++i) {
            const int64_t at_row = (n * t + i) * c + c0;
            for (int64_t k = 0; k < width; ++k) {
              const float xh = (xs[at_row + k] - m) * r, d_u = ds[at_row + k], d = d_u * gs[c0 + k];
              dg[c0 + k] += d_u * xh;
              db[c0 + k] += d_u;
              sum_d += d;
              sum_d_xh += d * xh;
            }
          }
          const float mean_d = static_cast<float>(sum_d / count), mean_d_xh = static_cast<float>(sum_d_xh / count);
          for (int64_t i = 0; i < t; ++i) {
            const int64_t at_row = (n * t + i) * c + c0;
            for (int64_t k = 0; k < width; ++k) {
              const float xh = (xs[at_row + k] - m) * r;
              dx[at_row + k] = r * (ds[at_row + k] * gs[c0 + k] - mean_d - xh * mean_d_xh);
            }
          }
        }
      }
    });
    return {grad_x, grad_gamma, grad_beta, at::Tensor(), at::Tensor()};
  }
};

// The bias, or zeros that need no gradient: autograd refuses an undefined input.
at::Tensor bias_or_zeros(const at::Tensor* bias, const at::Tensor* weight, int64_t out_dim) {
  return bias ? *bias : at::zeros({weight->size(out_dim)}, weight->options().requires_grad(false));
}
}  // namespace

extern "C" {
at::Tensor* pf_conv1d_time_major_trainable(const at::Tensor* x, const at::Tensor* weight, const at::Tensor* bias,
                                           int64_t kernel, int64_t stride, int64_t padding) {
  return guarded([&] { return Conv1dTimeMajor::apply(*x, *weight, bias_or_zeros(bias, weight, 0), kernel, stride, padding); });
}

at::Tensor* pf_conv_transpose1d_time_major_trainable(const at::Tensor* x, const at::Tensor* weight,
                                                     const at::Tensor* bias, int64_t kernel, int64_t stride,
                                                     int64_t padding) {
  return guarded([&] { return ConvTranspose1dTimeMajor::apply(*x, *weight, bias_or_zeros(bias, weight, 1), kernel, stride, padding); });
}

at::Tensor* pf_group_norm_mish_time_major_trainable(const at::Tensor* x, const at::Tensor* gamma,
                                                    const at::Tensor* beta, int64_t groups, double eps) {
  return guarded([&] { return GroupNormMishTimeMajor::apply(*x, *gamma, *beta, groups, eps); });
}
}
