//! The optimiser every trainer here uses: AdamW (Loshchilov and Hutter; betas 0.95 / 0.999, weight decay
//! 1e-6, as diffusion_policy), a linear warm-up then cosine decay of the learning rate, and global-norm
//! gradient clipping. Written over tch rather than taken from `tch::nn::AdamW` so its moments can be
//! saved and restored: `playfusion train --resume` continues bit for bit. The update is one fused
//! libtorch kernel over every variable (fused_adamw.cpp), not ~12 operators per variable.

use crate::model::tensor_ffi::{check, Cv};
use std::collections::BTreeMap;
use tch::{nn, Kind, Tensor};

#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OptimizerSettings {
    /// Peak learning rate (paper: 1e-4 CALVIN, 2.5e-4 Franka Kitchen and real world).
    pub learning_rate: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub weight_decay: f64,
    pub warmup_steps: i64,
    /// Global L2 norm gradients are clipped to (0 disables clipping).
    pub grad_clip_norm: f64,
}

impl Default for OptimizerSettings {
    fn default() -> Self {
        Self { learning_rate: 2.5e-4, beta1: 0.95, beta2: 0.999, weight_decay: 1e-6, warmup_steps: 500, grad_clip_norm: 1.0 }
    }
}

const EPS: f64 = 1e-8;

extern "C" {
    #[allow(clippy::too_many_arguments)]
    fn pf_fused_adamw(
        params: *const *const Cv,
        grads: *const *const Cv,
        m: *const *const Cv,
        v: *const *const Cv,
        n: i64,
        step: i64,
        lr: f64,
        beta1: f64,
        beta2: f64,
        weight_decay: f64,
        eps: f64,
        max_norm: f64,
        norm: *mut f64,
    ) -> i32;
}

/// What one update did: the learning rate it used and the gradients' global L2 norm before clipping
/// (a run whose norm keeps growing, or sits far above `grad_clip_norm`, is diverging).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Update {
    pub learning_rate: f64,
    pub grad_norm: f64,
}

/// One trainable variable and its first and second moments.
struct Slot {
    name: String,
    param: Tensor,
    m: Tensor,
    v: Tensor,
}

pub struct Optimizer {
    slots: Vec<Slot>,
    settings: OptimizerSettings,
    total_steps: i64,
    step: i64,
}

impl Optimizer {
    /// AdamW over every trainable variable of `vs`, for a run of `total_steps` (the cosine's length).
    pub fn new(vs: &nn::VarStore, settings: &OptimizerSettings, total_steps: i64) -> Result<Self, tch::TchError> {
        let trainable: Vec<Tensor> = vs.trainable_variables();
        let mut slots: Vec<Slot> = vs
            .variables()
            .into_iter()
            .filter(|(_, t)| trainable.iter().any(|p| p.data_ptr() == t.data_ptr()))
            .map(|(name, param)| Slot { m: param.zeros_like(), v: param.zeros_like(), name, param })
            .collect();
        slots.sort_by(|a, b| a.name.cmp(&b.name));
        Ok(Self { slots, settings: settings.clone(), total_steps: total_steps.max(1), step: 0 })
    }

    /// Learning rate at `step`: linear warm-up to the peak, then cosine decay to 0 at `total_steps`.
    pub fn learning_rate_at(&self, step: i64) -> f64 {
        let peak = self.settings.learning_rate;
        let warm = self.settings.warmup_steps.min(self.total_steps / 2).max(0);
        if step < warm {
            return peak * (step + 1) as f64 / warm as f64;
        }
        let progress = (step - warm) as f64 / (self.total_steps - warm).max(1) as f64;
        peak * 0.5 * (1.0 + (std::f64::consts::PI * progress.min(1.0)).cos())
    }

    /// Updates taken so far.
    pub fn steps_taken(&self) -> i64 {
        self.step
    }

    /// One update from `loss`.
    pub fn step(&mut self, loss: &Tensor) -> Update {
        match self.step_with(loss, |_| Ok::<(), std::convert::Infallible>(())) {
            Ok(update) => update,
            Err(never) => match never {},
        }
    }

