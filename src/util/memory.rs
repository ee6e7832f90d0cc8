//! Process memory, read from the kernel (`/proc/self/status`).

/// Peak resident set size of this process (VmHWM), MiB.
pub fn peak_rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|kb| kb.parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// Keeps freed heap memory in the process instead of handing it back to the kernel (glibc malloc).
/// libtorch frees and allocates the same multi-megabyte activations every training step and every
/// chunk; by default glibc serves allocations above a threshold with fresh `mmap`s and trims the heap's
/// top, so each step pays page faults and the kernel's zeroing of every page again (about 16 % of a
/// cpu-preset training step in perf: page faults, page clearing, memcg accounting, malloc). With the
/// mmap threshold at its maximum (32 MiB) and trimming off, the pages stay mapped; peak memory is
/// unchanged, and memory freed after the peak is reused rather than returned. The
/// `MALLOC_MMAP_THRESHOLD_` / `MALLOC_TRIM_THRESHOLD_` environment variables still override it.
/// glibc cannot keep blocks above 32 MiB, so libtorch's allocator gets a cache for those
/// (large_block_cache.rs), holding at most `PLAYFUSION_LARGE_BLOCK_CACHE_MIB` idle (default 2048; 0 turns
/// it off).
pub fn keep_freed_memory() {
    // glibc's largest mmap threshold: blocks below it stay in the heap, blocks from it up go to the cache.
    const MMAP_THRESHOLD: u64 = 32 << 20;
    const VAR: &str = "PLAYFUSION_LARGE_BLOCK_CACHE_MIB";
    let limit_mib = match std::env::var(VAR) {
        Err(_) => 2048,
        Ok(v) => v.trim().parse::<u64>().unwrap_or_else(|_| {
            eprintln!("playfusion: {VAR}=`{v}` is not a whole number of MiB; using 2048 (0 turns the cache off)");
            2048
        }),
    };
    if limit_mib > 0 {
        super::large_block_cache::install(MMAP_THRESHOLD, limit_mib << 20);
    }
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        let set = |name: &str| std::env::var_os(name).is_some();
        // SAFETY: mallopt only changes glibc's allocation parameters, under its arena lock.
        unsafe {
            if !set("MALLOC_MMAP_THRESHOLD_") {
                libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD as i32);
            }
            if !set("MALLOC_TRIM_THRESHOLD_") {
                libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
            }
        }
    }
}
