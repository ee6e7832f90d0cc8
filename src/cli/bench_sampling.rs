//! `playfusion bench`'s sampling A/Bs: each pair of variants timed alternately, one chunk of each per
//! iteration, so both see the same machine load (the machine is shared and noisy).

use crate::model::conditioning::Observation;
use crate::model::config::SamplerKind;
use crate::model::consistency::{ConsistencySettings, ConsistencyStudent};
use crate::model::inference_mode::InferenceMode;
use crate::model::inpainting::Inpainting;
use crate::model::policy::PlayFusionPolicy;
use crate::model::serving_kernels;
use crate::model::winograd_conv2d;
use crate::util::stats::{median, time_ms};
use tch::{Device, Tensor};

/// Medians of `run(false, i)` and `run(true, i)` over `iters` iterations after one warm-up each.
fn interleaved(iters: usize, mut run: impl FnMut(bool, usize)) -> (f64, f64) {
    let m = round_robin_medians(2, iters, |i, k| time_ms(|| run(k == 1, i)));
    (m[0], m[1])
}

fn ddim(policy: &mut PlayFusionPolicy, obs: &Observation, seed: usize) {
    let steps = policy.config.diffusion.inference_steps;
    policy.sample(obs, SamplerKind::Ddim, steps, Some(seed as i64)).expect("observation matches");
}

/// Medians of plain and inpainted DDIM chunks.
pub fn inpainting(policy: &mut PlayFusionPolicy, obs: &Observation, iters: usize, device: Device) -> (f64, f64) {
    let (h, d) = (policy.config.horizon as usize, &policy.config.diffusion);
    let (sampler, steps) = (SamplerKind::Ddim, d.inference_steps);
    let previous = policy.sample(obs, sampler, steps, Some(0)).expect("observation matches").actions.get(0).to_kind(tch::Kind::Double);
    let rows: Vec<Vec<f64>> = (0..h as i64).map(|k| Vec::<f64>::try_from(&previous.get(k)).unwrap_or_default()).collect();
    let prefix = Inpainting::from_rows(&rows, &crate::control::prefix::weights(h, h / 4, h / 4), device);
    interleaved(iters, |inpainted, i| {
        if inpainted {
            policy.sample_inpainted(obs, sampler, steps, Some(i as i64), Some(&prefix)).expect("prefix matches");
        } else {
            ddim(policy, obs, i);
        }
    })
}

/// Medians of the plain and the optimised U-Net pass (DDIM).
pub fn plain_pass(policy: &mut PlayFusionPolicy, obs: &Observation, iters: usize) -> (f64, f64) {
    let out = interleaved(iters, |fast, i| {
        policy.set_fast_sampling(fast);
        ddim(policy, obs, i);
    });
    policy.set_fast_sampling(true);
    out
}

/// Medians of the condition g with libtorch's and with the prepacked vision pass.
pub fn condition(policy: &mut PlayFusionPolicy, obs: &Observation, iters: usize) -> (f64, f64) {
    let out = interleaved(iters, |prepacked, _| {
        policy.conditioning.prepacked_vision = prepacked;
        tch::no_grad(|| policy.conditioning.forward(obs, false));
    });
    policy.conditioning.prepacked_vision = true;
    out
}

/// Medians of the condition g with the vision encoder's 3 x 3, stride-1 convolutions on oneDNN's direct
/// convolution and by Winograd (model/winograd_conv2d.rs).
pub fn winograd(policy: &mut PlayFusionPolicy, obs: &Observation, iters: usize) -> (f64, f64) {
    let out = interleaved(iters, |winograd, _| {
        winograd_conv2d::set_enabled(winograd);
        tch::no_grad(|| policy.conditioning.forward(obs, false));
    });
    winograd_conv2d::set_enabled(true);
    out
}

/// Medians of DDIM under no_grad (what training-time code uses) and under c10::InferenceMode (what the
/// node's inference thread uses).
pub fn inference_mode(policy: &mut PlayFusionPolicy, obs: &Observation, iters: usize) -> (f64, f64) {
    interleaved(iters, |mode, i| {
        let _guard = mode.then(InferenceMode::enter);
        ddim(policy, obs, i);
    })
}

/// Medians of DDIM with the serving products on the calling thread and shared out over libtorch's
/// threads (model/panel_matrix.h); the same at 1 thread.
pub fn split_products(policy: &mut PlayFusionPolicy, obs: &Observation, iters: usize) -> (f64, f64) {
    let out = interleaved(iters, |split, i| {
        serving_kernels::set_split_products(split);
        ddim(policy, obs, i);
    });
    serving_kernels::set_split_products(true);
    out
}

/// Median DDIM chunk time when each observation brings one new frame per camera (frame cache on).
pub fn streaming(policy: &mut PlayFusionPolicy, obs: &Observation, iters: usize) -> f64 {
    policy.conditioning.cache_frames(2 * policy.config.obs_horizon as usize);
    let mut current = obs.shallow_clone();
    let ms = median_ms(iters, |i| {
        next_frame(&mut current);
        ddim(policy, &current, i);
    });
    policy.conditioning.frame_caches = None;
    ms
}

