//! Instruction embeddings keyed by the exact text: training embeds every distinct annotation once, in
//! batches; the node pays nothing for an instruction it has seen. Bounded: beyond `capacity` entries the
//! oldest is evicted, so a flood of distinct instructions cannot grow memory without limit.

use super::sentence_encoder::{EncoderError, SentenceEncoder};
use std::collections::{HashMap, VecDeque};

pub struct EmbeddingCache {
    map: HashMap<String, Vec<f32>>,
    order: VecDeque<String>,
    capacity: usize,
    hits: u64,
    misses: u64,
}

impl EmbeddingCache {
    pub fn new(capacity: usize) -> Self {
        Self { map: HashMap::new(), order: VecDeque::new(), capacity: capacity.max(1), hits: 0, misses: 0 }
    }

    pub fn len(&self) -> usize {
        self.map.len()
    }

    pub fn is_empty(&self) -> bool {
        self.map.is_empty()
    }

    /// (hits, misses) since creation.
    pub fn stats(&self) -> (u64, u64) {
        (self.hits, self.misses)
    }

    fn insert(&mut self, text: String, embedding: Vec<f32>) {
        if self.map.contains_key(&text) {
            return;
        }
        while self.map.len() >= self.capacity {
            match self.order.pop_front() {
                Some(old) => {
                    self.map.remove(&old);
                }
                None => break,
            }
        }
        self.order.push_back(text.clone());
        self.map.insert(text, embedding);
    }

    /// The embedding of `text`, computed on a miss.
    pub fn get_or_embed(&mut self, encoder: &SentenceEncoder, text: &str) -> Result<Vec<f32>, EncoderError> {
        if let Some(e) = self.map.get(text) {
            self.hits += 1;
            return Ok(e.clone());
        }
        self.misses += 1;
        let e = encoder.embed(text)?;
        self.insert(text.to_string(), e.clone());
        Ok(e)
    }

    /// Embeds a set of texts once each (in batches of 64) into a text -> embedding map: what the trainer
    /// and the codebook figure need for a dataset's instructions.
    pub fn embedding_map(
        encoder: &SentenceEncoder,
        texts: &[String],
    ) -> Result<std::collections::BTreeMap<String, Vec<f32>>, EncoderError> {
        let refs: Vec<&str> = texts.iter().map(String::as_str).collect();
        let vectors = Self::new(refs.len().max(1)).embed_all(encoder, &refs, 64)?;
        Ok(texts.iter().cloned().zip(vectors).collect())
    }

    /// Embeds every distinct text not yet cached, `batch` at a time; returns embeddings in input order.
    pub fn embed_all(&mut self, encoder: &SentenceEncoder, texts: &[&str], batch: usize) -> Result<Vec<Vec<f32>>, EncoderError> {
        let mut todo: Vec<&str> = texts.iter().copied().filter(|t| !self.map.contains_key(*t)).collect();
        todo.sort_unstable();
        todo.dedup();
        let mut fresh: HashMap<&str, Vec<f32>> = HashMap::new();
        for group in todo.chunks(batch.max(1)) {
            let e = encoder.embed_batch(group)?;
            for (i, text) in group.iter().enumerate() {
                self.misses += 1;
                fresh.insert(text, Vec::<f32>::try_from(&e.get(i as i64)).expect("f32 embedding"));
            }
        }
        let out = texts
            .iter()
            .map(|t| match fresh.get(t) {
                Some(e) => e.clone(),
                None => {
                    self.hits += 1;
                    self.map[*t].clone()
                }
            })
            .collect();
        for (text, e) in fresh {
            self.insert(text.to_string(), e);
        }
        Ok(out)
    }
}
