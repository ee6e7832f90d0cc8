//! Where the node is in a compound instruction: the step executing, and the watch that moves on to the
//! next step when the completion detector (completion.rs) sees the current one done. The steps
//! themselves come from instruction_steps.rs.

use super::completion::{CompletionRule, CompletionWatch};
pub use super::instruction_steps::steps;
use super::unasked_tasks::UnaskedWatch;

/// Where the node is in one instruction's steps: the step executing and the watch on its completion.
#[derive(Debug, Clone)]
pub struct StepPlan {
    pub instruction: String,
    /// Which receipt of the instruction this plan is for (the node counts instructions received).
    pub version: u64,
    pub steps: Vec<String>,
    pub current: usize,
    /// The detector confirmed the last step: the whole instruction is done.
    pub done: bool,
    /// The watch on every learned task no step asks for (unasked_tasks.rs; None: not watched).
    pub unasked: Option<UnaskedWatch>,
    /// What the node reports of those completed so far, in order.
    pub unasked_names: Vec<String>,
    /// Since when (observation time, s) the arm has been on its way to the ready pose before the
    /// current step is planned (control/ready_pose.rs): set by the planner when a step changes, cleared
    /// when the pose is reached or the way there times out.
    pub returning_since_s: Option<f64>,
    watch: CompletionWatch,
    rule: CompletionRule,
}

impl StepPlan {
    pub fn new(instruction: &str, version: u64, rule: CompletionRule) -> Self {
        Self::with_steps(instruction, version, rule, steps(instruction))
    }

    /// A plan over given steps (read with a task recogniser: instruction_steps::steps_with).
    pub fn with_steps(instruction: &str, version: u64, rule: CompletionRule, steps: Vec<String>) -> Self {
        assert!(!steps.is_empty(), "a plan has at least one step");
        Self {
            instruction: instruction.to_string(),
            version,
            steps,
            current: 0,
            done: false,
            unasked: None,
            unasked_names: Vec::new(),
            returning_since_s: None,
            watch: CompletionWatch::new(rule),
            rule,
        }
    }

    pub fn step(&self) -> &str {
        &self.steps[self.current]
    }

    pub fn is_last(&self) -> bool {
        self.current + 1 == self.steps.len()
    }

    /// Feeds the current step's p(done); moves to the next step when the watch fires. The last step
    /// is never left: the policy keeps executing it, and its firing marks the plan `done`. True if the
    /// step changed.
    pub fn observe(&mut self, p_done: f64) -> bool {
        if !self.watch.update(p_done) {
            return false;
        }
        if self.is_last() {
            self.done = true;
            return false;
        }
        self.current += 1;
        self.watch = CompletionWatch::new(self.rule);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::StepPlan;
    use crate::model::completion::CompletionRule;

    #[test]
    fn a_plan_advances_when_its_step_is_seen_done_and_stays_on_the_last() {
        let mut plan = StepPlan::new(
            "open the microwave, then move the kettle",
            1,
            CompletionRule { threshold: 0.5, confirmations: 2, ..Default::default() },
        );
        assert_eq!(plan.step(), "open the microwave");
        let changed: Vec<bool> = [0.9, 0.1, 0.9, 0.9, 0.1, 0.9, 0.9, 0.9].iter().map(|&p| plan.observe(p)).collect();
        assert_eq!(changed, vec![false, false, false, true, false, false, false, false]);
        assert_eq!(plan.step(), "move the kettle");
        assert!(plan.is_last());
    }
}
