// The boundary the model's tensor shims return across (serving_kernels.cpp, prepacked_conv2d.cpp;
// tensor_ffi.rs on the Rust side): a heap at::Tensor that Rust takes ownership of, or null with the
// exception's message kept, per thread, for pf_tensor_ffi_last_error (tensor_ffi.cpp). No exception
// crosses into Rust.
#pragma once
#include <ATen/ATen.h>
#include <exception>
#include <string>

namespace pf {
extern thread_local std::string last_error;

template <typename F>
at::Tensor* guarded(F&& body) {
  try {
    return new at::Tensor(body());
  } catch (const std::exception& e) {
    last_error = e.what();
    return nullptr;
  }
}
}  // namespace pf
