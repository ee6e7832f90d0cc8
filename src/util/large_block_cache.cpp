// libtorch's CPU allocator with its large blocks kept for reuse (large_block_cache.rs on the Rust side).
//
// glibc serves every allocation above its mmap threshold, at most 32 MiB, with a fresh mmap and unmaps
// it on free, so a block that size is faulted in and zeroed by the kernel each time it is allocated. A
// training step at batch 32 allocates and frees the same ~38 MB vision activations and gradients every
// step. This allocator hands libtorch's default allocator everything below `large_` (the caller passes
// glibc's mmap threshold); blocks from `large_` up are rounded to 2 MiB and, when freed, kept in an idle list by size (up to a byte limit)
// for the next allocation of that size. Memory is handed out uninitialised, as at::empty promises.
#include <c10/core/Allocator.h>
#include <c10/core/CPUAllocator.h>
#include <c10/core/impl/alloc_cpu.h>

#include <atomic>
#include <cstdint>
#include <map>
#include <mutex>
#include <unordered_map>
#include <vector>

namespace {
constexpr size_t kRound = size_t{2} << 20;

class LargeBlockCache final : public c10::Allocator {
 public:
  LargeBlockCache(c10::Allocator* fallback, size_t large, size_t idle_limit)
      : fallback_(fallback), large_(large), idle_limit_(idle_limit) {}

  c10::DataPtr allocate(size_t n) override {
    if (n < large_ || !enabled_.load(std::memory_order_relaxed)) {
      return fallback_->allocate(n);
    }
    const size_t size = (n + kRound - 1) / kRound * kRound;
    void* ptr = take(size);
    if (ptr == nullptr) {
      misses_.fetch_add(1, std::memory_order_relaxed);
      ptr = c10::alloc_cpu(size);
      std::lock_guard<std::mutex> lock(mutex_);
      live_[ptr] = size;
    } else {
      hits_.fetch_add(1, std::memory_order_relaxed);
    }
    // Context = data, as libtorch's own allocator does: oneDNN frees through raw_deleter().
    return {ptr, ptr, &LargeBlockCache::release, c10::Device(c10::DeviceType::CPU)};
  }

  c10::DeleterFnPtr raw_deleter() const override { return &LargeBlockCache::release; }

  void copy_data(void* dest, const void* src, std::size_t count) const override {
    default_copy_data(dest, src, count);
  }

  void stats(uint64_t* hits, uint64_t* misses, uint64_t* idle_bytes) {
    *hits = hits_.load(std::memory_order_relaxed);
    *misses = misses_.load(std::memory_order_relaxed);
    std::lock_guard<std::mutex> lock(mutex_);
    *idle_bytes = idle_bytes_;
  }

  void set_enabled(bool on) { enabled_.store(on, std::memory_order_relaxed); }

  static LargeBlockCache* instance;

 private:
  void* take(size_t size) {
    std::lock_guard<std::mutex> lock(mutex_);
    auto it = idle_.find(size);
    if (it == idle_.end() || it->second.empty()) {
      return nullptr;
    }
    void* ptr = it->second.back();
    it->second.pop_back();
    idle_bytes_ -= size;
    live_[ptr] = size;
    return ptr;
  }

  // The deleter of every block this allocator hands out, and its raw_deleter: a large block goes back
  // into the idle list, or to the system past the limit; anything else was the fallback's.
  static void release(void* ptr) {
    LargeBlockCache* self = instance;
    bool ours = false, kept = false;
    {
      std::lock_guard<std::mutex> lock(self->mutex_);
      auto it = self->live_.find(ptr);
      if (it != self->live_.end()) {
        ours = true;
        const size_t size = it->second;
        self->live_.erase(it);
        if (self->idle_bytes_ + size <= self->idle_limit_) {
          self->idle_[size].push_back(ptr);
          self->idle_bytes_ += size;
          kept = true;
        }
      }
    }
    if (!ours) {
      self->fallback_->raw_deleter()(ptr);
    } else if (!kept) {
      c10::free_cpu(ptr);
    }
  }

  c10::Allocator* fallback_;
  const size_t large_;
  const size_t idle_limit_;
  std::mutex mutex_;
  std::map<size_t, std::vector<void*>> idle_;
  std::unordered_map<void*, size_t> live_;
  size_t idle_bytes_ = 0;
  std::atomic<bool> enabled_{true};
  std::atomic<uint64_t> hits_{0};
  std::atomic<uint64_t> misses_{0};
};

LargeBlockCache* LargeBlockCache::instance = nullptr;
std::once_flag installed;
}  // namespace

extern "C" {
// Makes the cache libtorch's CPU allocator for blocks of `large` bytes and more, keeping at most
// `idle_limit` idle bytes. Once per process: later calls do nothing. The cache is never destroyed, so
// tensors freed at exit still find it.
void pf_install_large_block_cache(uint64_t large, uint64_t idle_limit) {
  std::call_once(installed, [&] {
    LargeBlockCache::instance = new LargeBlockCache(c10::GetDefaultCPUAllocator(), large, idle_limit);
    c10::SetCPUAllocator(LargeBlockCache::instance, /*priority=*/1);
  });
}

// With `on` 0, large blocks come from libtorch's default allocator again (blocks already handed out
// still come back to the cache): the benchmark's A/B switch. Does nothing before installation.
void pf_large_block_cache_set_enabled(int on) {
  if (LargeBlockCache::instance != nullptr) {
    LargeBlockCache::instance->set_enabled(on != 0);
  }
}

// Allocations served from the idle list and from the system, and the idle bytes now; all 0 before
// installation. Returns whether the cache is installed.
int pf_large_block_cache_stats(uint64_t* hits, uint64_t* misses, uint64_t* idle_bytes) {
  *hits = *misses = *idle_bytes = 0;
  if (LargeBlockCache::instance == nullptr) {
    return 0;
  }
  LargeBlockCache::instance->stats(hits, misses, idle_bytes);
  return 1;
}
}
