//! A compound instruction as the steps it names, in order: "first open the microwave, then move the
//! kettle" is ["open the microwave", "move the kettle"]. Sentence embeddings such as all-MiniLM-L6-v2
//! barely encode word order, so "A, then B" and "B, then A" land on nearly the same vector (measured on
//! the kitchen's held-out pairs: the nearest training instruction of a compound is often the reversed
//! one). Splitting lets the node execute one step at a time and advance when the completion detector
//! (completion.rs) sees the step done. English connectives only; anything else is one step.

use super::completion::{CompletionRule, CompletionWatch};

/// Connectives between steps, longest first so ", and then" is not cut at ", ".
const CONNECTIVES: [&str; 8] =
    [", and after that ", " and after that ", ", after that ", ", and then ", " and then ", ", then ", "; then ", " then "];
/// Words that only announce the first step.
const LEADING: [&str; 2] = ["first ", "first, "];

/// The steps of `instruction`, trimmed, in the order given; a single-step instruction gives itself.
pub fn steps(instruction: &str) -> Vec<String> {
    let mut rest = instruction.trim().to_string();
    let mut out = Vec::new();
    loop {
        let lower = rest.to_lowercase();
        let cut = CONNECTIVES.iter().filter_map(|c| lower.find(c).map(|i| (i, c.len()))).min_by_key(|&(i, len)| (i, usize::MAX - len));
        match cut {
            Some((i, len)) if i > 0 => {
                out.push(rest[..i].to_string());
                rest = rest[i + len..].to_string();
            }
            _ => {
                out.push(rest);
                break;
            }
        }
    }
    let cleaned: Vec<String> = out.into_iter().map(|s| clean(&s)).filter(|s| !s.is_empty()).collect();
    if cleaned.len() <= 1 {
        return vec![instruction.trim().to_string()];
    }
    cleaned
}

fn clean(step: &str) -> String {
    let mut s = step.trim().trim_end_matches(['.', ',', ';', '!']).trim().to_string();
    for lead in LEADING {
        if s.to_lowercase().starts_with(lead) {
            s = s[lead.len()..].trim().to_string();
        }
    }
    s
}

/// Where the node is in one instruction's steps: the step executing and the watch on its completion.
#[derive(Debug, Clone)]
pub struct StepPlan {
    pub instruction: String,
    /// Which receipt of the instruction this plan is for (the node counts instructions received).
    pub version: u64,
    pub steps: Vec<String>,
    pub current: usize,
    watch: CompletionWatch,
    rule: CompletionRule,
}

impl StepPlan {
    pub fn new(instruction: &str, version: u64, rule: CompletionRule) -> Self {
        Self {
            instruction: instruction.to_string(),
            version,
            steps: steps(instruction),
            current: 0,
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
    /// is never left: the policy keeps executing it. True if the step changed.
    pub fn observe(&mut self, p_done: f64) -> bool {
        if self.watch.update(p_done) && !self.is_last() {
            self.current += 1;
            self.watch = CompletionWatch::new(self.rule);
            return true;
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::{steps, StepPlan};
    use crate::model::completion::CompletionRule;

    #[test]
    fn a_plan_advances_when_its_step_is_seen_done_and_stays_on_the_last() {
        let mut plan = StepPlan::new("open the microwave, then move the kettle", 1, CompletionRule { threshold: 0.5, confirmations: 2 });
        assert_eq!(plan.step(), "open the microwave");
        let changed: Vec<bool> = [0.9, 0.1, 0.9, 0.9, 0.1, 0.9, 0.9, 0.9].iter().map(|&p| plan.observe(p)).collect();
        assert_eq!(changed, vec![false, false, false, true, false, false, false, false]);
        assert_eq!(plan.step(), "move the kettle");
        assert!(plan.is_last());
    }

    #[test]
    fn splits_every_compound_form_of_the_kitchen_play() {
        for text in [
            "open the microwave and then move the kettle",
            "open the microwave, then move the kettle",
            "first open the microwave, then move the kettle",
            "open the microwave and after that move the kettle",
            "First open the microwave, and then move the kettle.",
        ] {
            assert_eq!(steps(text), vec!["open the microwave", "move the kettle"], "{text}");
        }
    }

    #[test]
    fn keeps_a_single_step_whole() {
        assert_eq!(steps("  open the microwave "), vec!["open the microwave"]);
        assert_eq!(steps("first things first"), vec!["first things first"]);
        assert_eq!(steps("then"), vec!["then"]);
    }

    #[test]
    fn splits_three_steps_in_order() {
        assert_eq!(
            steps("turn on the light, then open the microwave and then move the kettle"),
            vec!["turn on the light", "open the microwave", "move the kettle"]
        );
    }
}
