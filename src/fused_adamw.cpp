// The optimiser's update in two libtorch calls (optimizer.rs): the global gradient norm over every
// gradient at once (at::_foreach_norm), then AdamW over every variable at once (at::_fused_adamw_, the
// kernel behind torch.optim.AdamW(fused=True)), with the clipping folded in as its gradient scale.
// Written per variable with tensor operators, the update is ~12 operators per variable: ~2000 per step
// for the cpu preset, each a pass over memory, 15 % of a training step at batch 32.
// Errors become a message for Rust (model/tensor_ffi.h), never an exception across the boundary.
#include <ATen/ATen.h>
#include <optional>
#include <vector>

#include "model/tensor_ffi.h"

namespace {
// The fused kernel updates flat storage in place, so what it writes must be contiguous.
std::vector<at::Tensor> list(const at::Tensor* const* tensors, int64_t n, const char* what) {
  std::vector<at::Tensor> out;
  out.reserve(n);
  for (int64_t i = 0; i < n; ++i) {
    TORCH_CHECK(tensors[i]->scalar_type() == at::kFloat && tensors[i]->is_contiguous(), "AdamW: ", what, " ", i,
                " must be a contiguous float32 tensor, got ", tensors[i]->toString(), " ", tensors[i]->strides());
    out.push_back(*tensors[i]);
  }
  return out;
}
}  // namespace

// One AdamW update of `n` float32 CPU variables in place, moments `m` and `v` in place, at update number
// `step` (1 for the first). Gradients are clipped to a global L2 norm of `max_norm` first (0: no clipping);
// `*norm` receives their norm before clipping. Returns 0, or -1 with the message in pf_tensor_ffi_last_error.
extern "C" int pf_fused_adamw(const at::Tensor* const* params, const at::Tensor* const* grads,
                              const at::Tensor* const* m, const at::Tensor* const* v, int64_t n, int64_t step, double lr, double beta1, double beta2,
                              double weight_decay, double eps, double max_norm, double* norm) {
  return pf::guarded_status([&] {
    const auto p = list(params, n, "variable"), exp_avg = list(m, n, "moment m"), exp_avg_sq = list(v, n, "moment v");
    std::vector<at::Tensor> g;
    for (int64_t i = 0; i < n; ++i) g.push_back(grads[i]->contiguous());
    const auto on = n == 0 ? at::TensorOptions(at::kFloat) : p[0].options();
    *norm = n == 0 ? 0.0 : at::linalg_vector_norm(at::stack(at::_foreach_norm(g, 2)), 2).item<double>();
    std::optional<at::Tensor> grad_scale;
    if (max_norm > 0.0) {
      const double clip = max_norm / (*norm + 1e-6);
      if (clip < 1.0) grad_scale = at::full({}, 1.0 / clip, on);
    }
    const at::Tensor step_tensor = at::full({}, static_cast<double>(step), on);
    const std::vector<at::Tensor> steps(n, step_tensor);
    at::_fused_adamw_(p, g, exp_avg, exp_avg_sq, {}, steps, lr, beta1, beta2, weight_decay, eps, false, false,
                      grad_scale, std::nullopt);
    // The fused kernel writes through the data pointers without moving the variables' version counters,
    // which is how weights derived from a variable (model/derived_weight.rs) know it changed.
    for (const auto& t : p) t.unsafeGetTensorImpl()->bump_version();
  });
}
