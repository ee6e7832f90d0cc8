//! Tasks done that no step asked for. While the node executes an instruction, the completion detector
//! (completion.rs) watches every task the policy learned, not only the current step: a learned task
//! that goes from seen not done to done, and that no step of the instruction names, is an unasked task
//! completed (the slide cabinet opened on the way to the kettle). It is counted and reported, not
//! prevented.
//!
//! A learned task is a group of single-step training instructions that name one task, and its p(done)
//! is the mean of the detector's over them. The groups come from the detector's training report, where
//! instructions done on the same recordings are one task (train/completion_tasks.rs). A detector
//! trained without them falls back to the policy's language codes, one task per code (the paper's
//! discrete skills, language_goal.rs): codes do not mix tasks, but one task may have several codes.
//! A step asks for the task holding its nearest training instruction and every task sharing a
//! language code with the step.

use super::completion::CompletionRule;
use std::collections::BTreeMap;
use tch::Tensor;

/// A training instruction as a task's member: its text, its embedding and its language code (if any).
pub type Member = (String, Vec<f32>, Option<i64>);

/// One learned task: the single-step training instructions that name it, and their language codes.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnedTask {
    pub instructions: Vec<String>,
    pub codes: Vec<i64>,
}

impl LearnedTask {
    /// The task's name where no reading says more: its first training instruction.
    pub fn name(&self) -> &str {
        &self.instructions[0]
    }
}

/// The policy's learned tasks, and every instruction of theirs as one batch for the detector.
pub struct LearnedTasks {
    tasks: Vec<LearnedTask>,
    /// The instructions' embeddings [N, embedding_dim], grouped by task in `tasks` order.
    embeddings: Tensor,
    /// The task of each row of `embeddings`.
    owner: Vec<usize>,
}

impl LearnedTasks {
    /// Tasks from groups of `(text, embedding, language code)`, one group a task, in the given order.
    pub fn new(groups: Vec<Vec<Member>>) -> Self {
        let (mut tasks, mut rows, mut owner) = (Vec::new(), Vec::new(), Vec::new());
        for members in groups.into_iter().filter(|g| !g.is_empty()) {
            let mut codes: Vec<i64> = members.iter().filter_map(|m| m.2).collect();
            codes.sort();
            codes.dedup();
            for (_, e, _) in &members {
                rows.push(Tensor::from_slice(e));
                owner.push(tasks.len());
            }
            tasks.push(LearnedTask { instructions: members.into_iter().map(|m| m.0).collect(), codes });
        }
        let embeddings =
            if rows.is_empty() { Tensor::zeros([0, 0], (tch::Kind::Float, tch::Device::Cpu)) } else { Tensor::stack(&rows, 0) };
        Self { tasks, embeddings, owner }
    }

    /// One task per language code of single-step training instructions `(text, embedding, code)`, in code order.
    pub fn by_code(instructions: Vec<(String, Vec<f32>, i64)>) -> Self {
        let mut groups: BTreeMap<i64, Vec<Member>> = BTreeMap::new();
        for (text, embedding, code) in instructions {
            groups.entry(code).or_default().push((text, embedding, Some(code)));
        }
        Self::new(groups.into_values().collect())
    }

    pub fn tasks(&self) -> &[LearnedTask] {
        &self.tasks
    }

    pub fn len(&self) -> usize {
        self.tasks.len()
    }

    pub fn is_empty(&self) -> bool {
        self.tasks.is_empty()
    }

    /// Every task's instructions' embeddings [N, embedding_dim], for CompletionDetector::probabilities_for.
    pub fn embeddings(&self) -> &Tensor {
        &self.embeddings
    }

    /// The tasks a step asks for: the one holding `instruction` (its nearest training instruction)
    /// and those with an instruction on one of `codes` (the step's own language codes).
    pub fn asked_by(&self, instruction: Option<&str>, codes: &[i64]) -> Vec<usize> {
        (0..self.tasks.len())
            .filter(|&i| {
                let t = &self.tasks[i];
                instruction.is_some_and(|x| t.instructions.iter().any(|y| y == x)) || t.codes.iter().any(|c| codes.contains(c))
            })
            .collect()
    }

