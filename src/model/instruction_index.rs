//! The training instructions of a policy in all-MiniLM-L6-v2 space, to tell how close a new
//! instruction is to anything the robot learned: the nearest training instruction and its cosine
//! similarity (embeddings are L2-normalised, so this is their dot product). The node refuses
//! instructions below its `min_instruction_similarity`; `playfusion embed --checkpoint` prints it.
//!
//! The index also grounds an instruction (`instruction_grounding: nearest_training_instruction`): the
//! policy is conditioned on the embedding of the nearest training instruction with as many steps,
//! instead of the instruction's own. The language MLP and its VQ are fitted on the training phrases
//! only, and on the kitchen's held-out paraphrases they send 2 of 21 to another task's code ("flick the
//! switch on" to a top-burner code) while the nearest training phrase in all-MiniLM-L6-v2 space is the
//! right task for all 21 (and for 28 of 28 phrases written later as a validation set).

use super::embedding_cache::EmbeddingCache;
use super::instruction_plan::steps;
use super::sentence_encoder::{EncoderError, SentenceEncoder};

/// The closest training instruction to some instruction.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Nearest {
    pub instruction: String,
    pub cosine_similarity: f64,
}

pub struct InstructionIndex {
    texts: Vec<String>,
    embeddings: Vec<Vec<f32>>,
    /// How many steps each text names (instruction_plan::steps).
    steps: Vec<usize>,
}

/// What the policy is conditioned on: the instruction's own embedding (the paper) or the nearest
/// training instruction's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum InstructionGrounding {
    #[default]
    Embedding,
    NearestTrainingInstruction,
}

/// The training instruction an instruction was grounded to, and its embedding.
#[derive(Debug, Clone, PartialEq)]
pub struct Grounded {
    pub nearest: Nearest,
    pub embedding: Vec<f32>,
}

impl InstructionIndex {
    /// Embeds `texts` (the checkpoint's training instructions), 64 at a time, through `cache`.
    pub fn build(encoder: &SentenceEncoder, cache: &mut EmbeddingCache, texts: &[String]) -> Result<Self, EncoderError> {
        let refs: Vec<&str> = texts.iter().map(String::as_str).collect();
        let embeddings = cache.embed_all(encoder, &refs, 64)?;
        Ok(Self::from_embeddings(texts.to_vec(), embeddings))
    }

    pub fn texts(&self) -> &[String] {
        &self.texts
    }

    pub fn embeddings(&self) -> &[Vec<f32>] {
        &self.embeddings
    }

    pub fn len(&self) -> usize {
        self.texts.len()
    }

    /// How many steps each text names (instruction_plan::steps), in `texts` order.
    pub fn steps(&self) -> &[usize] {
        &self.steps
    }

    pub fn is_empty(&self) -> bool {
        self.texts.is_empty()
    }

    /// The nearest training instruction to an (L2-normalised) embedding; None when there are none
    /// (an old checkpoint without `training_instructions`).
    pub fn nearest(&self, embedding: &[f32]) -> Option<Nearest> {
        self.best(embedding, |_| true).map(|i| self.entry(i, embedding))
    }

    /// The nearest training instruction that names as many steps as `instruction` (any, if none does),
    /// with its embedding: a single step is grounded to a single step, a compound to a compound.
    pub fn ground(&self, instruction: &str, embedding: &[f32]) -> Option<Grounded> {
        let n = steps(instruction).len();
        let i = self.best(embedding, |i| self.steps[i] == n).or_else(|| self.best(embedding, |_| true))?;
        Some(Grounded { nearest: self.entry(i, embedding), embedding: self.embeddings[i].clone() })
    }

    fn best(&self, embedding: &[f32], keep: impl Fn(usize) -> bool) -> Option<usize> {
        (0..self.texts.len())
            .filter(|&i| keep(i))
            .map(|i| (i, cosine(&self.embeddings[i], embedding)))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
    }

    fn entry(&self, i: usize, embedding: &[f32]) -> Nearest {
        Nearest { instruction: self.texts[i].clone(), cosine_similarity: cosine(&self.embeddings[i], embedding) }
    }

    /// An index over given embeddings (for tests and tools that embed elsewhere).
    pub fn from_embeddings(texts: Vec<String>, embeddings: Vec<Vec<f32>>) -> Self {
        let steps = texts.iter().map(|t| steps(t).len()).collect();
        Self { texts, embeddings, steps }
    }
}

/// Cosine similarity of two L2-normalised embeddings (their dot product).
pub(crate) fn cosine(a: &[f32], b: &[f32]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x * y) as f64).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn index() -> InstructionIndex {
        let texts = ["open the microwave", "move the kettle", "open the microwave, then move the kettle"].map(String::from).to_vec();
        InstructionIndex::from_embeddings(texts, vec![vec![1.0, 0.0, 0.0], vec![0.0, 1.0, 0.0], vec![0.8, 0.6, 0.0]])
    }

    #[test]
    fn a_single_step_is_grounded_to_a_single_step_even_when_a_compound_is_closer() {
        let i = index();
        let q = [0.8, 0.6, 0.0];
        assert_eq!(i.nearest(&q).unwrap().instruction, "open the microwave, then move the kettle");
        let g = i.ground("crack the microwave open", &q).unwrap();
        assert_eq!(g.nearest.instruction, "open the microwave");
        assert_eq!(g.embedding, vec![1.0, 0.0, 0.0]);
        assert!((g.nearest.cosine_similarity - 0.8).abs() < 1e-6);
    }

    #[test]
    fn a_compound_is_grounded_to_a_compound_and_falls_back_to_any_step_count() {
        let i = index();
        assert_eq!(
            i.ground("pop the microwave, then shove the kettle", &[1.0, 0.0, 0.0]).unwrap().nearest.instruction,
            "open the microwave, then move the kettle"
        );
        let three = "a, then b, then c";
        assert_eq!(i.ground(three, &[0.0, 1.0, 0.0]).unwrap().nearest.instruction, "move the kettle");
        assert!(InstructionIndex::from_embeddings(vec![], vec![]).ground("x", &[1.0]).is_none());
    }
}
