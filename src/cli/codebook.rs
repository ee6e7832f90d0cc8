//! `playfusion codebook`: which discrete codes each instruction goes through (the paper's codebook
//! figure). For every instruction of a dataset, its language code (the language VQ's index of the
//! quantised goal) and the histogram of U-Net bottleneck codes over sampled chunks of its windows.
//! Written as a heat map (rows: instructions, columns: U-Net codes) and as JSON beside it.

use crate::checkpoint;
use crate::data::batch::BatchBuilder;
use crate::data::play_set::PlaySet;
use crate::model::embedding_cache::EmbeddingCache;
use crate::model::sentence_encoder::SentenceEncoder;
use crate::util::plot::{self, Heatmap};
use anyhow::Context;
use rand::SeedableRng;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use tch::Device;

#[derive(Debug, serde::Serialize)]
pub struct InstructionCodes {
    pub instruction: String,
    pub windows: usize,
    pub language_code: Option<i64>,
    /// U-Net code -> assignments over the sampled chunks' last denoising step.
    pub unet_code_counts: BTreeMap<i64, u64>,
}

#[derive(clap::Args)]
pub struct Args {
    #[arg(long)]
    checkpoint: PathBuf,
    /// Imported dataset folder whose instructions and windows to run.
    #[arg(long)]
    data: PathBuf,
    /// PNG to write; the JSON goes beside it.
    #[arg(long, default_value = "codebook.png")]
    out: PathBuf,
    /// Windows sampled per instruction.
    #[arg(long, default_value_t = 16)]
    windows: usize,
    #[arg(long)]
    model_dir: Option<PathBuf>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    codebook(&a.checkpoint, &a.data, &a.out, a.windows, a.model_dir.as_deref()).map(|_| ())
}

pub fn codebook(
    checkpoint_path: &Path,
    data: &Path,
    out: &Path,
    windows_per_instruction: usize,
    model_dir: Option<&Path>,
) -> Result<Vec<InstructionCodes>, anyhow::Error> {
    let device = Device::Cpu;
    let mut policy = checkpoint::load(checkpoint_path, device)?;
    let model = policy.config.clone();
    let set = PlaySet::open(data, &model, &[], 0.0, 0)?;
    let instructions = set.all_instructions();
    let encoder = SentenceEncoder::load(model_dir, device)?;
    let embeddings = EmbeddingCache::embedding_map(&encoder, &instructions)?;
    let builder = BatchBuilder { set: &set, model: &model, embeddings: &embeddings };
    let mut rng = rand::rngs::StdRng::seed_from_u64(0);
    let mut report = Vec::new();
    for instruction in &instructions {
        let all: Vec<_> = set.train.iter().filter(|w| &w.instruction == instruction).collect();
        let n = windows_per_instruction.min(all.len()).max(1);
        let picked: Vec<_> = (0..n).map(|i| all[i * all.len() / n]).collect();
        let (obs, _) = builder.build(&picked, 0, &mut rng).to_tensors(&model, device);
        let chunk = policy.sample(&obs, model.diffusion.sampler, model.diffusion.inference_steps, Some(0))?;
        let mut counts = BTreeMap::new();
        for code in chunk.unet_codes.iter().flatten().flatten() {
            *counts.entry(*code).or_insert(0u64) += 1;
        }
        report.push(InstructionCodes {
            instruction: instruction.clone(),
            windows: n,
            language_code: chunk.language_codes.as_ref().and_then(|c| c.first().copied()),
            unet_code_counts: counts,
        });
    }
    let json = out.with_extension("json");
    std::fs::write(&json, serde_json::to_string_pretty(&report)?).with_context(|| format!("writing {}", json.display()))?;
    let mut totals: BTreeMap<i64, u64> = BTreeMap::new();
    for r in &report {
        for (c, n) in &r.unet_code_counts {
            *totals.entry(*c).or_default() += n;
        }
    }
    let mut columns: Vec<i64> = totals.keys().copied().collect();
    columns.sort_by_key(|c| std::cmp::Reverse(totals[c]));
    columns.truncate(80);
    columns.sort();
    let rows: Vec<String> = report
        .iter()
        .map(|r| {
            let text: String = r.instruction.chars().take(44).collect();
            format!("{text} [lang {}]", r.language_code.map_or("-".into(), |c| c.to_string()))
        })
        .collect();
    let values: Vec<Vec<f64>> = report
        .iter()
        .map(|r| {
            let sum: u64 = r.unet_code_counts.values().sum::<u64>().max(1);
            columns.iter().map(|c| *r.unet_code_counts.get(c).unwrap_or(&0) as f64 / sum as f64).collect()
        })
        .collect();
    let column_labels: Vec<String> = columns.iter().map(|c| c.to_string()).collect();
    let title = format!("U-Net codes per instruction (share of assignments), {}", checkpoint_path.display());
    plot::draw_heatmap(out, &Heatmap { title: &title, row_labels: &rows, column_labels: &column_labels, values: &values })?;
    println!(
        "{}: {} instructions, {} distinct language codes, {} U-Net codes used; JSON {}",
        out.display(),
        report.len(),
        report.iter().filter_map(|r| r.language_code).collect::<std::collections::BTreeSet<_>>().len(),
        totals.len(),
        json.display()
    );
    Ok(report)
}