/// The camera stream's next observation: each camera's oldest frame out, a new one in.
fn next_frame(current: &mut Observation) {
    current.images =
        current.images.iter().map(|im| Tensor::cat(&[im.narrow(1, 1, im.size()[1] - 1), im.narrow(1, 0, 1).rand_like()], 1)).collect();
}

/// Median time of `f` over `iters` runs after one warm-up.
pub fn median_ms(iters: usize, mut f: impl FnMut(usize)) -> f64 {
    let ms: Vec<f64> = (0..=iters).map(|i| time_ms(|| f(i))).skip(1).collect();
    median(&ms)
}

/// Few-step sampling against DDIM: one chunk's median time for DDIM with the configured K and for a
/// consistency student at 1, 2 and 3 steps.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ConsistencyBench {
    pub ddim_steps: usize,
    pub ddim_chunk_ms_median: f64,
    /// (steps, median ms) at 1, 2 and 3 steps.
    pub consistency_chunk_ms_median: Vec<(usize, f64)>,
    /// DDIM's median over each step count's.
    pub speedup_over_ddim: Vec<(usize, f64)>,
    /// (steps, median ms) at 1, 2 and 3 steps on a camera stream: each chunk's observation brings one
    /// new frame per camera, the frame cache keeps the others' features (as `streaming` for DDIM).
    pub streaming_chunk_ms_median: Vec<(usize, f64)>,
    /// The 2-step chunk on the stream with the largest weights in float32 and in half-precision panels.
    pub half_panels: HalfPanelsBench,
    /// The 2-step chunk on the stream with the panel products held to AVX2, against the AVX-512 block
    /// (the same where the CPU has no AVX-512), round-robin: (AVX2 ms, widest ms, AVX2 / widest).
    pub avx2_against_widest_ms_median: (f64, f64, f64),
    /// The 2-step chunk on the stream with the AVX-512 products one panel at a time, against groups of
    /// panels (`serving_kernels::set_panel_groups`; the same where the CPU has no AVX-512), round-robin:
    /// (one panel ms, grouped ms, one panel / grouped).
    pub one_panel_against_groups_ms_median: (f64, f64, f64),
}

/// One chunk on a camera stream with the largest weights served from float32 and from half-precision
/// panels (`serving_kernels::set_half_panels`), in alternating blocks: a switch derives every serving
/// weight again, so each block starts with an untimed chunk.
#[derive(Debug, Clone, serde::Serialize)]
pub struct HalfPanelsBench {
    pub steps: usize,
    /// Weights of this many values or more go to half precision.
    pub from_values: i64,
    pub float32_ms_median: f64,
    pub half_ms_median: f64,
    /// float32 / half.
    pub speedup: f64,
    /// The largest difference of the chunk's actions between the two, on the same seed and frames.
    pub max_action_difference: f64,
}

/// Times DDIM and 1-, 2- and 3-step consistency sampling round-robin, one chunk of each per iteration
/// (the same load for all). The policy samples as a student would, at timesteps spread like the
/// kitchen student's over its schedule; a chunk's time does not depend on the weights.
pub fn consistency(policy: &mut PlayFusionPolicy, obs: &Observation, iters: usize) -> ConsistencyBench {
    let d = policy.config.diffusion.clone();
    let r = (d.train_steps / 10).max(1);
    let chain = vec![9 * r, 5 * r, 2 * r].into_iter().filter(|&t| t < d.train_steps).collect::<Vec<_>>();
    let saved = policy.consistency.take();
    policy.consistency = Some(ConsistencyStudent {
        sampling: ConsistencySettings { steps: 1, chain_timesteps: chain, initial_noise_scale: 1.0, ..Default::default() },
        teacher: "(timing only)".into(),
        discretisation_steps: 10,
        dsm_weight: 0.0,
    });
    let counts = [1usize, 2, 3];
    // Run 0 is DDIM, run k the student at counts[k - 1] steps.
    let medians = round_robin_medians(1 + counts.len(), iters, |i, k| match k {
        0 => time_ms(|| ddim(policy, obs, i)),
        _ => time_ms(|| {
            policy.sample(obs, SamplerKind::Consistency, counts[k - 1], Some(i as i64)).expect("observation matches");
        }),
    });
    let streaming = consistency_streaming(policy, obs, &counts, iters);
    let half_panels = half_panels_streaming(policy, obs, 2, iters);
    let avx2_against_widest_ms_median = widest_instructions_streaming(policy, obs, 2, iters);
    let one_panel_against_groups_ms_median = panel_groups_streaming(policy, obs, 2, iters);
    policy.consistency = saved;
    let ddim_ms = medians[0];
    let steps: Vec<(usize, f64)> = counts.iter().copied().zip(medians[1..].iter().copied()).collect();
    ConsistencyBench {
        ddim_steps: d.inference_steps,
        ddim_chunk_ms_median: ddim_ms,
        speedup_over_ddim: steps.iter().map(|&(n, ms)| (n, ddim_ms / ms)).collect(),
        consistency_chunk_ms_median: steps,
        streaming_chunk_ms_median: streaming,
        half_panels,
        avx2_against_widest_ms_median,
        one_panel_against_groups_ms_median,
    }
}

