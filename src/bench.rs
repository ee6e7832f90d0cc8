//! `playfusion bench`: training-step time and sampling latency of a model preset on this machine,
//! reported as medians over repeated runs (the machine is shared and noisy), with peak resident memory.

use crate::config::{ModelConfig, SamplerKind};
use crate::model::conditioning::Observation;
use crate::model::inpainting::Inpainting;
use crate::model::policy::PlayFusionPolicy;
use crate::optimizer::{Optimizer, OptimizerSettings};
use crate::synthetic::SyntheticPlay;
use std::time::Instant;
use tch::{Device, Tensor};

#[derive(Debug, Clone, serde::Serialize)]
pub struct BenchReport {
    pub preset: String,
    pub parameters: i64,
    pub threads: i32,
    pub train_batch: i64,
    pub train_step_ms: Vec<f64>,
    pub train_step_ms_median: f64,
    pub ddpm_steps: usize,
    pub ddpm_chunk_ms_median: f64,
    pub ddim_steps: usize,
    pub ddim_chunk_ms_median: f64,
    /// The condition g alone (vision, language goal, state), once per chunk.
    pub condition_ms_median: f64,
    /// DDIM through the plain U-Net pass (`fast_sampling` off), timed alternately with the optimised
    /// pass (`ddim_fast_interleaved_ms_median`) so both see the same machine load.
    pub ddim_plain_pass_ms_median: f64,
    pub ddim_fast_interleaved_ms_median: f64,
    /// plain pass / optimised pass, medians of the interleaved runs.
    pub fast_sampling_speedup: f64,
    /// Serving on a camera stream: each chunk's observation shares T_o - 1 frames with the one before,
    /// whose features the frame cache keeps (model/frame_cache.rs), DDIM.
    pub ddim_streaming_chunk_ms_median: f64,
    /// Four noise draws for one observation in one batch (for ensembling; g computed once), DDIM.
    pub ddim_batch4_ms_median: f64,
    /// DDIM with real-time chunking's inpainting (a quarter of the chunk frozen, a quarter guided),
    /// timed alternately with plain DDIM so both see the same machine load.
    pub ddim_inpainted_chunk_ms_median: f64,
    pub ddim_plain_interleaved_ms_median: f64,
    /// inpainted / plain, medians of the interleaved runs.
    pub inpainting_overhead_ratio: f64,
    pub peak_rss_mib: f64,
}

pub fn median(xs: &[f64]) -> f64 {
    let mut v = xs.to_vec();
    v.sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    if v.is_empty() {
        return f64::NAN;
    }
    let m = v.len() / 2;
    if v.len() % 2 == 1 { v[m] } else { 0.5 * (v[m - 1] + v[m]) }
}

/// Peak resident set size of this process (VmHWM), MiB.
pub fn peak_rss_mib() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|kb| kb.parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

fn time_ms(f: impl FnOnce()) -> f64 {
    let t = Instant::now();
    f();
    t.elapsed().as_secs_f64() * 1e3
}

/// Measures `train_iters` AdamW steps at `batch` and `sample_iters` single-chunk samples per sampler
/// (after one warm-up each).
/// Medians of plain and inpainted DDIM chunks, alternating one of each per iteration.
fn interleaved_inpainting(policy: &mut PlayFusionPolicy, obs: &Observation, iters: usize, device: Device) -> (f64, f64) {
    let (h, d) = (policy.config.horizon as usize, &policy.config.diffusion);
    let (sampler, steps) = (SamplerKind::Ddim, d.inference_steps);
    let previous = policy.sample(obs, sampler, steps, Some(0)).expect("observation matches").actions.get(0).to_kind(tch::Kind::Double);
    let rows: Vec<Vec<f64>> = (0..h as i64).map(|k| Vec::<f64>::try_from(&previous.get(k)).unwrap_or_default()).collect();
    let prefix = Inpainting::from_rows(&rows, &crate::control::prefix::weights(h, h / 4, h / 4), device);
    let (mut plain, mut inpainted) = (Vec::new(), Vec::new());
    for i in 0..=iters {
        let a = time_ms(|| {
            policy.sample(obs, sampler, steps, Some(i as i64)).expect("observation matches");
        });
        let b = time_ms(|| {
            policy.sample_inpainted(obs, sampler, steps, Some(i as i64), Some(&prefix)).expect("prefix matches");
        });
        if i > 0 {
            plain.push(a);
            inpainted.push(b);
        }
    }
    (median(&plain), median(&inpainted))
}

