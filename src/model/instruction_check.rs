//! Whether the node carries out an instruction, and why not. Every step of the instruction
//! (instruction_steps.rs) must pass, in this order:
//! 1. it is no negation and no opposite of what the policy learned (instruction_contrary.rs);
//! 2. it is one of the learned tasks, by the checkpoint's calibrated decision
//!    (instruction_acceptance.rs), or, for a checkpoint without one, by `min_instruction_similarity`.
//!
//! A refusal names the step, the rule and the numbers behind it, so the operator can tell a paraphrase
//! the policy does not know from a request it must not do.

use super::instruction_acceptance::{AcceptanceModel, Features};
use super::instruction_contrary::{self, Contrary, WordSides, OPPOSITES};
use super::instruction_index::{cosine, InstructionIndex, Nearest};
use super::instruction_steps::{steps_with, TaskMatch, TaskRecognizer};
use std::collections::HashMap;
use std::fmt;

/// Embeds a text (all-MiniLM-L6-v2, L2-normalised).
pub type Embed<'a> = dyn FnMut(&str) -> anyhow::Result<Vec<f32>> + 'a;

/// Why a step is refused.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
#[serde(tag = "rule", rename_all = "snake_case")]
pub enum Reason {
    Contrary {
        contrary: Contrary,
    },
    /// The calibrated decision scored it below its threshold.
    NotALearnedTask {
        score: f64,
        threshold: f64,
        nearest: Option<Nearest>,
        nearest_refused: Option<Nearest>,
    },
    /// No calibration: its nearest training instruction is less similar than the node's minimum.
    BelowSimilarity {
        nearest: Nearest,
        min_similarity: f64,
    },
}

impl fmt::Display for Reason {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        match self {
            Self::Contrary { contrary } => write!(f, "{contrary}"),
            Self::NotALearnedTask { score, threshold, nearest, nearest_refused } => {
                write!(f, "the calibrated decision scores it {score:.2}, below the threshold {threshold:.2} for a learned task")?;
                if let Some(n) = nearest {
                    write!(f, " (nearest training instruction {:?} at cosine {:.2}", n.instruction, n.cosine_similarity)?;
                    if let Some(r) = nearest_refused {
                        write!(f, "; nearest refused example {:?} at {:.2}", r.instruction, r.cosine_similarity)?;
                    }
                    write!(f, ")")?;
                }
                Ok(())
            }
            Self::BelowSimilarity { nearest, min_similarity } => write!(
                f,
                "its cosine similarity {:.3} to the nearest training instruction {:?} is below min_instruction_similarity {min_similarity:.3}",
                nearest.cosine_similarity, nearest.instruction
            ),
        }
    }
}

/// The decision on one step.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct StepVerdict {
    pub step: String,
    pub accepted: bool,
    /// The calibrated score (NaN without a calibration).
    pub score: f64,
    pub nearest: Option<Nearest>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<Reason>,
}

/// The decision on a whole instruction: its steps in order, each decided.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Verdict {
    pub instruction: String,
    pub steps: Vec<StepVerdict>,
}

impl Verdict {
    pub fn accepted(&self) -> bool {
        self.steps.iter().all(|s| s.accepted)
    }

    /// The first refused step.
    pub fn refused(&self) -> Option<&StepVerdict> {
        self.steps.iter().find(|s| !s.accepted)
    }

    pub fn step_texts(&self) -> Vec<String> {
        self.steps.iter().map(|s| s.step.clone()).collect()
    }
}

impl fmt::Display for Verdict {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        match self.refused() {
            None => write!(f, "instruction {:?} accepted as {} step(s): {:?}", self.instruction, self.steps.len(), self.step_texts()),
            Some(s) if self.steps.len() == 1 => {
                write!(f, "instruction {:?} refused: {}", self.instruction, s.reason.as_ref().map_or(String::new(), |r| r.to_string()))
            }
            Some(s) => write!(
                f,
                "instruction {:?} refused at step {:?}: {}",
                self.instruction,
                s.step,
                s.reason.as_ref().map_or(String::new(), |r| r.to_string())
            ),
        }
    }
}

/// Everything the decision needs, built once per checkpoint.
pub struct InstructionCheck {
    /// Every training instruction (grounding, nearest).
    index: InstructionIndex,
    /// The single-step training instructions, their embeddings, in index order of `singles`.
    singles: Vec<String>,
    single_embeddings: Vec<Vec<f32>>,
    acceptance: Option<AcceptanceModel>,
    refused_embeddings: Vec<Vec<f32>>,
    /// Each listed opposite word and its embedding, to read unlisted words.
    listed: Vec<(String, Vec<f32>)>,
    /// Every word of the single-step training instructions (such words are never read as opposites).
    vocabulary: std::collections::HashSet<String>,
    pub min_similarity: f64,
}

