//! The baselines' costs in `playfusion bench`: one training step and one chunk per policy (GCBC, C-BeT,
//! Play-LMP) at the same model preset and batch as PlayFusion's figures, medians over repeated runs.

use crate::data::synthetic::SyntheticPlay;
use crate::model::baselines::{BaselineKind, BaselineSettings};
use crate::model::config::ModelConfig;
use crate::optimizer::{Optimizer, OptimizerSettings};
use crate::util::stats::{median, time_ms};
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
            policy.fit_data(&play.all_actions(), &play.all_states());
            let batches: Vec<_> = (0..=train_iters).map(|_| play.batch(batch)).collect();
            let mut opt = Optimizer::new(&policy.core().vs, &OptimizerSettings::default(), batches.len() as i64).expect("default settings");
            let mut steps: Vec<f64> = batches
                .iter()
                .map(|(o, a)| {
                    time_ms(|| {
                        let loss = policy.loss(o, a, true).expect("synthetic batches match the config");
                        opt.step(&loss.total);
                    })
                })
                .collect();
            steps.remove(0); // the warm-up
            let obs = play.observation(0, 1);
            let chunks: Vec<f64> = (0..=sample_iters).map(|i| time_ms(|| drop(policy.predict(&obs, Some(i as i64))))).skip(1).collect();
            let parameters = policy.core().vs.trainable_variables().iter().map(|t| t.numel() as i64).sum();
            BaselineBench { policy: kind.name(), parameters, train_step_ms_median: median(&steps), chunk_ms_median: median(&chunks) }
        })
        .collect()
}
