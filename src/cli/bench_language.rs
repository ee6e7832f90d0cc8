//! `playfusion bench-language`: the sentence encoder's latency for one instruction and its throughput on
//! batches, medians, with peak resident memory.

use crate::model::sentence_encoder::SentenceEncoder;
use crate::util::memory::peak_rss_mib;
use crate::util::stats::{median, time_ms};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value_t = 50)]
    iters: usize,
    #[arg(long, default_value_t = 64)]
    batch: usize,
    #[arg(long)]
    model_dir: Option<PathBuf>,
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let encoder = SentenceEncoder::load(a.model_dir.as_deref(), tch::Device::Cpu)?;
    let r = measure(&encoder, a.iters, a.batch);
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    println!("all-MiniLM-L6-v2 ({} threads)", r.threads);
    println!("  one instruction: median {:.2} ms over {}", r.single_ms_median, r.single_ms.len());
    println!("  batch of {}: median {:.1} ms ({:.0} sentences/s)", r.batch, r.batch_ms_median, r.batch_sentences_per_s);
    println!("  peak resident memory {:.0} MiB", r.peak_rss_mib);
    Ok(())
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct LanguageBenchReport {
    pub threads: i32,
    pub single_ms: Vec<f64>,
    pub single_ms_median: f64,
    pub batch: usize,
    pub batch_ms_median: f64,
    pub batch_sentences_per_s: f64,
    pub peak_rss_mib: f64,
}

/// Latency of one instruction (uncached, after warm-up) and of batches of `batch` instructions.
pub fn measure(encoder: &SentenceEncoder, iters: usize, batch: usize) -> LanguageBenchReport {
    let verbs = ["open", "close", "push", "pull", "slide", "turn on", "turn off", "move"];
    let things = [
        "the microwave",
        "the light switch",
        "the kettle",
        "the hinge cabinet",
        "the slide cabinet",
        "the top burner",
        "the bottom burner",
    ];
    let text = |i: usize| format!("{} {} {} times", verbs[i % verbs.len()], things[(i / verbs.len()) % things.len()], i);
    encoder.embed("warm up the encoder").expect("embeds");
    let single_ms: Vec<f64> = (0..iters).map(|i| time_ms(|| drop(encoder.embed(&text(i)).expect("embeds")))).collect();
    let batches: Vec<f64> = (0..iters.div_ceil(4).max(3))
        .map(|k| {
            let texts: Vec<String> = (0..batch).map(|i| text(1000 + k * batch + i)).collect();
            let refs: Vec<&str> = texts.iter().map(String::as_str).collect();
            time_ms(|| drop(encoder.embed_batch(&refs).expect("embeds")))
        })
        .collect();
    let batch_ms_median = median(&batches);
    LanguageBenchReport {
        threads: tch::get_num_threads(),
        single_ms_median: median(&single_ms),
        single_ms,
        batch,
        batch_ms_median,
        batch_sentences_per_s: batch as f64 / (batch_ms_median / 1e3),
        peak_rss_mib: peak_rss_mib(),
    }
}
