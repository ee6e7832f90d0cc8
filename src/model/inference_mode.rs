//! `c10::InferenceMode` (inference_mode.cpp): serving-only sampling without autograd's per-operator
//! bookkeeping. Tensors made under it are inference tensors, which autograd refuses, so only code that
//! never trains holds one: the node's inference thread and the sampling benchmark.

use std::marker::PhantomData;

extern "C" {
    fn pf_inference_mode_enter() -> *mut std::ffi::c_void;
    fn pf_inference_mode_exit(guard: *mut std::ffi::c_void);
}

/// Inference mode on this thread while it lives (not Send: the mode is thread-local).
pub struct InferenceMode {
    guard: *mut std::ffi::c_void,
    _not_send: PhantomData<*const ()>,
}

impl InferenceMode {
    pub fn enter() -> Self {
        // SAFETY: the shim allocates a guard and returns it; it is freed once, on this thread, in drop.
        Self { guard: unsafe { pf_inference_mode_enter() }, _not_send: PhantomData }
    }
}

impl Drop for InferenceMode {
    fn drop(&mut self) {
        // SAFETY: `guard` came from pf_inference_mode_enter on this thread and is freed only here.
        unsafe { pf_inference_mode_exit(self.guard) }
    }
}
