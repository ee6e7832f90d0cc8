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
    /// Since when (observation time, s) the measured arm has been within tolerance of the ready pose on
    /// that way (the pose is held `settle_s` before the step is planned).
    pub at_pose_since_s: Option<f64>,
    /// Since when (observation time, s) the policy has been planning the current step: from its first
    /// request after any way to the ready pose (None until then).
    pub step_since_s: Option<f64>,
    /// How often the current step was given up and tried again (`retry_if_stuck`), and the whole
    /// instruction's count.
    pub step_retries: u32,
    pub retries: u32,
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
            at_pose_since_s: None,
            step_since_s: None,
            step_retries: 0,
            retries: 0,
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
        (self.step_since_s, self.step_retries) = (None, 0);
        true
    }

    /// At observation time `t_s`: whether the current step, planned by the policy for `after_s`
    /// without being seen done, is given up to be tried again (at most `max_retries` times). The
    /// planner then sends the arm to the ready pose (control/ready_pose.rs), and the step's clock starts
    /// over. Never while on the way there, once the plan is done, or with `after_s` 0.
    pub fn retry_if_stuck(&mut self, t_s: f64, after_s: f64, max_retries: u32) -> bool {
        if self.done || self.returning_since_s.is_some() || after_s <= 0.0 {
            return false;
        }
        let since = *self.step_since_s.get_or_insert(t_s);
        if t_s - since < after_s || self.step_retries >= max_retries {
            return false;
        }
        self.step_retries += 1;
        self.retries += 1;
        self.step_since_s = None;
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

    #[test]
    fn a_step_not_seen_done_in_time_is_tried_again_at_most_max_retries_times_and_a_new_step_starts_afresh() {
        let rule = CompletionRule { threshold: 0.5, confirmations: 1, ..Default::default() };
        let mut plan = StepPlan::new("open the microwave, then move the kettle", 1, rule);
        assert!(!plan.retry_if_stuck(3.0, 0.0, 2), "0 s: never");
        assert!(!plan.retry_if_stuck(3.0, 10.0, 2), "its clock starts at its first request");
        assert!(!plan.retry_if_stuck(12.9, 10.0, 2));
        assert!(plan.retry_if_stuck(13.0, 10.0, 2));
        plan.returning_since_s = Some(13.0);
        assert!(!plan.retry_if_stuck(40.0, 10.0, 2), "not while on the way to the ready pose");
        plan.returning_since_s = None;
        assert!(!plan.retry_if_stuck(41.0, 10.0, 2), "the clock restarts after the way back");
        assert!(plan.retry_if_stuck(51.0, 10.0, 2));
        assert!(!plan.retry_if_stuck(52.0, 10.0, 2));
        assert!(!plan.retry_if_stuck(80.0, 10.0, 2), "2 retries are all: the policy keeps at it");
        assert_eq!((plan.step_retries, plan.retries), (2, 2));
        assert!(!plan.observe(0.1));
        assert!(plan.observe(0.9), "the step is seen done");
        assert_eq!((plan.step_retries, plan.retries, plan.step_since_s), (0, 2, None));
        assert!(!plan.retry_if_stuck(81.0, 10.0, 2));
        assert!(plan.retry_if_stuck(91.0, 10.0, 2), "the new step has its own retries");
        assert!(!plan.observe(0.1) && !plan.observe(0.9) && plan.done, "the last step is done");
        plan.step_since_s = Some(0.0);
        assert!(!plan.retry_if_stuck(500.0, 10.0, 5), "nothing is tried again once the plan is done");
    }
}
