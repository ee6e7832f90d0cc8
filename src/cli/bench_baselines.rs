//! The baselines' costs in `playfusion bench`: one training step and one chunk per policy (GCBC, C-BeT,
//! Play-LMP) at the same model preset and batch as PlayFusion's figures, medians over repeated runs.

use crate::data::synthetic::SyntheticPlay;
use crate::model::baselines::{BaselineKind, BaselineSettings};
use crate::model::config::ModelConfig;
use crate::optimizer::OptimizerSettings;
use crate::train::fit::fit_baseline;
use crate::util::stats::{median, time_ms};
use std::time::Instant;
use tch::Device;

#[derive(Debug, Clone, serde::Serialize)]
pub struct BaselineBench {
    pub policy: &'static str,
    pub parameters: i64,
    pub train_step_ms_median: f64,
    /// One chunk for one observation (C-BeT: H autoregressive transformer passes; GCBC and Play-LMP:
    /// one forward pass).
    pub chunk_ms_median: f64,
}

/// Each baseline with its default settings (`config/train/*.yaml` sections), untrained: the costs do not
/// depend on the weights.
pub fn measure(play: &SyntheticPlay, config: &ModelConfig, batch: i64, train_iters: usize, sample_iters: usize) -> Vec<BaselineBench> {
    BaselineKind::ALL
        .into_iter()
        .map(|kind| {
            let mut policy = kind.build(config, &BaselineSettings::default(), Device::Cpu);
            // Batches drawn beforehand, so each timed update is the loss, backward and AdamW step alone.
            let batches: Vec<_> = (0..=train_iters).map(|_| play.batch(batch)).collect();
            let (mut steps, mut last) = (Vec::new(), Instant::now());
            let next = |i: i64| (batches[i as usize].0.shallow_clone(), batches[i as usize].1.shallow_clone());
            fit_baseline(policy.as_mut(), play, batches.len() as i64, next, &OptimizerSettings::default(), |i, _, _| {
                if i > 0 {
                    steps.push(last.elapsed().as_secs_f64() * 1e3); // the first update is the warm-up
                }
                last = Instant::now();
            })
            .expect("synthetic batches match the config");
            let obs = play.observation(0, 1);
            let chunks: Vec<f64> = (0..=sample_iters).map(|i| time_ms(|| drop(policy.predict(&obs, Some(i as i64))))).skip(1).collect();
            let parameters = policy.core().vs.trainable_variables().iter().map(|t| t.numel() as i64).sum();
            BaselineBench { policy: kind.name(), parameters, train_step_ms_median: median(&steps), chunk_ms_median: median(&chunks) }
        })
        .collect()
}