/// The chunk at `steps` on a camera stream in two variants, round-robin: `variant(on)` sets one up and
/// returns what must live while its chunk runs (a guard, or nothing). (off ms, on ms, off / on).
fn streaming_ab<G>(
    policy: &mut PlayFusionPolicy,
    obs: &Observation,
    steps: usize,
    iters: usize,
    mut variant: impl FnMut(bool) -> G,
) -> (f64, f64, f64) {
    policy.conditioning.cache_frames(2 * policy.config.obs_horizon as usize);
    let mut current = obs.shallow_clone();
    let (off, on) = interleaved(iters, |on, i| {
        let _live = variant(on);
        next_frame(&mut current);
        policy.sample(&current, SamplerKind::Consistency, steps, Some(i as i64)).expect("observation matches");
    });
    policy.conditioning.frame_caches = None;
    (off, on, off / on)
}

/// The chunk at `steps` on a camera stream with the products held to AVX2 and on the widest block.
fn widest_instructions_streaming(policy: &mut PlayFusionPolicy, obs: &Observation, steps: usize, iters: usize) -> (f64, f64, f64) {
    streaming_ab(policy, obs, steps, iters, |widest| {
        (!widest).then(|| serving_kernels::instructions_at_most(serving_kernels::Instructions::Avx2))
    })
}

/// The chunk at `steps` on a camera stream with the AVX-512 products one panel at a time and in groups
/// of panels.
fn panel_groups_streaming(policy: &mut PlayFusionPolicy, obs: &Observation, steps: usize, iters: usize) -> (f64, f64, f64) {
    let out = streaming_ab(policy, obs, steps, iters, serving_kernels::set_panel_groups);
    serving_kernels::set_panel_groups(true);
    out
}

/// `HalfPanelsBench` at `steps` steps: 4 blocks of each, alternating, of iters / 4 timed chunks each.
fn half_panels_streaming(policy: &mut PlayFusionPolicy, obs: &Observation, steps: usize, iters: usize) -> HalfPanelsBench {
    let sample = |policy: &mut PlayFusionPolicy, current: &Observation, seed: i64| {
        policy.sample(current, SamplerKind::Consistency, steps, Some(seed)).expect("observation matches").actions
    };
    let mut differences = Vec::new();
    for half in [false, true] {
        serving_kernels::set_half_panels(half);
        differences.push(sample(policy, obs, 7));
    }
    let max_action_difference = (&differences[0] - &differences[1]).abs().max().double_value(&[]);
    policy.conditioning.cache_frames(2 * policy.config.obs_horizon as usize);
    let mut current = obs.shallow_clone();
    let (block, mut times) = ((iters / 4).max(1), [Vec::new(), Vec::new()]);
    for _ in 0..4 {
        for (k, half) in [false, true].into_iter().enumerate() {
            serving_kernels::set_half_panels(half);
            for i in 0..=block {
                next_frame(&mut current);
                let ms = time_ms(|| {
                    let _ = sample(policy, &current, i as i64);
                });
                if i > 0 {
                    times[k].push(ms);
                }
            }
        }
    }
    policy.conditioning.frame_caches = None;
    serving_kernels::set_half_panels(true);
    let (float32_ms_median, half_ms_median) = (median(&times[0]), median(&times[1]));
    HalfPanelsBench {
        steps,
        from_values: serving_kernels::HALF_PANELS_FROM_VALUES,
        float32_ms_median,
        half_ms_median,
        speedup: float32_ms_median / half_ms_median,
        max_action_difference,
    }
}

/// Each step count's median chunk on a camera stream, round-robin, a new frame before every chunk.
fn consistency_streaming(policy: &mut PlayFusionPolicy, obs: &Observation, counts: &[usize], iters: usize) -> Vec<(usize, f64)> {
    policy.conditioning.cache_frames(2 * policy.config.obs_horizon as usize);
    let mut current = obs.shallow_clone();
    let medians = round_robin_medians(counts.len(), iters, |i, k| {
        next_frame(&mut current);
        time_ms(|| {
            policy.sample(&current, SamplerKind::Consistency, counts[k], Some(i as i64)).expect("observation matches");
        })
    });
    policy.conditioning.frame_caches = None;
    counts.iter().copied().zip(medians).collect()
}

/// Each of `runs` timed round-robin, one of each per iteration (the same load for all), the first
/// iteration a warm-up: their median ms. `run(i, k)` runs the k-th at iteration i and returns its ms.
fn round_robin_medians(runs: usize, iters: usize, mut run: impl FnMut(usize, usize) -> f64) -> Vec<f64> {
    let mut times = vec![Vec::new(); runs];
    for i in 0..=iters {
        for (k, t) in times.iter_mut().enumerate() {
            let ms = run(i, k);
            if i > 0 {
                t.push(ms);
            }
        }
    }
    times.iter().map(|t| median(t)).collect()
}
