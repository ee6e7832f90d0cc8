//! A tensor derived from a parameter (a re-laid-out copy for a serving kernel), kept beside it and
//! derived again whenever the parameter changes: its version counter moves with every in-place update
//! (an optimiser step, a checkpoint load, an EMA copy), and its storage with a replacement.

use std::sync::Mutex;
use tch::Tensor;

#[derive(Default)]
pub struct DerivedWeight {
    cached: Mutex<Option<Derived>>,
}

struct Derived {
    version: i64,
    data: usize,
    tensor: Tensor,
}

impl DerivedWeight {
    /// `derive(weight)`, computed once per state of `weight` (without autograd).
    pub fn get(&self, weight: &Tensor, derive: impl FnOnce(&Tensor) -> Tensor) -> Tensor {
        let (version, data) = (weight.internal_version(), weight.data_ptr() as usize);
        let mut cached = self.cached.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        match cached.as_ref() {
            Some(d) if d.version == version && d.data == data => d.tensor.shallow_clone(),
            _ => {
                let tensor = tch::no_grad(|| derive(weight));
                *cached = Some(Derived { version, data, tensor: tensor.shallow_clone() });
                tensor
            }
        }
    }
}
