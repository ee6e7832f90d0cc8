//! The binding to c10d: a Gloo process group joined through a TCPStore rendezvous, with all-reduce
//! (averaged), broadcast and barrier over tch tensors. The unsafe surface is the `extern "C"` functions
//! of `c10d_shim.cpp`; each returns 0, or 1 and a message that becomes a `DistributedError`.

use super::world::World;
use std::ffi::{c_char, c_void, CStr, CString};
use std::time::Duration;
use tch::Tensor;

#[derive(Debug, thiserror::Error)]
pub enum DistributedError {
    #[error("distributed training: environment variable {variable} {problem} (torchrun sets RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR and MASTER_PORT)")]
    Environment { variable: String, problem: String },
    #[error("rank {rank} of {size}: {what} failed: {message}. {hint}")]
    Collective { rank: usize, size: usize, what: String, message: String, hint: String },
    #[error("rank {rank} of {size}: {what}")]
    Diverged { rank: usize, size: usize, what: String },
}

extern "C" {
    fn pf_c10d_new_group(
        host: *const c_char,
        port: u16,
        rank: i32,
        world: i32,
        serve_store: bool,
        prefix: *const c_char,
        timeout_ms: i64,
        out: *mut *mut c_void,
        error: *mut *mut c_char,
    ) -> i32;
    fn pf_c10d_free_group(group: *mut c_void);
    fn pf_c10d_all_reduce_mean(
        group: *mut c_void,
        tensors: *const *mut c_void,
        n: usize,
        bucket_bytes: usize,
        error: *mut *mut c_char,
    ) -> i32;
    fn pf_c10d_broadcast(
        group: *mut c_void,
        tensors: *const *mut c_void,
        n: usize,
        root: i32,
        bucket_bytes: usize,
        error: *mut *mut c_char,
    ) -> i32;
    fn pf_c10d_barrier(group: *mut c_void, error: *mut *mut c_char) -> i32;
    fn pf_c10d_free_error(error: *mut c_char);
}

/// Gradients travel in flat buckets of this size (PyTorch DDP's default bucket is 25 MiB).
pub const BUCKET_BYTES: usize = 25 << 20;

/// A joined Gloo process group. Every collective must be called by every rank in the same order.
pub struct ProcessGroup {
    raw: *mut c_void,
    pub world: World,
    /// The largest flat bucket a collective sends (BUCKET_BYTES; a tensor larger than it goes alone).
    pub bucket_bytes: usize,
}

// The group is used from the training thread only; c10d's Gloo backend is itself thread-safe.
unsafe impl Send for ProcessGroup {}

impl ProcessGroup {
    /// Rendezvous with the other ranks at MASTER_ADDR:MASTER_PORT. Waits at most `timeout` for them,
    /// and every later collective fails after `timeout` without its peers instead of hanging.
    pub fn join(world: &World, timeout: Duration) -> Result<Self, DistributedError> {
        let host = CString::new(world.master_addr.clone())
            .map_err(|_| DistributedError::Environment { variable: "MASTER_ADDR".into(), problem: "contains a NUL byte".into() })?;
        let prefix = CString::new(format!("playfusion/attempt_{}", world.attempt)).expect("no NUL in the prefix");
        let serve_store = world.is_leader() && !world.agent_store;
        let mut raw = std::ptr::null_mut();
        let timeout_ms = timeout.as_millis().min(i64::MAX as u128) as i64;
        let hint = format!(
            "Check that all {} ranks started and that {}:{} is reachable from every node",
            world.size, world.master_addr, world.master_port
        );
        Self::check(world, "the rendezvous", &hint, |err| unsafe {
            pf_c10d_new_group(
                host.as_ptr(),
                world.master_port,
                world.rank as i32,
                world.size as i32,
                serve_store,
                prefix.as_ptr(),
                timeout_ms,
                &mut raw,
                err,
            )
        })?;
        Ok(Self { raw, world: world.clone(), bucket_bytes: BUCKET_BYTES })
    }

    /// Replaces each tensor (in place) with its mean over the ranks.
    pub fn all_reduce_mean(&self, tensors: &[Tensor], what: &str) -> Result<(), DistributedError> {
        let ptrs = Self::pointers(tensors);
        Self::check(&self.world, what, LOST_PEER, |err| unsafe {
            pf_c10d_all_reduce_mean(self.raw, ptrs.as_ptr(), ptrs.len(), self.bucket_bytes, err)
        })
    }

    /// Overwrites each tensor (in place) with rank `root`'s.
    pub fn broadcast(&self, tensors: &[Tensor], root: usize, what: &str) -> Result<(), DistributedError> {
        let ptrs = Self::pointers(tensors);
        Self::check(&self.world, what, LOST_PEER, |err| unsafe {
            pf_c10d_broadcast(self.raw, ptrs.as_ptr(), ptrs.len(), root as i32, self.bucket_bytes, err)
        })
    }

    pub fn barrier(&self, what: &str) -> Result<(), DistributedError> {
        Self::check(&self.world, what, LOST_PEER, |err| unsafe { pf_c10d_barrier(self.raw, err) })
    }

    /// Tensors must be contiguous for the shim's flat buckets to alias them; tch hands over `at::Tensor*`.
    fn pointers(tensors: &[Tensor]) -> Vec<*mut c_void> {
        tensors.iter().map(|t| t.as_ptr() as *mut c_void).collect()
    }

    fn check(world: &World, what: &str, hint: &str, call: impl FnOnce(*mut *mut c_char) -> i32) -> Result<(), DistributedError> {
        let mut err: *mut c_char = std::ptr::null_mut();
        if call(&mut err) == 0 {
            return Ok(());
        }
        let message = if err.is_null() {
            "c10d reported an error without a message".to_string()
        } else {
            let m = unsafe { CStr::from_ptr(err) }.to_string_lossy().to_string();
            // c10d appends the C++ stack ("Exception raised from ..."): the first part is the message.
            let m = m.split("\nException raised from").next().unwrap_or_default().trim().to_string();
            unsafe { pf_c10d_free_error(err) };
            m
        };
        Err(DistributedError::Collective { rank: world.rank, size: world.size, what: what.into(), message, hint: hint.into() })
    }
}

const LOST_PEER: &str = "A peer rank stopped or became unreachable (its own log says why); this rank stops too. \
     Restart every rank; `playfusion train --resume` continues from the last saved state";

impl Drop for ProcessGroup {
    fn drop(&mut self) {
        unsafe { pf_c10d_free_group(self.raw) }
    }
}
