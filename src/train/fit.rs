//! The plain training loop: AdamW over a policy (PlayFusion, or a baseline), one batch per update, for
//! the demo, the benchmark and the tests. The trainer (run.rs) adds checkpoints, validation, EMA and resume around the same steps.

use crate::data::synthetic::SyntheticPlay;
use crate::model::baselines::{Baseline, BaselineLoss};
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
        let lr = opt.step(&terms.total).learning_rate;
        on_step(step, &terms, lr);
    }
    Ok(())
}

/// `fit` for a baseline (GCBC, C-BeT, Play-LMP): its data-derived parts fitted to `play` first, then
/// `steps` updates; calls `on_step(step, loss, lr)` after each.
pub fn fit_baseline(
    policy: &mut dyn Baseline,
    play: &SyntheticPlay,
    steps: i64,
    batches: impl Fn(i64) -> (Observation, Tensor),
    settings: &OptimizerSettings,
    mut on_step: impl FnMut(i64, &BaselineLoss, f64),
) -> Result<(), anyhow::Error> {
    policy.fit_data(&play.all_actions(), &play.all_states());
    let mut opt = Optimizer::new(&policy.core().vs, settings, steps)?;
    for step in 0..steps {
        let (obs, actions) = batches(step);
        let loss = policy.loss(&obs, &actions, true)?;
        let lr = opt.step(&loss.total).learning_rate;
        on_step(step, &loss, lr);
    }
    Ok(())
}