    /// One update from `loss`, with `sync` given the gradients (in place) after the backward pass and
    /// before clipping and AdamW: data-parallel training averages them over the ranks there.
    pub fn step_with<E>(&mut self, loss: &Tensor, sync: impl FnOnce(&[Tensor]) -> Result<(), E>) -> Result<Update, E> {
        for s in &mut self.slots {
            s.param.zero_grad();
        }
        loss.backward();
        // One pass over the slots: the variables that took part in the loss, with their gradients.
        let (mut params, mut grads, mut m, mut v) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for s in &self.slots {
            let g = s.param.grad();
            if g.defined() {
                params.push(s.param.as_ptr().cast::<Cv>());
                m.push(s.m.as_ptr().cast::<Cv>());
                v.push(s.v.as_ptr().cast::<Cv>());
                grads.push(g);
            }
        }
        sync(&grads)?;
        let lr = self.learning_rate_at(self.step);
        self.step += 1;
        let grad_ptrs: Vec<*const Cv> = grads.iter().map(|g| g.as_ptr().cast()).collect();
        let s = &self.settings;
        let mut grad_norm = 0.0;
        // SAFETY: every pointer is a live tch tensor (`self.slots` and `grads` outlive the call), the four
        // arrays hold `params.len()` entries each, and `norm` is a valid out-parameter.
        let status = unsafe {
            pf_fused_adamw(
                params.as_ptr(),
                grad_ptrs.as_ptr(),
                m.as_ptr(),
                v.as_ptr(),
                params.len() as i64,
                self.step,
                lr,
                s.beta1,
                s.beta2,
                s.weight_decay,
                EPS,
                s.grad_clip_norm,
                &mut grad_norm,
            )
        };
        // The variables and moments are the optimiser's own float tensors, so a failure is a bug.
        check(status, "AdamW update", "fused_adamw.cpp");
        Ok(Update { learning_rate: lr, grad_norm })
    }

    /// The moments by variable name (`<name>.m`, `<name>.v`) and the step count, for a training state file.
    pub fn state(&self) -> (BTreeMap<String, Tensor>, i64) {
        let mut out = BTreeMap::new();
        for s in &self.slots {
            out.insert(format!("{}.m", s.name), s.m.shallow_clone());
            out.insert(format!("{}.v", s.name), s.v.shallow_clone());
        }
        (out, self.step)
    }

