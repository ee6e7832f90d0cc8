//! `playfusion bench`: training-step time and sampling latency of a model preset on this machine,
//! reported as medians over repeated runs (the machine is shared and noisy), with peak resident memory.

use super::bench_sampling;
use crate::data::synthetic::SyntheticPlay;
use crate::model::config::{ModelConfig, SamplerKind};
use crate::model::policy::PlayFusionPolicy;
use crate::model::training_kernels;
use crate::optimizer::OptimizerSettings;
use crate::train::fit::fit_batches;
use crate::util::large_block_cache;
use crate::util::memory::peak_rss_mib;
use crate::util::stats::median;
use std::path::PathBuf;
use std::time::Instant;
use tch::Device;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value = "config/model/cpu.yaml")]
    model: PathBuf,
    #[arg(long, default_value_t = 64)]
    batch: i64,
    #[arg(long, default_value_t = 10)]
    train_iters: usize,
    #[arg(long, default_value_t = 7)]
    sample_iters: usize,
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let config = ModelConfig::from_yaml_file(&a.model)?;
    let name = a.model.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_default();
    let r = measure(&name, &config, a.batch, a.train_iters, a.sample_iters, Device::Cpu);
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    println!("preset {} ({} parameters, {} threads)", r.preset, r.parameters, r.threads);
    println!(
        "  train step, batch {}: median {:.1} ms over {} steps",
        r.train_batch,
        r.train_step_ms_median,
        r.train_step_ms.len().div_ceil(2)
    );
    println!(
        "    alternately: without the large-block cache {}, with the U-Net on libtorch's operators {}",
        ms_and_ratio(r.train_step_no_block_cache_ms_median, r.large_block_cache_speedup),
        ms_and_ratio(r.train_step_plain_unet_ms_median, r.training_kernels_speedup)
    );
    println!("  one chunk, DDPM {}: median {:.1} ms", r.ddpm_steps, r.ddpm_chunk_ms_median);
    println!("  one chunk, DDIM {}: median {:.1} ms", r.ddim_steps, r.ddim_chunk_ms_median);
    let c = &r.consistency;
    let few: Vec<String> = c
        .consistency_chunk_ms_median
        .iter()
        .zip(&c.speedup_over_ddim)
        .map(|((n, ms), (_, x))| format!("{n} step(s) {ms:.1} ms ({x:.1}x)"))
        .collect();
    println!(
        "  one chunk, consistency student: {} against DDIM {} {:.1} ms, round-robin",
        few.join(", "),
        c.ddim_steps,
        c.ddim_chunk_ms_median
    );
    let stream: Vec<String> = c.streaming_chunk_ms_median.iter().map(|(n, ms)| format!("{n} step(s) {ms:.1} ms")).collect();
    println!("    on a camera stream (one new frame per camera, the rest cached): {}", stream.join(", "));
    let h = &c.half_panels;
    println!(
        "    {} step(s) on the stream, weights of {}+ values in half precision: {:.1} ms against {:.1} ms in float32, alternating blocks ({:.2}x; actions differ by at most {:.1e})",
        h.steps, h.from_values, h.half_ms_median, h.float32_ms_median, h.speedup, h.max_action_difference
    );
    let (avx2, widest, ratio) = c.avx2_against_widest_ms_median;
    println!("    {} step(s) on the stream, the panel products' widest block: {widest:.1} ms against {avx2:.1} ms held to AVX2, round-robin ({ratio:.2}x)", h.steps);
    let (one, grouped, ratio) = c.one_panel_against_groups_ms_median;
    println!("    {} step(s) on the stream, AVX-512 products in groups of panels: {grouped:.1} ms against {one:.1} ms one panel at a time, round-robin ({ratio:.2}x)", h.steps);
    println!(
        "  the condition g: median {:.1} ms; with Winograd {:.1} ms against {:.1} ms direct, interleaved ({:.2}x faster)",
        r.condition_ms_median, r.condition_winograd_ms_median, r.condition_direct_conv_ms_median, r.winograd_speedup
    );
    println!(
        "  one chunk, DDIM {} with inpainting: median {:.1} ms against {:.1} ms plain, interleaved ({:.2}x)",
        r.ddim_steps, r.ddim_inpainted_chunk_ms_median, r.ddim_plain_interleaved_ms_median, r.inpainting_overhead_ratio
    );
    println!(
        "  one chunk, DDIM {} under inference mode: median {:.1} ms against {:.1} ms under no_grad, interleaved ({:.2}x faster)",
        r.ddim_steps, r.ddim_inference_mode_ms_median, r.ddim_no_grad_interleaved_ms_median, r.inference_mode_speedup
    );
    println!(
        "  one chunk, DDIM {} with the products shared over {} threads: median {:.1} ms against {:.1} ms on one, interleaved ({:.2}x)",
        r.ddim_steps, r.threads, r.ddim_split_products_ms_median, r.ddim_one_core_products_ms_median, r.split_products_speedup
    );
    for b in &r.baselines {
        println!(
            "  {}: {} parameters, train step median {:.1} ms, one chunk median {:.1} ms",
            b.policy, b.parameters, b.train_step_ms_median, b.chunk_ms_median
        );
    }
    println!("  peak resident memory {:.0} MiB", r.peak_rss_mib);
    Ok(())
}

