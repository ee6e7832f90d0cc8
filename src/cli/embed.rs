//! `playfusion embed`: instruction embeddings, and what a trained policy makes of them: the language
//! code its VQ picks, the distance to that code, and the nearest instruction seen in training (cosine
//! similarity), and the node's decision on it (model/instruction_check.rs): the steps it reads, and
//! whether each is carried out or refused, and why.

use crate::checkpoint;
use crate::model::embedding_cache::EmbeddingCache;
use crate::model::instruction_check::{InstructionCheck, Verdict};
use crate::model::instruction_index::{InstructionIndex, Nearest};
use crate::model::sentence_encoder::SentenceEncoder;
use std::path::{Path, PathBuf};
use tch::{Device, Tensor};

#[derive(serde::Serialize)]
struct Report {
    text: String,
    tokens: usize,
    embedding_ms: f64,
    embedding: Vec<f32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    language_code: Option<i64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    code_distance: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    nearest_training_instruction: Option<Nearest>,
    /// What `instruction_grounding: nearest_training_instruction` conditions the policy on: the
    /// nearest training instruction with as many steps, and the language code that one gets.
    #[serde(skip_serializing_if = "Option::is_none")]
    grounded_instruction: Option<Nearest>,
    #[serde(skip_serializing_if = "Option::is_none")]
    grounded_language_code: Option<i64>,
    /// What the node decides: the steps it reads, and for each whether it is carried out and why not.
    #[serde(skip_serializing_if = "Option::is_none")]
    decision: Option<Verdict>,
}

#[derive(clap::Args)]
pub struct Args {
    /// One or more instructions.
    #[arg(required = true)]
    text: Vec<String>,
    /// all-MiniLM-L6-v2 folder (default: $PLAYFUSION_MINILM_DIR, then the project venv).
    #[arg(long)]
    model_dir: Option<PathBuf>,
    /// A policy checkpoint: also its language code, nearest training instruction and the node's decision.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// For a checkpoint without a calibrated decision: the node's min_instruction_similarity.
    #[arg(long, default_value_t = 0.7)]
    min_similarity: f64,
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    embed(&a.text, a.model_dir.as_deref(), a.checkpoint.as_deref(), a.min_similarity, a.json)
}

fn embed(
    texts: &[String],
    model_dir: Option<&Path>,
    checkpoint_path: Option<&Path>,
    min_similarity: f64,
    json: bool,
) -> anyhow::Result<()> {
    let encoder = SentenceEncoder::load(model_dir, Device::Cpu)?;
    let policy = checkpoint_path.map(|p| checkpoint::load(p, Device::Cpu)).transpose()?;
    let mut cache = EmbeddingCache::new(4096);
    let index = policy.as_ref().map(|p| InstructionIndex::build(&encoder, &mut cache, &p.training_instructions)).transpose()?;
    let check = match (checkpoint_path, &index) {
        (Some(path), Some(i)) => {
            let acceptance = checkpoint::read_acceptance(path)?;
            let i = InstructionIndex::from_embeddings(i.texts().to_vec(), i.embeddings().to_vec());
            Some(InstructionCheck::new(i, acceptance, min_similarity, &mut |t: &str| Ok(cache.get_or_embed(&encoder, t)?))?)
        }
        _ => None,
    };
    let mut reports = Vec::new();
    for text in texts {
        let t0 = std::time::Instant::now();
        let embedding = encoder.embed(text)?;
        let embedding_ms = t0.elapsed().as_secs_f64() * 1e3;
        let (mut language_code, mut code_distance, mut nearest, mut grounded, mut grounded_code) = (None, None, None, None, None);
        if let Some(p) = &policy {
            let code = |e: &[f32]| p.conditioning.language.code_of(&Tensor::from_slice(e).unsqueeze(0)).map(|c| c[0]);
            (language_code, code_distance) = code(&embedding).map_or((None, None), |(c, d)| (Some(c), Some(d)));
            nearest = index.as_ref().and_then(|i| i.nearest(&embedding));
            if let Some(g) = index.as_ref().and_then(|i| i.ground(text, &embedding)) {
                grounded_code = code(&g.embedding).map(|(c, _)| c);
                grounded = Some(g.nearest);
            }
        }
        let decision = check.as_ref().map(|c| c.decide(text, &mut |t: &str| Ok(cache.get_or_embed(&encoder, t)?))).transpose()?;
        let tokens = encoder.token_ids(text)?.len();
        reports.push(Report {
            text: text.clone(),
            tokens,
            embedding_ms,
            embedding,
            language_code,
            code_distance,
            nearest_training_instruction: nearest,
            grounded_instruction: grounded,
            grounded_language_code: grounded_code,
            decision,
        });
    }
    if json {
        println!("{}", serde_json::to_string(&reports)?);
        return Ok(());
    }
    for r in &reports {
        println!("\"{}\" ({} tokens, {:.1} ms)", r.text, r.tokens, r.embedding_ms);
        let head: Vec<String> = r.embedding.iter().take(8).map(|v| format!("{v:+.4}")).collect();
        println!("  embedding [{}] = [{}, ...]", r.embedding.len(), head.join(", "));
        if let (Some(c), Some(d)) = (r.language_code, r.code_distance) {
            println!("  language code {c} (distance {d:.4})");
        }
        if let Some(n) = &r.nearest_training_instruction {
            println!("  nearest training instruction: \"{}\" (cosine {:.3})", n.instruction, n.cosine_similarity);
        }
        if let Some(g) = &r.grounded_instruction {
            let code = r.grounded_language_code.map_or_else(String::new, |c| format!(", language code {c}"));
            println!("  grounded to (instruction_grounding: nearest_training_instruction): \"{}\"{code}", g.instruction);
        }
        if let Some(d) = &r.decision {
            println!("  decision: {d}");
            for s in d.steps.iter().filter(|s| !s.score.is_nan()) {
                println!("    step {:?}: score {:.2} ({})", s.step, s.score, if s.accepted { "accepted" } else { "refused" });
            }
        }
    }
    Ok(())
}