    /// The instruction of task `task` with the highest p(done) in `p` (rows of `embeddings`): what a
    /// report names, since one group may hold phrasings the detector cannot tell apart (both burners).
    pub fn surest(&self, task: usize, p: &[f64]) -> &str {
        let rows = self.owner.iter().enumerate().filter(|(_, &t)| t == task).map(|(row, _)| row);
        let first = self.owner.iter().position(|&t| t == task).unwrap_or(0);
        let best = rows.max_by(|&a, &b| p.get(a).unwrap_or(&f64::NAN).total_cmp(p.get(b).unwrap_or(&f64::NAN))).unwrap_or(first);
        &self.tasks[task].instructions[best - first]
    }

    /// Per-task p(done): the mean over each task's instructions of the per-instruction `p` (rows of
    /// `embeddings`). NaN where `p` is short (a failed forward pass): never done.
    pub fn per_task(&self, p: &[f64]) -> Vec<f64> {
        let mut sums = vec![(0.0, 0usize); self.tasks.len()];
        for (row, &task) in self.owner.iter().enumerate() {
            let v = p.get(row).copied().unwrap_or(f64::NAN);
            sums[task].0 += v;
            sums[task].1 += 1;
        }
        sums.into_iter().map(|(s, n)| s / n.max(1) as f64).collect()
    }
}

/// One instruction's watch on every learned task: which ones its steps ask for, and which unasked
/// ones were completed while it ran (each counted once).
#[derive(Debug, Clone)]
pub struct UnaskedWatch {
    asked: Vec<bool>,
    rule: CompletionRule,
    /// Per task: seen below the threshold yet (a task done before the instruction never is).
    armed: Vec<bool>,
    /// Per task: the observation time since which it has read at or above the threshold.
    since: Vec<Option<f64>>,
    /// Unasked tasks completed, by index, in the order they were seen done.
    completed: Vec<usize>,
}

impl UnaskedWatch {
    /// A watch on `tasks` learned tasks, of which the instruction's steps ask for `asked`, under
    /// `rule`'s threshold and `unasked_hold_s`.
    pub fn new(tasks: usize, asked: &[usize], rule: CompletionRule) -> Self {
        let asked = (0..tasks).map(|i| asked.contains(&i)).collect();
        Self { asked, rule, armed: vec![false; tasks], since: vec![None; tasks], completed: Vec::new() }
    }

    /// Feeds one decision's per-task p(done) (LearnedTasks::per_task) on the observation of time
    /// `t_s`; returns the unasked tasks this decision saw completed: read below the threshold once,
    /// then at or above it for `unasked_hold_s`. NaN (a failed forward pass) is never done.
    pub fn observe(&mut self, p: &[f64], t_s: f64) -> Vec<usize> {
        let mut new = Vec::new();
        for i in 0..self.asked.len() {
            let v = p.get(i).copied().unwrap_or(f64::NAN);
            if v.is_nan() || v < self.rule.threshold {
                (self.armed[i], self.since[i]) = (true, None);
                continue;
            }
            if !self.armed[i] {
                continue;
            }
            let since = *self.since[i].get_or_insert(t_s);
            if t_s - since >= self.rule.unasked_hold_s && !self.asked[i] && !self.completed.contains(&i) {
                self.completed.push(i);
                new.push(i);
            }
        }
        new
    }

    /// Every unasked task completed so far, in order.
    pub fn completed(&self) -> &[usize] {
        &self.completed
    }
}

#[cfg(test)]
mod tests {
    use super::{LearnedTasks, UnaskedWatch};
    use crate::model::completion::CompletionRule;

    fn tasks() -> LearnedTasks {
        let e = |x: f32| vec![x, 1.0 - x];
        LearnedTasks::by_code(vec![
            ("open the microwave".into(), e(0.1), 7),
            ("turn on the light".into(), e(0.5), 3),
            ("pull the microwave open".into(), e(0.2), 7),
            ("slide the cabinet open".into(), e(0.9), 12),
        ])
    }