/// Medians of the plain and the optimised U-Net pass (DDIM), alternating one of each per iteration.
fn interleaved_plain_pass(policy: &mut PlayFusionPolicy, obs: &Observation, iters: usize) -> (f64, f64) {
    let steps = policy.config.diffusion.inference_steps;
    let (mut plain, mut fast) = (Vec::new(), Vec::new());
    for i in 0..=iters {
        for (fast_sampling, out) in [(false, &mut plain), (true, &mut fast)] {
            policy.fast_sampling = fast_sampling;
            let ms = time_ms(|| {
                policy.sample(obs, SamplerKind::Ddim, steps, Some(i as i64)).expect("observation matches");
            });
            if i > 0 {
                out.push(ms);
            }
        }
    }
    (median(&plain), median(&fast))
}

/// Median DDIM chunk time when each observation brings one new frame per camera (frame cache on).
fn streaming_chunks(policy: &mut PlayFusionPolicy, obs: &Observation, iters: usize) -> f64 {
    let steps = policy.config.diffusion.inference_steps;
    policy.conditioning.cache_frames(2 * policy.config.obs_horizon as usize);
    let mut current = obs.shallow_clone();
    let ms = median_ms(iters, |i| {
        current.images = current.images.iter().map(|im| Tensor::cat(&[im.narrow(1, 1, im.size()[1] - 1), im.narrow(1, 0, 1).rand_like()], 1)).collect();
        policy.sample(&current, SamplerKind::Ddim, steps, Some(i as i64)).expect("observation matches");
    });
    policy.conditioning.frame_caches = None;
    ms
}

/// Median time of `f` over `iters` runs after one warm-up.
fn median_ms(iters: usize, mut f: impl FnMut(usize)) -> f64 {
    let ms: Vec<f64> = (0..=iters).map(|i| time_ms(|| f(i))).skip(1).collect();
    median(&ms)
}

pub fn run(preset: &str, config: &ModelConfig, batch: i64, train_iters: usize, sample_iters: usize, device: Device) -> BenchReport {
    let play = SyntheticPlay::new(config, &["open the microwave", "turn on the light"], &[1, 1], 0, device);
    let mut policy = PlayFusionPolicy::new(config, device);
    policy.fit_normalizers(&play.all_actions(), &play.all_states());
    let mut opt = Optimizer::new(&policy.vs, &OptimizerSettings::default(), 1000).expect("AdamW over the policy");
    let mut train_step_ms = Vec::new();
    for i in 0..=train_iters {
        let (obs, actions) = play.batch(batch);
        let ms = time_ms(|| {
            let loss = policy.loss(&obs, &actions).expect("synthetic batch matches the config");
            opt.step(&loss.total);
        });
        if i > 0 {
            train_step_ms.push(ms);
        }
    }
    let obs = play.observation(0, 1);
    let d = &config.diffusion;
    let mut sample = |sampler: SamplerKind| {
        median_ms(sample_iters, |i| {
            policy.sample(&obs, sampler, d.inference_steps, Some(i as i64)).expect("observation matches");
        })
    };
    let ddim = sample(SamplerKind::Ddim);
    let ddpm = sample(SamplerKind::Ddpm);
    let (plain, inpainted) = interleaved_inpainting(&mut policy, &obs, sample_iters, device);
    let condition = median_ms(sample_iters, |_| {
        tch::no_grad(|| policy.conditioning.forward(&obs, false));
    });
    let (plain_pass, fast_pass) = interleaved_plain_pass(&mut policy, &obs, sample_iters);
    let batch4 = median_ms(sample_iters, |i| {
        policy.sample_draws(&obs, 4, SamplerKind::Ddim, d.inference_steps, Some(i as i64)).expect("observation matches");
    });
    let streaming = streaming_chunks(&mut policy, &obs, sample_iters);
    BenchReport {
        preset: preset.to_string(),
        parameters: policy.parameter_count(),
        threads: tch::get_num_threads(),
        train_batch: batch,
        train_step_ms_median: median(&train_step_ms),
        train_step_ms,
        ddpm_steps: d.train_steps,
        ddpm_chunk_ms_median: ddpm,
        ddim_steps: d.inference_steps,
        ddim_chunk_ms_median: ddim,
        condition_ms_median: condition,
        ddim_plain_pass_ms_median: plain_pass,
        ddim_fast_interleaved_ms_median: fast_pass,
        fast_sampling_speedup: plain_pass / fast_pass,
        ddim_batch4_ms_median: batch4,
        ddim_streaming_chunk_ms_median: streaming,
        ddim_inpainted_chunk_ms_median: inpainted,
        ddim_plain_interleaved_ms_median: plain,
        inpainting_overhead_ratio: inpainted / plain,
        peak_rss_mib: peak_rss_mib(),
    }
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
pub fn run_language(encoder: &crate::model::sentence_encoder::SentenceEncoder, iters: usize, batch: usize) -> LanguageBenchReport {
    let verbs = ["open", "close", "push", "pull", "slide", "turn on", "turn off", "move"];
    let things = ["the microwave", "the light switch", "the kettle", "the hinge cabinet", "the slide cabinet", "the top burner", "the bottom burner"];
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
