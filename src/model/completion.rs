//! The completion detector: p(done | images, joint state, instruction), whether the task an instruction
//! names is complete in what the robot sees now. Not in the paper; the node uses it to run a compound
//! instruction one step at a time (instruction_plan.rs) and to report when a task looks done. It sees
//! the same inputs as the policy through the same condition g (conditioning.rs, the language VQ off so
//! paraphrases stay apart). The logit is bilinear, <h(g), u(z_l)> / sqrt(width) + b: a head reads the
//! scene, and the instruction chooses which part of that reading counts. A plain MLP on g learned
//! "a task was just completed" whatever the instruction (it fired for the next step of a plan right
//! after the previous one finished); the product forces the answer to depend on the instruction.
//! Trained from the hindsight annotations alone (train/completion.rs): a segment's task is done from
//! its end on and not done before.

use super::conditioning::{Conditioning, Observation};
use super::normalizer::LimitsNormalizer;
use crate::model::config::ModelConfig;
use std::collections::BTreeMap;
use tch::{nn, nn::Module, Device, Kind, Tensor};

pub struct CompletionDetector {
    pub config: ModelConfig,
    pub vs: nn::VarStore,
    pub conditioning: Conditioning,
    head: nn::Sequential,
    /// u(z_l): the instruction's weighting of the head's features.
    selector: nn::Sequential,
    bias: nn::Linear,
    pub hidden_dim: i64,
}

impl CompletionDetector {
    /// A detector for observations of `policy_config`'s shape, randomly initialised.
    pub fn new(policy_config: &ModelConfig, hidden_dim: i64, device: Device) -> Self {
        let mut config = policy_config.clone();
        config.language.vq.enabled = false;
        let vs = nn::VarStore::new(device);
        let root = vs.root();
        let conditioning = Conditioning::new(&root / "cond", &config);
        let head = nn::seq()
            .add(nn::linear(&root / "head" / 0, conditioning.dim(), hidden_dim, Default::default()))
            .add_fn(|x| x.mish())
            .add(nn::linear(&root / "head" / 1, hidden_dim, hidden_dim, Default::default()));
        let e = config.language.embedding_dim;
        let selector = nn::seq()
            .add(nn::linear(&root / "selector" / 0, e, hidden_dim, Default::default()))
            .add_fn(|x| x.mish())
            .add(nn::linear(&root / "selector" / 1, hidden_dim, hidden_dim, Default::default()));
        let bias = nn::linear(&root / "bias", e, 1, Default::default());
        Self { config, vs, conditioning, head, selector, bias, hidden_dim }
    }

    /// Copies every condition weight (`cond.*`: visual encoders, language MLP) whose name and shape
    /// match from a policy checkpoint's tensors: a warm start from what the policy learned to see.
    /// Returns how many tensors were copied.
    pub fn warm_start(&mut self, tensors: &BTreeMap<String, Tensor>, state_normalizer: &LimitsNormalizer) -> usize {
        self.conditioning.state_normalizer = state_normalizer.clone();
        let mut copied = 0;
        tch::no_grad(|| {
            for (name, var) in self.vs.variables() {
                if let Some(t) = tensors.get(&name).filter(|t| name.starts_with("cond.") && t.size() == var.size()) {
                    let mut var = var.shallow_clone();
                    var.copy_(&t.to_device(var.device()));
                    copied += 1;
                }
            }
        });
        copied
    }

    /// Logits \[B\] (train: with gradients).
    pub fn logits(&mut self, obs: &Observation, train: bool) -> Tensor {
        let g = self.conditioning.forward(obs, train).g;
        self.logits_of(&g, &obs.instruction)
    }

    /// <h(g), u(z_l)> / sqrt(width) + b(z_l) for conditions `g` [B, dim] and instructions `z_l` [B, e].
    fn logits_of(&self, g: &Tensor, z_l: &Tensor) -> Tensor {
        let (h, u) = (self.head.forward(g), self.selector.forward(z_l));
        (h * u).sum_dim_intlist([-1i64].as_slice(), false, Kind::Float) / (self.hidden_dim as f64).sqrt()
            + self.bias.forward(z_l).view([-1])
    }

