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
//! the overlap of those sets of scenes (`group_agreement`, Jaccard, average linkage) over the training
//! recordings, the groups go into the detector's report; the node watches each group for completions no step asked for
//! (model/unasked_tasks.rs).

use crate::data::batch::BatchBuilder;
use crate::data::play_set::PlaySet;
use crate::data::windows::Window;
use crate::model::completion::{CompletionDetector, CompletionRule, CompletionWatch};
use crate::model::instruction_plan;
use rand::SeedableRng;
use std::collections::{BTreeMap, HashMap};
use tch::{Device, Tensor};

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

/// The single-step instructions annotated in a recording: the tasks it completed.
fn done_in(ep: &crate::data::cache::Episode) -> Vec<&str> {
    ep.index.segments.iter().filter(|s| instruction_plan::steps(&s.instruction).len() == 1).map(|s| s.instruction.as_str()).collect()
}

/// Every `stride`-th step of episode `e` paired with an instruction surely not done in it, taking
/// those instructions in turn (so each is paired with scenes all through the recording).
pub fn other_task_pairs(set: &PlaySet, e: usize, stride: usize, tasks: &InstructionTasks) -> Vec<Window> {
    let ep = &set.episodes[e];
    let others = tasks.surely_other(&done_in(ep));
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

/// Groups `tasks.singles` into tasks by the last scenes of `ids` each is done on (p >= 0.5): clusters
/// whose mean Jaccard overlap is at least `agreement`.
pub fn task_groups(
    detector: &mut CompletionDetector,
    builder: &BatchBuilder,
    ids: &[usize],
    tasks: &InstructionTasks,
    agreement: f64,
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
    // Jaccard overlap of the scenes each is done on: one task's instructions are done on the same
    // recordings; two tasks overlap only where both were done. Never done: overlaps nothing.
    let agree = |i: usize, j: usize| {
        let both = patterns.iter().filter(|p| p[i] && p[j]).count();
        let either = patterns.iter().filter(|p| p[i] || p[j]).count();
        if either == 0 {
            0.0
        } else {
            both as f64 / either as f64
        }
    };
    average_linkage(n, agreement, agree).into_iter().map(|g| g.into_iter().map(|i| tasks.singles[i].clone()).collect()).collect()
}

/// Agglomerative clustering of `n` items: the two clusters with the highest mean pairwise `similarity`
/// merge while that mean is at least `threshold` (average linkage: one noisy pair neither joins two
/// tasks nor splits one). Clusters in order of their first item.
fn average_linkage(n: usize, threshold: f64, similarity: impl Fn(usize, usize) -> f64) -> Vec<Vec<usize>> {
    let sim: Vec<Vec<f64>> = (0..n).map(|i| (0..n).map(|j| similarity(i, j)).collect()).collect();
    let mut clusters: Vec<Vec<usize>> = (0..n).map(|i| vec![i]).collect();
    loop {
        let mean = |a: &[usize], b: &[usize]| {
            a.iter().flat_map(|&i| b.iter().map(move |&j| (i, j))).map(|(i, j)| sim[i][j]).sum::<f64>() / (a.len() * b.len()) as f64
        };
        let best = (0..clusters.len())
            .flat_map(|a| (a + 1..clusters.len()).map(move |b| (a, b)))
            .map(|(a, b)| (a, b, mean(&clusters[a], &clusters[b])))
            .max_by(|x, y| x.2.total_cmp(&y.2));
        match best {
            Some((a, b, m)) if m >= threshold => {
                let merged = clusters.remove(b);
                clusters[a].extend(merged);
            }
            _ => break,
        }
    }
    for c in &mut clusters {
        c.sort();
    }
    clusters.sort();
    clusters
}

/// How often a rule would report a task nobody did, on held-out recordings, as the node watches:
/// each recording watched from start to end (every `stride`-th step) for every task group surely not
/// done in it (all its instructions surely none of the recording's tasks), p(done) the group's mean.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct UnaskedFires {
    pub threshold: f64,
    pub confirmations: usize,
    /// (recording, task group) pairs watched.
    pub watched: usize,
    /// Of those, how many the rule fired on.
    pub fired: usize,
    /// Mean p(done) over every step of every watched pair.
    pub mean_p: f64,
}

/// `unasked_fires` under each of `rules`, from one pass over the recordings.
#[allow(clippy::too_many_arguments)]
pub fn unasked_fires(
    detector: &mut CompletionDetector,
    builder: &BatchBuilder,
    ids: &[usize],
    stride: usize,
    tasks: &InstructionTasks,
    groups: &[Vec<String>],
    rules: &[CompletionRule],
    device: Device,
) -> Vec<UnaskedFires> {
    let mut out: Vec<UnaskedFires> =
        rules.iter().map(|r| UnaskedFires { threshold: r.threshold, confirmations: r.confirmations, ..Default::default() }).collect();
    if tasks.singles.is_empty() {
        return out;
    }
    let texts = embeddings_of(&tasks.singles, tasks.embeddings);
    let row = |t: &str| tasks.singles.iter().position(|x| x == t);
    let (mut p_sum, mut p_n) = (0.0, 0usize);
    for &e in ids {
        let ep = &builder.set.episodes[e];
        let others = tasks.surely_other(&done_in(ep));
        let watched: Vec<Vec<usize>> = groups
            .iter()
            .filter(|g| g.iter().all(|t| others.contains(&t.as_str())))
            .map(|g| g.iter().filter_map(|t| row(t)).collect())
            .collect();
        let mut watches: Vec<Vec<CompletionWatch>> = rules.iter().map(|&r| vec![CompletionWatch::new(r); watched.len()]).collect();
        let mut fired = vec![vec![false; watched.len()]; rules.len()];
        for step in (0..ep.index.steps).step_by(stride.max(1)) {
            let w = Window { episode: e, step, instruction: tasks.singles[0].clone() };
            let p = scene_probabilities(detector, builder, &w, &texts, device);
            for (g, members) in watched.iter().enumerate() {
                let mean = members.iter().map(|&i| p[i]).sum::<f64>() / members.len().max(1) as f64;
                p_sum += mean;
                p_n += 1;
                for (k, ws) in watches.iter_mut().enumerate() {
                    fired[k][g] |= ws[g].update(mean);
                }
            }
        }
        for (k, o) in out.iter_mut().enumerate() {
            o.watched += watched.len();
            o.fired += fired[k].iter().filter(|&&f| f).count();
        }
    }
    for o in &mut out {
        o.mean_p = p_sum / p_n.max(1) as f64;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::average_linkage;

    #[test]
    fn items_that_agree_on_average_form_one_cluster_and_one_noisy_pair_does_not_merge_two() {
        // Items 0-2 agree with each other; 3-4 with each other; 2 and 3 agree by chance.
        let sim = |i: usize, j: usize| {
            let group = |k: usize| (k >= 3) as usize;
            if i == j || group(i) == group(j) || (i.min(j), i.max(j)) == (2, 3) {
                0.95
            } else {
                0.4
            }
        };
        assert_eq!(average_linkage(5, 0.85, sim), vec![vec![0, 1, 2], vec![3, 4]]);
        assert_eq!(average_linkage(5, 0.3, sim), vec![vec![0, 1, 2, 3, 4]]);
        assert_eq!(average_linkage(2, 0.99, |i, j| if i == j { 1.0 } else { 0.5 }), vec![vec![0], vec![1]]);
    }
}