    #[test]
    fn instructions_on_one_language_code_are_one_task_and_its_p_is_their_mean() {
        let t = tasks();
        let names: Vec<&str> = t.tasks().iter().map(|t| t.name()).collect();
        assert_eq!(names, ["turn on the light", "open the microwave", "slide the cabinet open"]);
        assert_eq!(t.tasks()[1].instructions.len(), 2);
        assert_eq!(t.embeddings().size(), [4, 2]);
        assert_eq!(t.asked_by(None, &[7]), vec![1]);
        assert_eq!(t.asked_by(Some("slide the cabinet open"), &[3, 5]), vec![0, 2], "by instruction and by code");
        assert!(t.asked_by(Some("wave at me"), &[5]).is_empty());
        // Rows are grouped by task: light, microwave x2, cabinet.
        let p = t.per_task(&[0.2, 0.8, 1.0, 0.4]);
        assert_eq!(t.surest(1, &[0.2, 0.8, 1.0, 0.4]), "pull the microwave open", "named by the surest of its instructions");
        assert!((p[0] - 0.2).abs() < 1e-12 && (p[1] - 0.9).abs() < 1e-12 && (p[2] - 0.4).abs() < 1e-12, "{p:?}");
        assert!(t.per_task(&[0.2]).iter().skip(1).all(|p| p.is_nan()), "missing probabilities are never done");
    }

    #[test]
    fn groups_from_the_detector_keep_their_order_and_collect_their_codes() {
        let e = vec![1.0, 0.0];
        let t = LearnedTasks::new(vec![
            vec![("open the microwave".into(), e.clone(), Some(31)), ("get the microwave open".into(), e.clone(), Some(53))],
            vec![],
            vec![("turn on the light".into(), e, None)],
        ]);
        assert_eq!(t.len(), 2);
        assert_eq!(t.tasks()[0].codes, vec![31, 53]);
        assert_eq!(t.asked_by(None, &[53]), vec![0]);
        assert_eq!(t.asked_by(Some("turn on the light"), &[]), vec![1]);
    }

    #[test]
    fn only_a_task_no_step_asked_for_that_reads_done_for_the_hold_counts_once() {
        let rule = CompletionRule { threshold: 0.5, confirmations: 1, unasked_hold_s: 1.0 };
        // Tasks: 0 asked, 1 unasked, 2 unasked but already done when the instruction came, 3 a
        // passing reading (done for 0.5 s only).
        let mut w = UnaskedWatch::new(4, &[0], rule);
        let frames = [
            (0.0, [0.1, 0.1, 0.9, 0.1]),
            (0.5, [0.9, 0.2, 0.9, 0.9]),
            (1.0, [0.9, 0.8, 0.9, 0.9]),
            (1.5, [0.9, 0.9, 0.9, 0.2]),
            (1.6, [0.9, 0.9, 0.9, 0.2]),
            (2.0, [0.9, 0.9, 0.9, 0.2]),
            (2.5, [0.9, 0.1, 0.9, 0.2]),
            (4.0, [0.9, 0.9, 0.9, 0.2]),
            (5.5, [0.9, 0.9, 0.9, 0.2]),
        ];
        let seen: Vec<Vec<usize>> = frames.iter().map(|(t, p)| w.observe(p, *t)).collect();
        assert_eq!(seen[5], vec![1], "task 1 read done from 1.0 s to 2.0 s: {seen:?}");
        assert!(
            seen.iter().enumerate().all(|(i, s)| i == 5 || s.is_empty()),
            "counted once; the asked, the already-done and the passing task never: {seen:?}"
        );
        assert_eq!(w.completed(), &[1]);
        // Many decisions on the same observation time do not make a hold.
        let mut fast = UnaskedWatch::new(1, &[], rule);
        assert!([0.1, 0.9, 0.9, 0.9, 0.9, 0.9].iter().all(|&p| fast.observe(&[p], 3.0).is_empty()));
        let mut nan = UnaskedWatch::new(2, &[], rule);
        assert!((0..5).all(|k| nan.observe(&[f64::NAN], k as f64).is_empty()), "NaN and missing values are never done");
    }
}
