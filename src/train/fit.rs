//! The plain training loop: AdamW over a policy, one batch per update, for the demo, the benchmark and
//! the tests. The trainer (run.rs) adds checkpoints, validation, EMA and resume around the same steps.

use crate::data::synthetic::SyntheticPlay;
use crate::model::conditioning::Observation;
use crate::model::policy::{LossTerms, PlayFusionPolicy};
use crate::optimizer::{Optimizer, OptimizerSettings};
use tch::Tensor;

/// Trains `policy` on `play` (normalisers fitted to it first); calls `on_step(step, terms, lr)` after
/// each update.
pub fn fit(
    policy: &mut PlayFusionPolicy,
    play: &SyntheticPlay,
    steps: i64,
    batch: i64,
    settings: &OptimizerSettings,
    on_step: impl FnMut(i64, &LossTerms, f64),
) -> Result<(), anyhow::Error> {
    policy.fit_normalizers(&play.all_actions(), &play.all_states());
    fit_batches(policy, steps, settings, |_| play.batch(batch), on_step)
}

/// `steps` updates, each on the batch `next_batch(step)` gives.
pub fn fit_batches(
    policy: &mut PlayFusionPolicy,
    steps: i64,
    settings: &OptimizerSettings,
    mut next_batch: impl FnMut(i64) -> (Observation, Tensor),
    mut on_step: impl FnMut(i64, &LossTerms, f64),
) -> Result<(), anyhow::Error> {
    let mut opt = Optimizer::new(&policy.vs, settings, steps)?;
    for step in 0..steps {
        let (obs, actions) = next_batch(step);
        let terms = policy.loss(&obs, &actions)?;
        let lr = opt.step(&terms.total);
        on_step(step, &terms, lr);
    }
    Ok(())
}
