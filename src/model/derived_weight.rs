//! A tensor derived from a parameter (a re-laid-out copy for a serving kernel), kept beside it and
//! derived again whenever the parameter changes: its version counter moves with every in-place update
//! (an optimiser step, a checkpoint load, an EMA copy), and its storage with a replacement. A change of
//! how serving weights are laid out process-wide (`serving_kernels::set_half_panels`) derives them all
//! again.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use tch::Tensor;

/// Moves on whenever a process-wide serving layout switch changes what `derive` returns.
static LAYOUT_EPOCH: AtomicU64 = AtomicU64::new(0);

/// Every derived weight is derived again at its next use.
pub fn derive_all_again() {
    LAYOUT_EPOCH.fetch_add(1, Ordering::Relaxed);
}

#[derive(Default)]
pub struct DerivedWeight {
    cached: Mutex<Option<Derived>>,
}

struct Derived {
    epoch: u64,
    version: i64,
    data: usize,
    tensor: Tensor,
}

impl DerivedWeight {
    /// `derive(weight)`, computed once per state of `weight` (without autograd).
    pub fn get(&self, weight: &Tensor, derive: impl FnOnce(&Tensor) -> Tensor) -> Tensor {
        let (version, data) = (weight.internal_version(), weight.data_ptr() as usize);
        let epoch = LAYOUT_EPOCH.load(Ordering::Relaxed);
        let mut cached = self.cached.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        match cached.as_ref() {
            Some(d) if d.epoch == epoch && d.version == version && d.data == data => d.tensor.shallow_clone(),
            _ => {
                let tensor = tch::no_grad(|| derive(weight));
                *cached = Some(Derived { epoch, version, data, tensor: tensor.shallow_clone() });
                tensor
            }
        }
    }
}
