//! Instruction suggestions while labelling: the instructions nearest to what the annotator typed,
//! among those already in the annotations file and a checkpoint's training set, by all-MiniLM-L6-v2
//! cosine, so labels stay consistent ("open the microwave" rather than a fifth phrasing of it).

use crate::model::sentence_encoder::SentenceEncoder;
use serde::Serialize;
use std::collections::HashMap;

#[derive(Debug, Clone, Serialize)]
pub struct Suggestion {
    pub instruction: String,
    pub cosine: f32,
    /// "file" or "checkpoint".
    pub source: &'static str,
}

pub struct Suggester {
    encoder: SentenceEncoder,
    training: Vec<String>,
    cache: HashMap<String, Vec<f32>>,
}

impl Suggester {
    pub fn new(encoder: SentenceEncoder, training: Vec<String>) -> Self {
        Self { encoder, training, cache: HashMap::new() }
    }

    fn embedding(&mut self, text: &str) -> Result<Vec<f32>, String> {
        if let Some(e) = self.cache.get(text) {
            return Ok(e.clone());
        }
        let e = self.encoder.embed(text).map_err(|e| e.to_string())?;
        if self.cache.len() < 100_000 {
            self.cache.insert(text.to_string(), e.clone());
        }
        Ok(e)
    }

    /// The `k` instructions nearest `text`, from the file's and the checkpoint's, best first.
    pub fn nearest(&mut self, text: &str, file: &[String], k: usize) -> Result<Vec<Suggestion>, String> {
        let text = text.trim();
        if text.is_empty() {
            return Ok(Vec::new());
        }
        let query = self.embedding(text)?;
        let mut seen = std::collections::HashSet::new();
        let candidates: Vec<(String, &'static str)> = file
            .iter()
            .map(|s| (s.clone(), "file"))
            .chain(self.training.iter().map(|s| (s.clone(), "checkpoint")))
            .filter(|(s, _)| !s.trim().is_empty() && s != text && seen.insert(s.clone()))
            .collect();
        let mut out = Vec::with_capacity(candidates.len());
        for (c, source) in candidates {
            let e = self.embedding(&c)?;
            let cosine = query.iter().zip(&e).map(|(a, b)| a * b).sum();
            out.push(Suggestion { instruction: c, cosine, source });
        }
        out.sort_by(|a, b| b.cosine.total_cmp(&a.cosine));
        out.truncate(k);
        Ok(out)
    }
}
