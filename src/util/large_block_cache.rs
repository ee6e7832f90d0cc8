//! libtorch's large CPU blocks kept for reuse (large_block_cache.cpp): every block from a threshold up
//! (memory.rs passes glibc's mmap threshold, 32 MiB), the size glibc always serves with a fresh `mmap` that the kernel faults in and zeroes, goes into an
//! idle list by size when freed and is handed out again for the next allocation of that size. A
//! training step at batch 32 allocates and frees the same ~38 MB vision activations every step.

extern "C" {
    fn pf_install_large_block_cache(large: u64, idle_limit: u64);
    fn pf_large_block_cache_set_enabled(on: i32);
    fn pf_large_block_cache_stats(hits: *mut u64, misses: *mut u64, idle_bytes: *mut u64) -> i32;
}

/// Makes the cache libtorch's CPU allocator for blocks of `large_bytes` and more, keeping at most
/// `idle_limit_bytes` idle. Once per process; later calls do nothing. Tensors allocated before keep their
/// own deleter, so installing late is safe.
pub fn install(large_bytes: u64, idle_limit_bytes: u64) {
    // SAFETY: the shim takes plain integers and installs the allocator once (std::call_once).
    unsafe { pf_install_large_block_cache(large_bytes, idle_limit_bytes) }
}

/// Turns the cache's serving of large blocks off and on again (blocks already handed out still return
/// to it): `playfusion bench` times training steps alternately with and without it. Does nothing
/// before `install`.
pub fn set_enabled(on: bool) {
    // SAFETY: a plain integer; the shim only stores it.
    unsafe { pf_large_block_cache_set_enabled(i32::from(on)) }
}

/// What the cache has done so far (None before `install`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct Stats {
    /// Large allocations served from the idle list.
    pub hits: u64,
    /// Large allocations the system served.
    pub misses: u64,
    /// Bytes idle in the cache now.
    pub idle_bytes: u64,
}

pub fn stats() -> Option<Stats> {
    let (mut hits, mut misses, mut idle_bytes) = (0, 0, 0);
    // SAFETY: three valid out-parameters.
    let installed = unsafe { pf_large_block_cache_stats(&mut hits, &mut misses, &mut idle_bytes) };
    (installed == 1).then_some(Stats { hits, misses, idle_bytes })
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::{Kind, Tensor};

    const LARGE: i64 = 47 << 20; // bytes: above the 32 MiB threshold, and a size no other test allocates

    #[test]
    fn a_freed_large_block_is_reused_and_a_live_one_is_not() {
        install(32 << 20, 1 << 30);
        let before = stats().expect("installed");
        let a = Tensor::empty([LARGE / 4], (Kind::Float, tch::Device::Cpu));
        let ptr = a.data_ptr();
        let b = Tensor::empty([LARGE / 4], (Kind::Float, tch::Device::Cpu));
        assert_ne!(b.data_ptr(), ptr, "a live block was handed out twice");
        drop(a);
        let c = Tensor::ones([LARGE / 4], (Kind::Float, tch::Device::Cpu));
        assert_eq!(c.data_ptr(), ptr, "the freed block was not reused");
        assert_eq!(c.sum(Kind::Float).double_value(&[]), (LARGE / 4) as f64, "a reused block holds what was written");
        let after = stats().unwrap();
        assert!(after.hits > before.hits, "{before:?} -> {after:?}");
        assert_eq!(c.data_ptr() as usize % 64, 0, "blocks keep libtorch's 64-byte alignment");
        drop((b, c));
        assert!(stats().unwrap().idle_bytes >= 2 * LARGE as u64, "both blocks are idle once freed");
        // Small tensors go to libtorch's own allocator and are not counted.
        let small = stats().unwrap();
        let _ = Tensor::zeros([1024], (Kind::Float, tch::Device::Cpu));
        let now = stats().unwrap();
        assert_eq!((now.hits, now.misses), (small.hits, small.misses));
    }
}
