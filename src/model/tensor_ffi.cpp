// The message of the last failed tensor shim call on this thread (tensor_ffi.h).
#include "tensor_ffi.h"

thread_local std::string pf::last_error;

extern "C" const char* pf_tensor_ffi_last_error() { return pf::last_error.c_str(); }
