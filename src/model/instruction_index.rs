//! The training instructions of a policy in all-MiniLM-L6-v2 space, to tell how close a new
//! instruction is to anything the robot learned: the nearest training instruction and its cosine
//! similarity (embeddings are L2-normalised, so this is their dot product). The node refuses
//! instructions below its `min_instruction_similarity`; `playfusion embed --checkpoint` prints it.

use super::embedding_cache::EmbeddingCache;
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
}

impl InstructionIndex {
    /// Embeds `texts` (the checkpoint's training instructions), 64 at a time, through `cache`.
    pub fn build(encoder: &SentenceEncoder, cache: &mut EmbeddingCache, texts: &[String]) -> Result<Self, EncoderError> {
        let refs: Vec<&str> = texts.iter().map(String::as_str).collect();
        let embeddings = cache.embed_all(encoder, &refs, 64)?;
        Ok(Self { texts: texts.to_vec(), embeddings })
    }

    pub fn len(&self) -> usize {
        self.texts.len()
    }

    pub fn is_empty(&self) -> bool {
        self.texts.is_empty()
    }

    /// The nearest training instruction to an (L2-normalised) embedding; None when there are none
    /// (an old checkpoint without `training_instructions`).
    pub fn nearest(&self, embedding: &[f32]) -> Option<Nearest> {
        self.texts
            .iter()
            .zip(&self.embeddings)
            .map(|(t, e)| (t, e.iter().zip(embedding).map(|(a, b)| (a * b) as f64).sum::<f64>()))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(t, s)| Nearest { instruction: t.clone(), cosine_similarity: s })
    }
}
