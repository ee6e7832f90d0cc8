// c10::InferenceMode for Rust (tch has only no_grad): while a guard lives on a thread, operators skip
// autograd's bookkeeping (version counters, view tracking) that no_grad still pays. The guard is
// thread-local RAII, so inference_mode.rs keeps it on the thread that made it.
#include <c10/core/InferenceMode.h>

extern "C" void* pf_inference_mode_enter() { return new c10::InferenceMode(true); }

extern "C" void pf_inference_mode_exit(void* guard) { delete static_cast<c10::InferenceMode*>(guard); }
