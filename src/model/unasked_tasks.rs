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

use super::completion::{CompletionRule, CompletionWatch};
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
    /// The task's name in reports: its first training instruction.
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
    watches: Vec<CompletionWatch>,
    /// Unasked tasks completed, by index, in the order they were seen done.
    completed: Vec<usize>,
}

impl UnaskedWatch {
    /// A watch on `tasks` learned tasks, of which the instruction's steps ask for `asked`, under `rule`'s
    /// `unasked_confirmations`.
    pub fn new(tasks: usize, asked: &[usize], rule: CompletionRule) -> Self {
        let asked = (0..tasks).map(|i| asked.contains(&i)).collect();
        Self { asked, watches: vec![CompletionWatch::new(rule.for_unasked()); tasks], completed: Vec::new() }
    }

    /// Feeds one decision's per-task p(done) (LearnedTasks::per_task); returns the unasked tasks this
    /// decision saw completed. A task already done when the instruction arrived is never seen not
    /// done, so it never counts.
    pub fn observe(&mut self, p: &[f64]) -> Vec<usize> {
        let mut new = Vec::new();
        for (i, w) in self.watches.iter_mut().enumerate() {
            let done = w.update(p.get(i).copied().unwrap_or(f64::NAN));
            if done && !self.asked[i] && !self.completed.contains(&i) {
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
    fn only_a_task_no_step_asked_for_seen_going_from_not_done_to_done_counts_once() {
        let rule = CompletionRule { threshold: 0.5, confirmations: 1, unasked_confirmations: 2 };
        // Tasks: 0 asked, 1 unasked, 2 unasked but already done when the instruction came.
        let mut w = UnaskedWatch::new(3, &[0], rule);
        let frames = [
            [0.1, 0.1, 0.9],
            [0.9, 0.2, 0.9],
            [0.9, 0.8, 0.9],
            [0.9, 0.9, 0.9],
            [0.9, 0.9, 0.9],
            [0.9, 0.1, 0.9],
            [0.9, 0.9, 0.9],
            [0.9, 0.9, 0.9],
        ];
        let seen: Vec<Vec<usize>> = frames.iter().map(|p| w.observe(p)).collect();
        assert_eq!(seen[3], vec![1], "{seen:?}");
        assert!(
            seen.iter().enumerate().all(|(i, s)| i == 3 || s.is_empty()),
            "counted once, the asked and the already-done tasks never: {seen:?}"
        );
        assert_eq!(w.completed(), &[1]);
        let mut nan = UnaskedWatch::new(2, &[], rule);
        assert!((0..5).all(|_| nan.observe(&[f64::NAN]).is_empty()), "NaN and missing values are never done");
    }
}