impl InstructionCheck {
    /// The check over `index` (the checkpoint's training instructions, embedded), with the checkpoint's
    /// calibrated decision if it carries one.
    pub fn new(
        index: InstructionIndex,
        acceptance: Option<AcceptanceModel>,
        min_similarity: f64,
        embed: &mut Embed,
    ) -> anyhow::Result<Self> {
        let training = index.texts();
        let single: Vec<usize> = (0..training.len()).filter(|&i| super::instruction_steps::steps(&training[i]).len() == 1).collect();
        let singles: Vec<String> = single.iter().map(|&i| training[i].clone()).collect();
        let single_embeddings = single.iter().map(|&i| index.embeddings()[i].clone()).collect();
        let refused_embeddings = match &acceptance {
            Some(a) => a.refused_examples.iter().map(|t| embed(t)).collect::<anyhow::Result<_>>()?,
            None => Vec::new(),
        };
        let mut listed = Vec::new();
        for (a, b) in OPPOSITES {
            for w in a.iter().chain(b.iter()) {
                listed.push((w.to_string(), embed(w)?));
            }
        }
        let vocabulary = singles.iter().flat_map(|t| instruction_contrary::words(t)).collect();
        Ok(Self { index, singles, single_embeddings, acceptance, refused_embeddings, listed, vocabulary, min_similarity })
    }

    pub fn index(&self) -> &InstructionIndex {
        &self.index
    }

    pub fn acceptance(&self) -> Option<&AcceptanceModel> {
        self.acceptance.as_ref()
    }

    /// The features of a step (for the decision and for calibration); `leave_out` drops one single-step
    /// training instruction (to score a training instruction as if unseen).
    pub fn features(&self, embedding: &[f32], leave_out: Option<usize>) -> Features {
        let mut cos: Vec<f64> =
            self.single_embeddings.iter().enumerate().filter(|(i, _)| Some(*i) != leave_out).map(|(_, e)| cosine(e, embedding)).collect();
        cos.sort_by(|a, b| b.total_cmp(a));
        let top3 = cos.iter().take(3).sum::<f64>() / cos.len().clamp(1, 3) as f64;
        let refused = self.refused_embeddings.iter().map(|e| cosine(e, embedding)).filter(|&c| c < 0.9999).fold(-1.0, f64::max);
        Features {
            embedding: embedding.to_vec(),
            nearest_cosine: cos.first().copied().unwrap_or(-1.0),
            top3_cosine: top3,
            nearest_refused_cosine: refused,
        }
    }

    /// The single-step training instructions.
    pub fn singles(&self) -> &[String] {
        &self.singles
    }

    /// Decides `instruction`: reads its steps with this check as the task recogniser, then decides each.
    pub fn decide(&self, instruction: &str, embed: &mut Embed) -> anyhow::Result<Verdict> {
        let recogniser = Recogniser { check: self, embed: std::cell::RefCell::new(embed), cache: Default::default() };
        let steps = steps_with(instruction, &recogniser);
        let mut out = Vec::with_capacity(steps.len());
        for step in steps {
            out.push(recogniser.step_verdict(&step)?);
        }
        Ok(Verdict { instruction: instruction.to_string(), steps: out })
    }

