// The boundary the tensor shims return across (serving_kernels.cpp, prepacked_conv2d.cpp, and the
// optimiser's fused_adamw.cpp; tensor_ffi.rs on the Rust side): a heap at::Tensor that Rust takes
// ownership of, or a status, or null / -1 with the exception's message kept, per thread, for
// pf_tensor_ffi_last_error (tensor_ffi.cpp). No exception crosses into Rust.
#pragma once
#include <ATen/ATen.h>
#include <exception>
#include <string>

namespace pf {
extern thread_local std::string last_error;

// Refuses anything but a dense float32 CPU tensor, naming it as `what` (the shims' kernels read raw
// float pointers).
inline void check_float_cpu(const at::Tensor& t, const char* what) {
  TORCH_CHECK(t.scalar_type() == at::kFloat && t.device().is_cpu() && t.layout() == at::kStrided, what,
              " must be a dense float32 CPU tensor, got ", t.toString());
}

template <typename F>
at::Tensor* guarded(F&& body) {
  try {
    return new at::Tensor(body());
  } catch (const std::exception& e) {
    last_error = e.what();
    return nullptr;
  }
}

// `body` run for its effects: 0, or -1 with the message kept.
template <typename F>
int guarded_status(F&& body) {
  try {
    body();
    return 0;
  } catch (const std::exception& e) {
    last_error = e.what();
    return -1;
  }
}
}  // namespace pf
