//! `playfusion demo`: the network end to end on generated play (data/synthetic.rs): trains PlayFusion for a
//! few hundred steps with a progress bar, saves and reloads the checkpoint, samples a chunk for every
//! instruction, reports how close each lands to its own task versus the others, and plots them.
//! Instructions are embedded with the real all-MiniLM-L6-v2.

use crate::checkpoint;
use crate::data::synthetic::{chunk_rms, SyntheticPlay};
use crate::model::config::{ModelConfig, SamplerKind};
use crate::model::embedding_cache::EmbeddingCache;
use crate::model::policy::PlayFusionPolicy;
use crate::model::sentence_encoder::SentenceEncoder;
use crate::optimizer::OptimizerSettings;
use crate::train::fit::fit;
use crate::util::plot::{self, Panel, Series};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use tch::{Device, Tensor};

pub const INSTRUCTIONS: [&str; 4] = ["open the microwave", "turn on the light switch", "slide the cabinet open", "move the kettle"];
/// The kettle can be moved two ways: the demo's multimodal task.
pub const MODES: [usize; 4] = [1, 1, 1, 2];

#[derive(clap::Args)]
pub struct Args {
    /// Model preset (YAML).
    #[arg(long, default_value = "config/model/cpu.yaml")]
    model: PathBuf,
    #[arg(long, default_value_t = 800)]
    steps: i64,
    #[arg(long, default_value_t = 32)]
    batch: i64,
    /// Where the checkpoint and the PNG go.
    #[arg(long, default_value = ".cache/demo")]
    out: PathBuf,
    #[arg(long, value_enum, default_value_t = SamplerKind::Ddim)]
    sampler: SamplerKind,
    #[arg(long, default_value_t = 0)]
    seed: i64,
}

struct DemoOptions<'a> {
    config: &'a ModelConfig,
    steps: i64,
    batch: i64,
    out_dir: &'a Path,
    sampler: SamplerKind,
    seed: i64,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let config = ModelConfig::from_yaml_file(&a.model)?;
    demo(&DemoOptions { config: &config, steps: a.steps, batch: a.batch, out_dir: &a.out, sampler: a.sampler, seed: a.seed })
}

fn demo(o: &DemoOptions) -> Result<(), anyhow::Error> {
    std::fs::create_dir_all(o.out_dir)?;
    let device = Device::Cpu;
    let encoder = SentenceEncoder::load(None, device)?;
    let embeddings = EmbeddingCache::new(64).embed_all(&encoder, &INSTRUCTIONS, 64)?;
    println!("instructions embedded with all-MiniLM-L6-v2 from {}", encoder.model_dir.display());
    let play = SyntheticPlay::new(o.config, &INSTRUCTIONS, &MODES, o.seed, device).with_embeddings(&embeddings);
    let mut policy = PlayFusionPolicy::new(o.config, device);
    policy.training_instructions = INSTRUCTIONS.iter().map(|s| s.to_string()).collect();
    println!(
        "PlayFusion policy: {} parameters, horizon {} x {} actions, T_o {}",
        policy.parameter_count(),
        o.config.horizon,
        o.config.action_dim,
        o.config.obs_horizon
    );
    let bar = ProgressBar::new(o.steps as u64);
    bar.set_style(ProgressStyle::with_template("train {bar:30} {pos}/{len} [{elapsed_precise}<{eta_precise}, {per_sec}] {msg}")?);
    let settings = OptimizerSettings { learning_rate: 2e-3, warmup_steps: 50, ..Default::default() };
    fit(&mut policy, &play, o.steps, o.batch, &settings, |_, t, _| {
        let vq = |s: Option<crate::model::policy::VqStats>| s.map_or("off".to_string(), |s| format!("{:.1}", s.perplexity));
        bar.set_message(format!(
            "loss {:.4} diffusion {:.4} ppl unet {} lang {}",
            t.total.double_value(&[]),
            t.diffusion,
            vq(t.unet_vq),
            vq(t.language_vq)
        ));
        bar.inc(1);
    })?;
    bar.finish();
    let ckpt = o.out_dir.join("demo_policy.safetensors");
    checkpoint::save(&policy, &ckpt)?;
    let mut policy = checkpoint::load(&ckpt, device)?;
    println!("checkpoint: {} (reloaded)", ckpt.display());
    let panels = sample_every_instruction(&mut policy, &play, o)?;
    let png = o.out_dir.join("demo_chunks.png");
    plot::draw_panels(&png, &panels, 2)?;
    println!("plot: {}", png.display());
    Ok(())
}

/// Samples 8 chunks per instruction, prints how close they land to their own task and to the others,
/// and returns one plot panel per instruction (recorded modes against the sampled chunks, joint 1).
fn sample_every_instruction(policy: &mut PlayFusionPolicy, play: &SyntheticPlay, o: &DemoOptions) -> anyhow::Result<Vec<Panel>> {
    let mut panels = Vec::new();
    for (i, task) in play.tasks.iter().enumerate() {
        let obs = play.observation(i, 8);
        let t0 = std::time::Instant::now();
        let chunk = policy.sample(&obs, o.sampler, o.config.diffusion.inference_steps, Some(o.seed + i as i64))?;
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        let nearest = |chunk: &Tensor, task: usize| play.tasks[task].modes.iter().map(|m| chunk_rms(chunk, m)).fold(f64::MAX, f64::min);
        let own: Vec<f64> = (0..8).map(|b| nearest(&chunk.actions.get(b), i)).collect();
        let other: Vec<f64> = (0..8)
            .map(|b| (0..play.tasks.len()).filter(|&j| j != i).map(|j| nearest(&chunk.actions.get(b), j)).fold(f64::MAX, f64::min))
            .collect();
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        println!(
            "{:<26} lang code {:>5} | RMS to own task {:.4} rad, to nearest other task {:.4} rad | 8 chunks in {:.0} ms",
            format!("\"{}\"", task.instruction),
            chunk.language_codes.as_ref().map_or("-".into(), |c| c[0].to_string()),
            mean(&own),
            mean(&other),
            ms
        );
        let mut series = Vec::new();
        for (m, mode) in task.modes.iter().enumerate() {
            let y = Vec::<f32>::try_from(&mode.select(1, 0)).unwrap_or_default();
            series.push(Series {
                label: format!("recorded mode {m}"),
                points: y.iter().enumerate().map(|(t, v)| (t as f64 * o.config.dt_s, *v as f64)).collect(),
                colour: 0,
                dashed: false,
            });
        }
        for b in 0..8 {
            let y = Vec::<f32>::try_from(&chunk.actions.get(b).select(1, 0)).unwrap_or_default();
            let label = if b == 0 { "sampled".to_string() } else { String::new() };
            series.push(Series {
                label,
                points: y.iter().enumerate().map(|(t, v)| (t as f64 * o.config.dt_s, *v as f64)).collect(),
                colour: 1,
                dashed: true,
            });
        }
        panels.push(Panel {
            title: format!("\"{}\"", task.instruction),
            x_label: "time in chunk (s)".into(),
            y_label: "joint 1 target (rad)".into(),
            series,
        });
    }
    Ok(panels)
}
