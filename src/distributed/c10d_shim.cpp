// The C ABI over libtorch's own distributed engine (c10d) that src/distributed/process_group.rs calls:
// a TCPStore rendezvous, a Gloo process group, and all-reduce (averaged, in flat buckets), broadcast
// and barrier on the tensors tch hands over (`at::Tensor*`). Every entry point catches what c10d
// throws and returns it as a message the caller frees with pf_c10d_free_error; nothing here aborts.
#include <torch/csrc/distributed/c10d/PrefixStore.hpp>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>
#include <ATen/ATen.h>

#include <chrono>
#include <cstring>
#include <string>
#include <vector>

namespace {

struct Group {
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<c10d::ProcessGroupGloo> gloo;
  int world;
};

char* copy_message(const std::string& what) {
  char* out = static_cast<char*>(std::malloc(what.size() + 1));
  if (out != nullptr) std::memcpy(out, what.c_str(), what.size() + 1);
  return out;
}

template <typename F>
int guarded(char** error, F&& body) {
  try {
    body();
    return 0;
  } catch (const std::exception& e) {
    *error = copy_message(e.what());
  } catch (...) {
    *error = copy_message("an unknown C++ exception from c10d");
  }
  return 1;
}

std::vector<at::Tensor> gather(at::Tensor** tensors, size_t n) {
  std::vector<at::Tensor> out;
  out.reserve(n);
  for (size_t i = 0; i < n; ++i) out.push_back(*tensors[i]);
  return out;
}

// Runs `collective` on flat buckets of at most `bucket_bytes` each (one dtype per bucket), copying the
// result back into the tensors: few large messages instead of one per parameter.
template <typename F>
void bucketed(std::vector<at::Tensor>& tensors, size_t bucket_bytes, F&& collective) {
  size_t start = 0;
  while (start < tensors.size()) {
    size_t end = start, bytes = 0;
    while (end < tensors.size() && tensors[end].scalar_type() == tensors[start].scalar_type() &&
           (end == start || bytes + tensors[end].nbytes() <= bucket_bytes)) {
      bytes += tensors[end].nbytes();
      ++end;
    }
    std::vector<at::Tensor> flat;
    for (size_t i = start; i < end; ++i) flat.push_back(tensors[i].detach().reshape({-1}));
    std::vector<at::Tensor> bucket{at::cat(flat)};
    collective(bucket);
    int64_t offset = 0;
    for (size_t i = start; i < end; ++i) {
      auto n = tensors[i].numel();
      tensors[i].detach().copy_(bucket[0].narrow(0, offset, n).view(tensors[i].sizes()));
      offset += n;
    }
    start = end;
  }
}

}  // namespace

extern "C" {

void pf_c10d_free_error(char* error) { std::free(error); }

// Rendezvous at host:port (the store is served by this process when `serve_store`, i.e. rank 0 without
// a torchrun agent), under the key prefix `prefix`, and a Gloo group of `world` ranks. `timeout_ms`
// bounds the rendezvous and every collective: a peer that is gone fails the call instead of hanging it.
int pf_c10d_new_group(const char* host, uint16_t port, int rank, int world, bool serve_store, const char* prefix,
                      int64_t timeout_ms, void** out, char** error) {
  return guarded(error, [&] {
    auto timeout = std::chrono::milliseconds(timeout_ms);
    c10d::TCPStoreOptions opts;
    opts.port = port;
    opts.isServer = serve_store;
    opts.numWorkers = static_cast<size_t>(world);
    opts.waitWorkers = true;  // every rank counts itself in; the server waits for all of them
    opts.timeout = timeout;
    c10::intrusive_ptr<c10d::Store> tcp = c10::make_intrusive<c10d::TCPStore>(std::string(host), opts);
    c10::intrusive_ptr<c10d::Store> store = c10::make_intrusive<c10d::PrefixStore>(std::string(prefix), tcp);
    auto options = c10d::ProcessGroupGloo::Options::create(timeout);
    options->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname(std::string(host)));
    options->threads = 1;
    auto gloo = c10::make_intrusive<c10d::ProcessGroupGloo>(store, rank, world, options);
    *out = new Group{store, gloo, world};
  });
}

void pf_c10d_free_group(void* group) { delete static_cast<Group*>(group); }

// Sums the tensors over the ranks and divides by the world size, in place, in buckets.
int pf_c10d_all_reduce_mean(void* group, at::Tensor** tensors, size_t n, size_t bucket_bytes, char** error) {
  return guarded(error, [&] {
    auto* g = static_cast<Group*>(group);
    auto list = gather(tensors, n);
    bucketed(list, bucket_bytes, [&](std::vector<at::Tensor>& bucket) {
      g->gloo->allreduce(bucket)->wait();
      bucket[0].div_(g->world);
    });
  });
}

// Overwrites the tensors with rank `root`'s, in place, in buckets.
int pf_c10d_broadcast(void* group, at::Tensor** tensors, size_t n, int root, size_t bucket_bytes, char** error) {
  return guarded(error, [&] {
    auto* g = static_cast<Group*>(group);
    auto list = gather(tensors, n);
    c10d::BroadcastOptions opts;
    opts.rootRank = root;
    bucketed(list, bucket_bytes, [&](std::vector<at::Tensor>& bucket) { g->gloo->broadcast(bucket, opts)->wait(); });
  });
}

int pf_c10d_barrier(void* group, char** error) {
  return guarded(error, [&] { static_cast<Group*>(group)->gloo->barrier()->wait(); });
}

}  // extern "C"