    /// Restores what `state` returned; names the first moment that is missing or reshaped.
    pub fn restore(&mut self, moments: &BTreeMap<String, Tensor>, step: i64) -> Result<(), String> {
        for s in &mut self.slots {
            for (suffix, dst) in [("m", &mut s.m), ("v", &mut s.v)] {
                let key = format!("{}.{suffix}", s.name);
                let src = moments.get(&key).ok_or_else(|| format!("optimiser moment `{key}` is missing"))?;
                if src.size() != dst.size() {
                    return Err(format!("optimiser moment `{key}` has shape {:?}, the model needs {:?}", src.size(), dst.size()));
                }
                tch::no_grad(|| dst.copy_(&src.to_kind(Kind::Float)));
            }
        }
        self.step = step;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warmup_then_cosine_to_zero() {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let _ = vs.root().var("w", &[1], nn::Init::Const(0.0));
        let o = Optimizer::new(&vs, &OptimizerSettings { warmup_steps: 10, ..Default::default() }, 110).unwrap();
        assert!((o.learning_rate_at(9) - 2.5e-4).abs() < 1e-12);
        assert!((o.learning_rate_at(60) - 1.25e-4).abs() < 1e-9);
        assert!(o.learning_rate_at(110) < 1e-12);
    }

    /// Two steps of AdamW on f(w) = sum(w^2), checked against the update written out by hand.
    #[test]
    fn matches_the_adamw_update_by_hand() {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let w = vs.root().var("w", &[2], nn::Init::Const(1.0));
        let s = OptimizerSettings { learning_rate: 0.1, warmup_steps: 0, weight_decay: 0.01, grad_clip_norm: 0.0, ..Default::default() };
        let mut o = Optimizer::new(&vs, &s, 1_000_000).unwrap();
        let (mut p, mut m, mut v) = (1.0f64, 0.0, 0.0);
        for t in 1..=2 {
            o.step(&(&w * &w).sum(Kind::Float));
            let g = 2.0 * p;
            p *= 1.0 - 0.1 * 0.01;
            m = 0.95 * m + 0.05 * g;
            v = 0.999 * v + 0.001 * g * g;
            p -= 0.1 * (m / (1.0 - 0.95f64.powi(t))) / ((v / (1.0 - 0.999f64.powi(t))).sqrt() + EPS);
        }
        assert!((w.double_value(&[0]) - p).abs() < 1e-6, "{} vs {p}", w.double_value(&[0]));
    }

    /// The fused update against AdamW written per variable with tensor operators (what this optimiser
    /// ran before), with the gradient clipped and one variable left without a gradient.
    #[test]
    fn the_fused_update_equals_adamw_per_variable_with_clipping() {
        tch::manual_seed(1);
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let a = vs.root().var("a", &[3, 5], nn::Init::Randn { mean: 0.0, stdev: 1.0 });
        let b = vs.root().var("b", &[7], nn::Init::Randn { mean: 0.0, stdev: 1.0 });
        let idle = vs.root().var("idle", &[2], nn::Init::Const(0.5));
        let s = OptimizerSettings { learning_rate: 0.01, warmup_steps: 0, grad_clip_norm: 0.5, weight_decay: 0.1, ..Default::default() };
        let mut o = Optimizer::new(&vs, &s, 1_000_000).unwrap();
        let (mut pa, mut pb) = (a.detach().copy(), b.detach().copy());
        let (mut moments, mut clipped) = ([(pa.zeros_like(), pa.zeros_like()), (pb.zeros_like(), pb.zeros_like())], 0);
        for t in 1..=3 {
            let loss = |a: &Tensor, b: &Tensor| (a * a * 3.0).sum(Kind::Float) + b.sin().sum(Kind::Float) * 2.0;
            let update = o.step(&loss(&a, &b));
            let (ga, gb) = (pa.detach().set_requires_grad(true), pb.detach().set_requires_grad(true));
            loss(&ga, &gb).backward();
            let grads = [ga.grad(), gb.grad()];
            let total = grads.iter().map(|g| g.norm().double_value(&[]).powi(2)).sum::<f64>().sqrt();
            assert!((update.grad_norm - total).abs() < 1e-5 * total, "update {t}: norm {} against {total}", update.grad_norm);
            let clip = (0.5 / (total + 1e-6)).min(1.0);
            clipped += (clip < 1.0) as i32;
            let lr = o.learning_rate_at(t - 1);
            let (c1, c2) = (1.0 - 0.95f64.powi(t as i32), 1.0 - 0.999f64.powi(t as i32));
            for (p, (g, (m, v))) in [&mut pa, &mut pb].into_iter().zip(grads.iter().zip(moments.iter_mut())) {
                let g = g * clip;
                *p = &*p * (1.0 - lr * 0.1);
                *m = &*m * 0.95 + &g * 0.05;
                *v = &*v * 0.999 + &g * &g * 0.001;
                *p = &*p - (&*m / c1) / ((&*v / c2).sqrt() + EPS) * lr;
            }
        }
        assert!(clipped == 3, "the test must exercise clipping ({clipped} of 3 updates clipped)");
        for (name, ours, reference) in [("a", &a, &pa), ("b", &b, &pb)] {
            let err = (ours - reference).abs().max().double_value(&[]);
            assert!(err < 1e-6, "variable {name}: fused update differs by {err:.2e}");
        }
        assert_eq!(idle.double_value(&[0]), 0.5, "a variable without a gradient must not move");
    }

    /// An update moves every updated variable's version counter, so weights derived from it for the
    /// serving kernels (model/derived_weight.rs) are derived again; a variable without a gradient keeps its.
    #[test]
    fn an_update_moves_the_version_of_each_variable_it_changes() {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let w = vs.root().var("w", &[2], nn::Init::Const(1.0));
        let idle = vs.root().var("idle", &[2], nn::Init::Const(1.0));
        let mut o = Optimizer::new(&vs, &OptimizerSettings { warmup_steps: 0, ..Default::default() }, 100).unwrap();
        let (w0, idle0) = (w.internal_version(), idle.internal_version());
        o.step(&(&w * &w).sum(Kind::Float));
        assert!(w.internal_version() > w0, "version {w0} -> {}", w.internal_version());
        assert_eq!(idle.internal_version(), idle0);
    }

    /// A failure inside the fused kernel comes back as a panic with libtorch's reason, not an abort.
    #[test]
    fn a_variable_the_kernel_cannot_update_is_reported() {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let w = vs.root().var("w", &[2, 3], nn::Init::Const(1.0));
        let mut o = Optimizer::new(&vs, &OptimizerSettings::default(), 10).unwrap();
        o.slots[0].m = Tensor::zeros([3, 2], (Kind::Float, tch::Device::Cpu)).transpose(0, 1); // not contiguous
        let loss = (&w * &w).sum(Kind::Float);
        let err = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| o.step(&loss))).unwrap_err();
        let message = err.downcast_ref::<String>().cloned().unwrap_or_default();
        assert!(message.contains("AdamW update (fused_adamw.cpp)") && message.contains("moment m 0 must be a contiguous"), "{message}");
    }

    #[test]
    fn state_round_trips() {
        let vs = nn::VarStore::new(tch::Device::Cpu);
        let w = vs.root().var("w", &[3], nn::Init::Const(1.0));
        let mut a = Optimizer::new(&vs, &OptimizerSettings::default(), 100).unwrap();
        a.step(&(&w * &w).sum(Kind::Float));
        let (moments, step) = a.state();
        let mut b = Optimizer::new(&vs, &OptimizerSettings::default(), 100).unwrap();
        b.restore(&moments, step).unwrap();
        assert_eq!(b.steps_taken(), 1);
        assert!(b.state().0["w.v"].allclose(&moments["w.v"], 0.0, 0.0, false));
        let mut bad = BTreeMap::new();
        bad.insert("w.m".to_string(), Tensor::zeros([2], (Kind::Float, tch::Device::Cpu)));
        assert!(b.restore(&bad, 1).unwrap_err().contains("w.m"));
    }
}