    /// Binary cross-entropy against `done` \[B\] in {0, 1}.
    pub fn loss(&mut self, obs: &Observation, done: &Tensor) -> Tensor {
        self.logits(obs, true).binary_cross_entropy_with_logits::<Tensor>(&done.to_kind(Kind::Float), None, None, tch::Reduction::Mean)
    }

    /// p(done) per batch element.
    pub fn probability(&mut self, obs: &Observation) -> Vec<f64> {
        tch::no_grad(|| Vec::<f64>::try_from(&self.logits(obs, false).sigmoid().to_kind(Kind::Double)).unwrap_or_default())
    }

    /// p(done) of each of K instructions `z_l` [K, embedding_dim] in one scene (`obs`, a batch of 1,
    /// its own instruction unused): the scene is encoded once.
    pub fn probabilities_for(&mut self, obs: &Observation, z_l: &Tensor) -> Vec<f64> {
        tch::no_grad(|| {
            let g = self.conditioning.forward_instructions(obs, z_l);
            Vec::<f64>::try_from(&self.logits_of(&g, z_l).sigmoid().to_kind(Kind::Double)).unwrap_or_default()
        })
    }
}

/// The rule that turns per-decision probabilities into "this step is done": the watch arms once p has
/// been below `threshold` (the step was seen not done, so a task that only looks done because another
/// one just finished does not count), then fires after `confirmations` decisions in a row at or above it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CompletionRule {
    /// p(done) at or above this counts as done (docs/instructions.md "Sequences" gives the held-out sweep behind 0.9).
    pub threshold: f64,
    /// Decisions in a row at or above the threshold before the step counts as done.
    pub confirmations: usize,
    /// A task no step asked for (model/unasked_tasks.rs) counts as done once it has read at or above
    /// the threshold for this long, in observation time (seconds): a done task stays done, and a
    /// reading that only passes by (the arm near a knob) should not count, however often the node plans.
    pub unasked_hold_s: f64,
}

impl Default for CompletionRule {
    fn default() -> Self {
        Self { threshold: 0.9, confirmations: 3, unasked_hold_s: 5.0 }
    }
}

/// One step's watch under a rule; a new step needs a new watch.
#[derive(Debug, Clone)]
pub struct CompletionWatch {
    rule: CompletionRule,
    armed: bool,
    run: usize,
}

impl CompletionWatch {
    pub fn new(rule: CompletionRule) -> Self {
        Self { rule, armed: false, run: 0 }
    }

    /// Feeds one decision's p(done); true once the step counts as done (and from then on).
    pub fn update(&mut self, p: f64) -> bool {
        if p.is_nan() || p < self.rule.threshold {
            // Below the threshold, or NaN (a failed forward pass): never counts as done.
            self.armed = true;
            self.run = 0;
        } else if self.armed {
            self.run += 1;
        }
        self.armed && self.run >= self.rule.confirmations.max(1)
    }
}

#[cfg(test)]
mod tests {
    use super::{CompletionRule, CompletionWatch};

    #[test]
    fn fires_only_after_seeing_the_step_not_done_then_done_for_long_enough() {
        let mut w = CompletionWatch::new(CompletionRule { threshold: 0.5, confirmations: 3, ..Default::default() });
        let fired: Vec<bool> = [0.9, 0.9, 0.9, 0.9, 0.2, 0.8, 0.8, 0.3, 0.7, 0.7, 0.7, 0.1].iter().map(|&p| w.update(p)).collect();
        assert_eq!(fired.iter().position(|&f| f), Some(10), "{fired:?}");
        assert!(!fired[11], "a later low reading re-arms the watch: {fired:?}");
        let mut w = CompletionWatch::new(CompletionRule { threshold: 0.5, confirmations: 1, ..Default::default() });
        assert!(!w.update(0.1) && !w.update(f64::NAN), "NaN is not done");
    }
}
