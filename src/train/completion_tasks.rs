//! What the completion detector learns about tasks beyond a recording's own annotations.
//!
//! **Other-task pairs.** A recording's annotations say when each of its tasks was done, but nothing of
//! the tasks it never did. Without them, p(done) for an instruction whose task a scene never saw is
//! unconstrained, and the detector read "done" for tasks nobody touched (on a held-out kitchen
//! recording, every burner within 8 s). If the annotations list every task done in a recording, an
//! instruction that is surely none of them is not done anywhere in it. "Surely none" is conservative:
//! not within `same_task_cosine` of any of the recording's single-step instructions in
//! all-MiniLM-L6-v2 space, and not on the language code of any of them. Paraphrases are often far
//! apart in that space, so the cosine bound is low (0.5); different tasks are often near ("rotate the
//! bottom burner knob" and "rotate the top burner knob" at 0.96), and those pairs are left unlabelled.
//!
//! **Task groups.** Which training instructions name one task, read from the trained detector: a
//! recording's last scene shows every task it completed (play tasks stay done), so two instructions of
//! one task are done on the same recordings' last scenes and two of different tasks are not. Grouped by
//! agreement (`GROUP_AGREEMENT`) over the training recordings, the groups go into the detector's
//! report; the node watches each group for completions no step asked for (model/unasked_tasks.rs).

use crate::data::batch::BatchBuilder;
use crate::data::play_set::PlaySet;
use crate::data::windows::Window;
use crate::model::completion::{CompletionDetector, CompletionRule, CompletionWatch};
use crate::model::instruction_plan;
use rand::SeedableRng;
use std::collections::{BTreeMap, HashMap};
use tch::{Device, Tensor};

/// Share of the training recordings' last scenes on which two instructions must agree (done or not,
/// at p 0.5) to name one task.
pub const GROUP_AGREEMENT: f64 = 0.9;

/// The single-step instructions of the dataset and the relation "may name the same task".
pub struct InstructionTasks<'a> {
    pub singles: Vec<String>,
    embeddings: &'a BTreeMap<String, Vec<f32>>,
    codes: HashMap<String, i64>,
    same_task_cosine: f64,
}

impl<'a> InstructionTasks<'a> {
    /// `codes`: the policy's language code of each instruction (empty without a language VQ).
    pub fn new(all: &[String], embeddings: &'a BTreeMap<String, Vec<f32>>, codes: HashMap<String, i64>, same_task_cosine: f64) -> Self {
        let singles = all.iter().filter(|t| instruction_plan::steps(t).len() == 1 && embeddings.contains_key(*t)).cloned().collect();
        Self { singles, embeddings, codes, same_task_cosine }
    }

    /// Whether `a` and `b` may name the same task: near in MiniLM space, or on one language code.
    pub fn may_be_same(&self, a: &str, b: &str) -> bool {
        let cos = match (self.embeddings.get(a), self.embeddings.get(b)) {
            (Some(x), Some(y)) => x.iter().zip(y).map(|(p, q)| (p * q) as f64).sum::<f64>(),
            _ => 1.0,
        };
        cos >= self.same_task_cosine || matches!((self.codes.get(a), self.codes.get(b)), (Some(x), Some(y)) if x == y)
    }

    /// The single-step instructions surely not done in a recording whose single-step segments name `done`.
    pub fn surely_other(&self, done: &[&str]) -> Vec<&str> {
        self.singles.iter().map(String::as_str).filter(|x| done.iter().all(|d| !self.may_be_same(x, d))).collect()
    }
}

/// Every `stride`-th step of episode `e` paired with an instruction surely not done in it, taking
/// those instructions in turn (so each is paired with scenes all through the recording).
pub fn other_task_pairs(set: &PlaySet, e: usize, stride: usize, tasks: &InstructionTasks) -> Vec<Window> {
    let ep = &set.episodes[e];
    let done: Vec<&str> =
        ep.index.segments.iter().filter(|s| instruction_plan::steps(&s.instruction).len() == 1).map(|s| s.instruction.as_str()).collect();
    let others = tasks.surely_other(&done);
    if others.is_empty() {
        return Vec::new();
    }
    (0..ep.index.steps)
        .step_by(stride.max(1))
        .enumerate()
        .map(|(k, step)| Window { episode: e, step, instruction: others[(k * 7 + e) % others.len()].to_string() })
        .collect()
}