/// "137.7 ms (0.97x)", or why there is no figure.
fn ms_and_ratio(ms: Option<f64>, ratio: Option<f64>) -> String {
    match (ms, ratio) {
        (Some(ms), Some(ratio)) => format!("{ms:.1} ms ({ratio:.2}x)"),
        _ => "not timed (it takes --train-iters of 4 or more)".to_string(),
    }
}

/// How a timed training update runs (`measure`'s A/Bs).
#[derive(Clone, Copy, PartialEq, Eq)]
enum Variant {
    AsTrained,
    NoBlockCache,
    PlainUnet,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct BenchReport {
    pub preset: String,
    pub parameters: i64,
    pub threads: i32,
    pub train_batch: i64,
    /// Every timed update, in order: the odd ones as `playfusion train` runs them; of the even ones,
    /// those at 2 mod 4 without the large-block cache, those at 0 mod 4 with the U-Net on libtorch's
    /// operators instead of the training kernels.
    pub train_step_ms: Vec<f64>,
    /// The median of the odd updates (as `playfusion train` runs).
    pub train_step_ms_median: f64,
    /// Without the large-block cache, and that / `train_step_ms_median`: the cache's gain, measured
    /// alternately under the same machine load.
    /// None (null) for both A/Bs when no update ran that way: with `--train-iters` below 4 (2 for
    /// the cache's).
    pub train_step_no_block_cache_ms_median: Option<f64>,
    pub large_block_cache_speedup: Option<f64>,
    /// With the U-Net on libtorch's channel-first operators, and that / `train_step_ms_median`: the
    /// training kernels' gain, measured the same way.
    pub train_step_plain_unet_ms_median: Option<f64>,
    pub training_kernels_speedup: Option<f64>,
    /// The cache's hits, misses and idle bytes at the end (None when `PLAYFUSION_LARGE_BLOCK_CACHE_MIB`
    /// is 0).
    pub large_block_cache: Option<large_block_cache::Stats>,
    pub ddpm_steps: usize,
    pub ddpm_chunk_ms_median: f64,
    pub ddim_steps: usize,
    pub ddim_chunk_ms_median: f64,
    /// The condition g alone (vision, language goal, state), once per chunk, with the serving vision
    /// pass (prepacked convolutions), timed alternately with libtorch's (`condition_plain_ms_median`).
    pub condition_ms_median: f64,
    pub condition_plain_ms_median: f64,
    /// plain / prepacked vision, medians of the interleaved runs.
    pub prepacked_vision_speedup: f64,
    /// The condition g with the 3 x 3, stride-1 convolutions of many positions on oneDNN's direct
    /// convolution (`winograd_conv2d::set_enabled(false)`), timed alternately with Winograd
    /// (`condition_winograd_ms_median`).
    pub condition_direct_conv_ms_median: f64,
    pub condition_winograd_ms_median: f64,
    /// direct / Winograd, medians of the interleaved runs.
    pub winograd_speedup: f64,
    /// DDIM through the plain passes (`set_fast_sampling(false)`: libtorch's U-Net and vision
    /// operators), timed alternately with the optimised passes (`ddim_fast_interleaved_ms_median`) so
    /// both see the same machine load.
    pub ddim_plain_pass_ms_median: f64,
    pub ddim_fast_interleaved_ms_median: f64,
    /// plain pass / optimised pass, medians of the interleaved runs.
    pub fast_sampling_speedup: f64,
    /// DDIM under no_grad and under c10::InferenceMode (model/inference_mode.rs), timed alternately.
    pub ddim_no_grad_interleaved_ms_median: f64,
    pub ddim_inference_mode_ms_median: f64,
    /// no_grad / inference mode, medians of the interleaved runs.
    pub inference_mode_speedup: f64,
    /// DDIM with the serving products on the calling thread and shared out over libtorch's threads
    /// (model/panel_matrix.h), timed alternately; at 1 thread both run the same.
    pub ddim_one_core_products_ms_median: f64,
    pub ddim_split_products_ms_median: f64,
    /// one core / split, medians of the interleaved runs.
    pub split_products_speedup: f64,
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
    /// A consistency student's chunk at 1, 2 and 3 steps against DDIM, round-robin (bench_sampling.rs).
    pub consistency: bench_sampling::ConsistencyBench,
    /// GCBC, C-BeT and Play-LMP at the same preset and batch (bench_baselines.rs).
    pub baselines: Vec<super::bench_baselines::BaselineBench>,
    pub peak_rss_mib: f64,
}

/// Measures `train_iters` AdamW updates at `batch` and `sample_iters` single-chunk samples per sampler
/// and A/B (after one warm-up each).
pub fn measure(preset: &str, config: &ModelConfig, batch: i64, train_iters: usize, sample_iters: usize, device: Device) -> BenchReport {
    let play = SyntheticPlay::new(config, &["open the microwave", "turn on the light"], &[1, 1], 0, device);
    let mut policy = PlayFusionPolicy::new(config, device);
    policy.fit_normalizers(&play.all_actions(), &play.all_states());
    // Batches drawn beforehand, so each timed update is the loss, backward and AdamW step alone.
    let batches: Vec<_> = (0..=train_iters).map(|_| play.batch(batch)).collect();
    // Odd updates as `playfusion train` runs; of the even ones, every other one without the large-block
    // cache (util/large_block_cache.rs) or with the U-Net on libtorch's operators instead of the training
    // kernels (model/training_kernels.rs): two A/Bs under the same load in one run.
    let variant = |i: i64| match i % 4 {
        1 | 3 => Variant::AsTrained,
        2 => Variant::NoBlockCache,
        _ => Variant::PlainUnet,
    };
    let mut times: [Vec<f64>; 3] = Default::default();
    let mut train_step_ms = Vec::new();
    let mut last = Instant::now();
    fit_batches(
        &mut policy,
        batches.len() as i64,
        &OptimizerSettings::default(),
        |i| {
            large_block_cache::set_enabled(variant(i) != Variant::NoBlockCache);
            training_kernels::set_enabled(variant(i) != Variant::PlainUnet);
            let (o, a) = &batches[i as usize];
            (o.shallow_clone(), a.shallow_clone())
        },
        |i, _, _| {
            let ms = last.elapsed().as_secs_f64() * 1e3;
            if i > 0 {
                train_step_ms.push(ms); // the first update is the warm-up
                times[variant(i) as usize].push(ms);
            }
            last = Instant::now();
        },
    )
    .expect("synthetic batches match the config");
    large_block_cache::set_enabled(true);
    training_kernels::set_enabled(true);
    let [as_trained, no_block_cache, plain_unet] = times.map(|t| (!t.is_empty()).then(|| median(&t)));
    let as_trained = as_trained.unwrap_or(f64::NAN); // no update at all only with --train-iters 0
    let obs = play.observation(0, 1);
    let d = &config.diffusion;
    let mut sample = |sampler: SamplerKind| {
        bench_sampling::median_ms(sample_iters, |i| {
            policy.sample(&obs, sampler, d.inference_steps, Some(i as i64)).expect("observation matches");
        })
    };
    let ddim = sample(SamplerKind::Ddim);
    let ddpm = sample(SamplerKind::Ddpm);
    let (plain, inpainted) = bench_sampling::inpainting(&mut policy, &obs, sample_iters, device);
    let (condition_plain, condition) = bench_sampling::condition(&mut policy, &obs, sample_iters);
    let (condition_direct, condition_winograd) = bench_sampling::winograd(&mut policy, &obs, sample_iters);
    let (plain_pass, fast_pass) = bench_sampling::plain_pass(&mut policy, &obs, sample_iters);
    let (no_grad_pass, inference_mode_pass) = bench_sampling::inference_mode(&mut policy, &obs, sample_iters);
    let (one_core, split) = bench_sampling::split_products(&mut policy, &obs, sample_iters);
    let batch4 = bench_sampling::median_ms(sample_iters, |i| {
        policy.sample_draws(&obs, 4, SamplerKind::Ddim, d.inference_steps, Some(i as i64)).expect("observation matches");
    });
    let streaming = bench_sampling::streaming(&mut policy, &obs, sample_iters);
    let consistency = bench_sampling::consistency(&mut policy, &obs, sample_iters);
    let baselines = super::bench_baselines::measure(&play, config, batch, train_iters, sample_iters);
    BenchReport {
        baselines,
        consistency,
        preset: preset.to_string(),
        parameters: policy.parameter_count(),
        threads: tch::get_num_threads(),
        train_batch: batch,
        train_step_ms_median: as_trained,
        train_step_ms,
        train_step_no_block_cache_ms_median: no_block_cache,
        large_block_cache_speedup: no_block_cache.map(|ms| ms / as_trained),
        train_step_plain_unet_ms_median: plain_unet,
        training_kernels_speedup: plain_unet.map(|ms| ms / as_trained),
        large_block_cache: large_block_cache::stats(),
        ddpm_steps: d.train_steps,
        ddpm_chunk_ms_median: ddpm,
        ddim_steps: d.inference_steps,
        ddim_chunk_ms_median: ddim,
        condition_ms_median: condition,
        condition_plain_ms_median: condition_plain,
        prepacked_vision_speedup: condition_plain / condition,
        condition_direct_conv_ms_median: condition_direct,
        condition_winograd_ms_median: condition_winograd,
        winograd_speedup: condition_direct / condition_winograd,
        ddim_plain_pass_ms_median: plain_pass,
        ddim_fast_interleaved_ms_median: fast_pass,
        fast_sampling_speedup: plain_pass / fast_pass,
        ddim_no_grad_interleaved_ms_median: no_grad_pass,
        ddim_inference_mode_ms_median: inference_mode_pass,
        inference_mode_speedup: no_grad_pass / inference_mode_pass,
        ddim_one_core_products_ms_median: one_core,
        ddim_split_products_ms_median: split,
        split_products_speedup: one_core / split,
        ddim_batch4_ms_median: batch4,
        ddim_streaming_chunk_ms_median: streaming,
        ddim_inpainted_chunk_ms_median: inpainted,
        ddim_plain_interleaved_ms_median: plain,
        inpainting_overhead_ratio: inpainted / plain,
        peak_rss_mib: peak_rss_mib(),
    }
}
