//! The Rust side of the tensor shims (tensor_ffi.h; serving_kernels.rs, prepacked_conv2d.rs, and the
//! optimiser's fused update):
//! tch tensors passed as `at::Tensor` pointers, and a shim's result taken back as a tch tensor, or a
//! panic with libtorch's message, as tch's own operators do. Shapes come from the network's structure,
//! so a failure there is a bug, not bad input.

use tch::Tensor;

/// An `at::Tensor` as tch passes it (tch's `C_tensor`).
pub type Cv = std::ffi::c_void;

extern "C" {
    fn pf_tensor_ffi_last_error() -> *const std::ffi::c_char;
}

pub fn ptr(t: &Tensor) -> *const Cv {
    t.as_ptr().cast()
}

/// An optional tensor as a nullable pointer.
pub fn opt(t: Option<&Tensor>) -> *const Cv {
    t.map_or(std::ptr::null(), ptr)
}

/// The message of this thread's last failed shim call.
fn last_error() -> String {
    // SAFETY: the shims set a NUL-terminated thread-local message before reporting a failure, and the
    // message is an empty string before any has failed.
    unsafe { std::ffi::CStr::from_ptr(pf_tensor_ffi_last_error()) }.to_string_lossy().into_owned()
}

/// The shim's result, or a panic naming `what` and `file` with libtorch's message.
pub fn take(result: *mut Cv, what: &str, file: &str) -> Tensor {
    if result.is_null() {
        panic!("{what} ({file}): {}", last_error());
    }
    // SAFETY: a non-null result is a heap `at::Tensor` the shim made for us; tch takes ownership.
    unsafe { Tensor::from_ptr(result.cast()) }
}

/// A status-returning shim's result (0: done), or a panic naming `what` and `file` with libtorch's message.
pub fn check(status: i32, what: &str, file: &str) {
    if status != 0 {
        panic!("{what} ({file}): {}", last_error());
    }
}