/// p(done) of every instruction of `texts` in the scene of `w` (its own instruction unused).
fn scene_probabilities(detector: &mut CompletionDetector, builder: &BatchBuilder, w: &Window, texts: &Tensor, device: Device) -> Vec<f64> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(0);
    let (obs, _) = builder.build(&[w], 0, &mut rng).to_tensors(builder.model, device);
    detector.probabilities_for(&obs, &texts.to_device(device))
}

fn embeddings_of(texts: &[String], embeddings: &BTreeMap<String, Vec<f32>>) -> Tensor {
    Tensor::stack(&texts.iter().map(|t| Tensor::from_slice(&embeddings[t])).collect::<Vec<_>>(), 0)
}

/// Groups `tasks.singles` into tasks by their done-pattern over the last scenes of `ids`.
pub fn task_groups(
    detector: &mut CompletionDetector,
    builder: &BatchBuilder,
    ids: &[usize],
    tasks: &InstructionTasks,
    device: Device,
) -> Vec<Vec<String>> {
    if tasks.singles.is_empty() {
        return Vec::new();
    }
    let texts = embeddings_of(&tasks.singles, tasks.embeddings);
    let patterns: Vec<Vec<bool>> = ids
        .iter()
        .map(|&e| {
            let last =
                Window { episode: e, step: builder.set.episodes[e].index.steps.saturating_sub(1), instruction: tasks.singles[0].clone() };
            scene_probabilities(detector, builder, &last, &texts, device).iter().map(|&p| p >= 0.5).collect()
        })
        .collect();
    let n = tasks.singles.len();
    let agree = |i: usize, j: usize| patterns.iter().filter(|p| p[i] == p[j]).count() as f64 / patterns.len().max(1) as f64;
    // Union-find over instruction pairs that agree.
    let mut parent: Vec<usize> = (0..n).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for i in 0..n {
        for j in i + 1..n {
            if agree(i, j) >= GROUP_AGREEMENT {
                let (a, b) = (root(&mut parent, i), root(&mut parent, j));
                parent[a.max(b)] = a.min(b);
            }
        }
    }
    let mut groups: Vec<Vec<String>> = Vec::new();
    let mut of_root: HashMap<usize, usize> = HashMap::new();
    for i in 0..n {
        let r = root(&mut parent, i);
        let g = *of_root.entry(r).or_insert_with(|| {
            groups.push(Vec::new());
            groups.len() - 1
        });
        groups[g].push(tasks.singles[i].clone());
    }
    groups
}

/// How often the node's rule would report a task nobody did, on held-out recordings: each recording
/// watched from start to end (every `stride`-th step) for every instruction surely not done in it.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct UnaskedFires {
    /// (recording, instruction) pairs watched.
    pub watched: usize,
    /// Of those, how many the rule fired on.
    pub fired: usize,
    /// Mean p(done) over every step of every watched pair.
    pub mean_p: f64,
}

pub fn unasked_fires(
    detector: &mut CompletionDetector,
    builder: &BatchBuilder,
    ids: &[usize],
    stride: usize,
    tasks: &InstructionTasks,
    rule: CompletionRule,
    device: Device,
) -> UnaskedFires {
    let mut out = UnaskedFires::default();
    let (mut p_sum, mut p_n) = (0.0, 0usize);
    for &e in ids {
        let ep = &builder.set.episodes[e];
        let done: Vec<&str> = ep
            .index
            .segments
            .iter()
            .filter(|s| instruction_plan::steps(&s.instruction).len() == 1)
            .map(|s| s.instruction.as_str())
            .collect();
        let others: Vec<String> = tasks.surely_other(&done).into_iter().map(String::from).collect();
        if others.is_empty() {
            continue;
        }
        let texts = embeddings_of(&others, tasks.embeddings);
        let mut watches = vec![CompletionWatch::new(rule); others.len()];
        let mut fired = vec![false; others.len()];
        for step in (0..ep.index.steps).step_by(stride.max(1)) {
            let w = Window { episode: e, step, instruction: others[0].clone() };
            for (i, p) in scene_probabilities(detector, builder, &w, &texts, device).into_iter().enumerate() {
                fired[i] |= watches[i].update(p);
                p_sum += p;
                p_n += 1;
            }
        }
        out.watched += others.len();
        out.fired += fired.iter().filter(|&&f| f).count();
    }
    out.mean_p = p_sum / p_n.max(1) as f64;
    out
}
