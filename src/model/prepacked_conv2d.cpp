// The vision encoder's serving convolutions (prepacked_conv2d.rs): a 2-D convolution on channels-last
// input with its weight reordered once, ahead of time, into the blocked layout oneDNN computes in.
// libtorch's eager conv2d reorders every weight on every call (for a ResNet-18, 45 MB read and written
// per image batch) and computes in NCHW; this is what PyTorch's own compiled CPU graphs do instead
// (mkldnn::_convolution_pointwise on a weight from mkldnn_reorder_conv2d_weight). Inference only.
// Errors become a message for Rust (tensor_ffi.h), never an exception across the boundary.
#include <ATen/ATen.h>
#include <ATen/core/dispatch/Dispatcher.h>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "tensor_ffi.h"

namespace {
using pf::guarded;

using pf::check_float_cpu;

using PointwiseConv = at::Tensor(const at::Tensor&, const at::Tensor&, const std::optional<at::Tensor>&, at::IntArrayRef,
                                 at::IntArrayRef, at::IntArrayRef, int64_t, std::string_view,
                                 c10::List<std::optional<at::Scalar>>, std::optional<std::string_view>);
}  // namespace

// x [N, C, H, W] in channels-last memory order (the same tensor when it already is).
extern "C" at::Tensor* pf_channels_last(const at::Tensor* x) {
  return guarded([&] { return x->contiguous(at::MemoryFormat::ChannelsLast); });
}

// weight [C_out, C_in, kh, kw] -> an opaque oneDNN tensor in the layout oneDNN chooses for inputs of
// `input_size` (N, C_in, H, W); other input sizes still compute correctly (oneDNN reorders if it must).
extern "C" at::Tensor* pf_conv2d_prepack(const at::Tensor* weight, int64_t stride, int64_t padding,
                                         const int64_t* input_size) {
  return guarded([&] {
    check_float_cpu(*weight, "conv2d weight");
    TORCH_CHECK(weight->dim() == 4, "conv2d weight must be [C_out, C_in, kh, kw], got ", weight->sizes());
    const std::vector<int64_t> size(input_size, input_size + 4);
    return at::mkldnn_reorder_conv2d_weight(weight->contiguous().to_mkldnn(), {padding, padding}, {stride, stride},
                                            {1, 1}, 1, size);
  });
}

// x [N, C_in, H, W] (channels-last) -> [N, C_out, H_out, W_out] (channels-last), with `packed` from
// pf_conv2d_prepack and `bias` [C_out] (may be null).
extern "C" at::Tensor* pf_conv2d_prepacked(const at::Tensor* input, const at::Tensor* packed, const at::Tensor* bias,
                                           int64_t stride, int64_t padding) {
  return guarded([&] {
    check_float_cpu(*input, "conv2d input");
    TORCH_CHECK(packed->is_mkldnn(), "conv2d: the weight must come from pf_conv2d_prepack, got ", packed->toString());
    static const auto conv = c10::Dispatcher::singleton()
                                 .findSchemaOrThrow("mkldnn::_convolution_pointwise", "")
                                 .typed<PointwiseConv>();
    const at::Tensor x = input->contiguous(at::MemoryFormat::ChannelsLast);
    const std::optional<at::Tensor> b = bias ? std::optional<at::Tensor>(*bias) : std::nullopt;
    return conv.call(x, *packed, b, {padding, padding}, {stride, stride}, {1, 1}, 1, "none",
                     c10::List<std::optional<at::Scalar>>(), std::nullopt);
  });
}