    fn step_verdict(&self, step: &str, embedding: &[f32], word_embeddings: &HashMap<String, Vec<f32>>) -> StepVerdict {
        let nearest_singles = self.nearest_singles(embedding);
        let nearest = nearest_singles
            .first()
            .map(|&i| Nearest { instruction: self.singles[i].clone(), cosine_similarity: cosine(&self.single_embeddings[i], embedding) });
        let sides = EmbeddingSides { listed: &self.listed, words: word_embeddings };
        let verdict = |accepted, score, reason| StepVerdict { step: step.to_string(), accepted, score, nearest: nearest.clone(), reason };
        if let Some(contrary) = instruction_contrary::contrary(step, &self.singles, &nearest_singles, &sides) {
            let score = self.acceptance.as_ref().map_or(f64::NAN, |a| a.score(&self.features(embedding, None)));
            return verdict(false, score, Some(Reason::Contrary { contrary }));
        }
        match &self.acceptance {
            Some(a) => {
                let f = self.features(embedding, None);
                let score = a.score(&f);
                if score >= a.threshold {
                    return verdict(true, score, None);
                }
                let nearest_refused = self
                    .refused_embeddings
                    .iter()
                    .zip(&a.refused_examples)
                    .map(|(e, t)| Nearest { instruction: t.clone(), cosine_similarity: cosine(e, embedding) })
                    .max_by(|x, y| x.cosine_similarity.total_cmp(&y.cosine_similarity));
                verdict(
                    false,
                    score,
                    Some(Reason::NotALearnedTask { score, threshold: a.threshold, nearest: nearest.clone(), nearest_refused }),
                )
            }
            None => match &nearest {
                Some(n) if n.cosine_similarity < self.min_similarity => {
                    verdict(false, f64::NAN, Some(Reason::BelowSimilarity { nearest: n.clone(), min_similarity: self.min_similarity }))
                }
                _ => verdict(true, f64::NAN, None),
            },
        }
    }

    fn nearest_singles(&self, embedding: &[f32]) -> Vec<usize> {
        let mut order: Vec<(usize, f64)> = self.single_embeddings.iter().enumerate().map(|(i, e)| (i, cosine(e, embedding))).collect();
        order.sort_by(|a, b| b.1.total_cmp(&a.1));
        order.into_iter().map(|(i, _)| i).collect()
    }
}

/// The check as a task recogniser for instruction_steps, with the embeddings it needs.
struct Recogniser<'a, 'e> {
    check: &'a InstructionCheck,
    embed: std::cell::RefCell<&'a mut Embed<'e>>,
    cache: std::cell::RefCell<HashMap<String, Vec<f32>>>,
}

impl Recogniser<'_, '_> {
    fn embedding(&self, text: &str) -> anyhow::Result<Vec<f32>> {
        if let Some(e) = self.cache.borrow().get(text) {
            return Ok(e.clone());
        }
        let e = (self.embed.borrow_mut())(text)?;
        self.cache.borrow_mut().insert(text.to_string(), e.clone());
        Ok(e)
    }

    fn step_verdict(&self, step: &str) -> anyhow::Result<StepVerdict> {
        let embedding = self.embedding(step)?;
        let mut words = HashMap::new();
        for w in instruction_contrary::words(step) {
            if !self.check.vocabulary.contains(&w) && instruction_contrary::side(&w).is_none() {
                let e = self.embedding(&w)?;
                words.insert(w, e);
            }
        }
        Ok(self.check.step_verdict(step, &embedding, &words))
    }
}

impl TaskRecognizer for Recogniser<'_, '_> {
    fn task(&self, phrase: &str) -> Option<TaskMatch> {
        let v = self.step_verdict(phrase.trim()).ok()?;
        // Surety is the cosine to the nearest single-step training instruction: a phrase joining two
        // tasks is nearer to neither than each half is to its own.
        let score = v.nearest.as_ref().map_or(0.0, |n| n.cosine_similarity);
        v.accepted.then(|| TaskMatch { task: v.nearest.map(|n| n.instruction).unwrap_or_default(), score })
    }
}

/// An unlisted word reads as the listed word nearest to it when that one is at cosine 0.45 or more and
/// 0.1 nearer than every word on the other side of its pair.
struct EmbeddingSides<'a> {
    listed: &'a [(String, Vec<f32>)],
    words: &'a HashMap<String, Vec<f32>>,
}

/// The least cosine, and the least lead over the other side, for an unlisted word to read as a listed one.
const WORD_MIN_COSINE: f64 = 0.45;
const WORD_MIN_LEAD: f64 = 0.1;

impl WordSides for EmbeddingSides<'_> {
    fn nearest_listed(&self, word: &str) -> Option<String> {
        let e = self.words.get(word)?;
        let (best, cos) = self.listed.iter().map(|(w, le)| (w, cosine(le, e))).max_by(|a, b| a.1.total_cmp(&b.1))?;
        let (pair, side) = instruction_contrary::side(best)?;
        let other: &[&str] = if side == 0 { OPPOSITES[pair].1 } else { OPPOSITES[pair].0 };
        let other_best = self.listed.iter().filter(|(w, _)| other.contains(&w.as_str())).map(|(_, le)| cosine(le, e)).fold(-1.0, f64::max);
        (cos >= WORD_MIN_COSINE && cos - other_best >= WORD_MIN_LEAD).then(|| best.clone())
    }
}
