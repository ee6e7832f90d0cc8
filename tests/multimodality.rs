//! Multimodal play: one instruction whose data holds two distinct ways to do the task. PlayFusion's
//! samples land near one way or the other and cover both; a deterministic MSE regressor (the GCBC
//! baseline, same inputs) predicts their average, which is near neither. C-BeT's binned samples cover
//! both ways too; Play-LMP's plan recognition tells them apart, and its prior draws are reported. With the first steps of a chunk
//! inpainted from one mode (real-time chunking), PlayFusion's samples continue that mode; so do those of a
//! policy trained with training-time prefix conditioning.

mod common;

use playfusion::control::prefix::weights;
use playfusion::data::synthetic::{chunk_rms, SyntheticPlay};
use playfusion::model::baselines::{Baseline, BaselineKind, BaselineSettings, PlayLmpPolicy};
use playfusion::model::config::SamplerKind;
use playfusion::model::inpainting::Inpainting;
use playfusion::model::policy::PlayFusionPolicy;
use playfusion::optimizer::OptimizerSettings;
use playfusion::train::fit::{fit, fit_baseline};
use tch::Device;

/// Of 32 samples with `mode` as the committed prefix (per-step `weights`), how many stay on `mode`.
fn samples_continuing(policy: &mut PlayFusionPolicy, play: &SyntheticPlay, mode: &tch::Tensor, weights: &[f64], threshold: f64) -> usize {
    let known = mode.to_kind(tch::Kind::Double);
    let rows: Vec<Vec<f64>> = (0..weights.len() as i64).map(|k| Vec::<f64>::try_from(&known.get(k)).unwrap()).collect();
    let prefix = Inpainting::from_rows(&rows, weights, Device::Cpu);
    let chunk = policy.sample_inpainted(&play.observation(0, 32), SamplerKind::Ddim, 10, Some(6), Some(&prefix)).unwrap();
    (0..32).filter(|&i| chunk_rms(&chunk.actions.get(i), mode) < threshold).count()
}

/// `policy` trained on `play` with the settings PlayFusion gets here (normalisers and bins fitted first);
/// Play-LMP for half PlayFusion's steps, which it needs (measured: the same outcome).
fn train_baseline(policy: &mut dyn Baseline, play: &SyntheticPlay) {
    let settings = OptimizerSettings { learning_rate: 2e-3, warmup_steps: 50, ..Default::default() };
    let mut last = 0.0;
    let steps = if policy.kind() == BaselineKind::PlayLmp { steps() / 2 } else { steps() };
    fit_baseline(policy, play, steps, |_| play.batch(64), &settings, |_, loss, _| last = loss.action_loss).unwrap();
    eprintln!("{} trained {steps} steps: final action loss {last:.4}", policy.kind().name());
}

/// Of the chunks [N, H, A]: how many lie within `threshold` of mode a, of mode b, and of neither.
fn mode_counts(chunks: &tch::Tensor, a: &tch::Tensor, b: &tch::Tensor, threshold: f64) -> (usize, usize, usize) {
    let (mut near_a, mut near_b, mut on_neither) = (0, 0, 0);
    for i in 0..chunks.size()[0] {
        let s = chunks.get(i);
        match (chunk_rms(&s, a) < threshold, chunk_rms(&s, b) < threshold) {
            (true, _) => near_a += 1,
            (_, true) => near_b += 1,
            _ => on_neither += 1,
        }
    }
    (near_a, near_b, on_neither)
}

/// The two-mode task every test here trains on: its play, its two modes and the distance within which
/// a chunk "lands on a mode" (a quarter of the modes' distance; their average is half of it from each).
fn two_mode_play(config: &playfusion::model::config::ModelConfig) -> (SyntheticPlay, tch::Tensor, tch::Tensor, f64) {
    let play = SyntheticPlay::new(config, &["move the kettle"], &[2], 11, Device::Cpu);
    let (a, b) = (play.tasks[0].modes[0].shallow_clone(), play.tasks[0].modes[1].shallow_clone());
    let threshold = 0.25 * chunk_rms(&a, &b);
    (play, a, b, threshold)
}

fn steps() -> i64 {
    std::env::var("PF_STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(1200)
}

#[test]
fn diffusion_covers_both_modes_and_regression_averages_them() {
    common::keep_freed_memory();
    tch::set_num_threads(1); // the harness runs two of these tests at once on the 2 cores
    let config = common::tiny_config();
    let (play, a, b, threshold) = two_mode_play(&config);
    let (a, b, apart) = (&a, &b, 4.0 * threshold);
    let settings = OptimizerSettings { learning_rate: 2e-3, warmup_steps: 50, ..Default::default() };

    let mut policy = PlayFusionPolicy::new(&config, Device::Cpu);
    fit(&mut policy, &play, steps(), 64, &settings, |_, _, _| {}).unwrap();
    let chunk = policy.sample(&play.observation(0, 32), SamplerKind::Ddim, 10, Some(5)).unwrap();
    let (mut near_a, mut near_b, mut on_neither) = (0, 0, 0);
    for i in 0..32 {
        let s = chunk.actions.get(i);
        let (da, db) = (chunk_rms(&s, a), chunk_rms(&s, b));
        eprintln!("sample {i}: {da:.4} from mode A, {db:.4} from mode B (modes {apart:.4} apart)");
        match (da < threshold, db < threshold) {
            (true, _) => near_a += 1,
            (_, true) => near_b += 1,
            _ => on_neither += 1,
        }
    }
    // At most a quarter of the samples may lie between the modes (measured 0-4 of 32: a few draws are
    // still between them after DDIM's 10 steps, and how many varies with the training's noise, which
    // the harness's concurrent tests share through libtorch's one generator); the average of the
    // modes, which the regressor below predicts, would put all 32 on neither.
    assert!(on_neither <= 8, "{on_neither} of 32 samples lie on neither mode (threshold {threshold:.4})");
    assert!(near_a >= 5 && near_b >= 5, "both modes covered: {near_a} near A, {near_b} near B of 32");

    // Real-time chunking: with half the chunk frozen to one mode (and a short guided overlap), the
    // samples continue that mode instead of jumping to the other one. Unconditioned, the samples split
    // about evenly between the modes (above); at least 22 of 32 on one mode would have probability
    // below 2.6 % under that even split (below 1 % with the outliers counted against it). Measured:
    // 24-32 of 32, varying with the training's noise.
    for (mode, name) in [(a, "A"), (b, "B")] {
        let kept =
            samples_continuing(&mut policy, &play, mode, &weights(config.horizon as usize, config.horizon as usize / 2, 2), threshold);
        eprintln!("inpainted with mode {name}'s first half: {kept} of 32 samples continue mode {name}");
        assert!(kept >= 22, "inpainting keeps mode {name}: only {kept} of 32 samples continue it");
    }

    let mut settings = BaselineSettings::default();
    settings.gcbc.hidden_dim = 256;
    let mut gcbc = BaselineKind::Gcbc.build(&config, &settings, Device::Cpu);
    train_baseline(gcbc.as_mut(), &play);
    let pred = gcbc.predict(&play.observation(0, 4), None).get(0);
    let mean = (a + b) / 2.0;
    let (da, db, dm) = (chunk_rms(&pred, a), chunk_rms(&pred, b), chunk_rms(&pred, &mean));
    eprintln!("GCBC: {da:.4} from A, {db:.4} from B, {dm:.4} from their average");
    assert!(dm < threshold, "the regressor converged to the average of the modes");
    assert!(da.min(db) > threshold, "and therefore lies on neither mode: {da:.4} / {db:.4}");
}

#[test]
fn training_time_prefix_conditioning_continues_the_committed_mode() {
    common::keep_freed_memory();
    // The same two-mode task, trained with half the chunks given a clean committed prefix
    // (diffusion.prefix_conditioning): served with half the chunk committed to one mode, the samples
    // continue that mode (the U-Net reads the prefix clean; no overlap guidance; the bar as above).
    tch::set_num_threads(1); // the harness runs two of these tests at once on the 2 cores
    let mut config = common::tiny_config();
    config.diffusion.prefix_conditioning = 0.5;
    let (play, a, b, threshold) = two_mode_play(&config);
    let (a, b) = (&a, &b);
    let settings = OptimizerSettings { learning_rate: 2e-3, warmup_steps: 50, ..Default::default() };
    let mut policy = PlayFusionPolicy::new(&config, Device::Cpu);
    fit(&mut policy, &play, steps(), 64, &settings, |_, _, _| {}).unwrap();
    for (mode, name) in [(a, "A"), (b, "B")] {
        let kept =
            samples_continuing(&mut policy, &play, mode, &weights(config.horizon as usize, config.horizon as usize / 2, 0), threshold);
        eprintln!("trained with prefix conditioning, committed to mode {name}: {kept} of 32 samples continue it");
        assert!(kept >= 24, "prefix conditioning keeps mode {name}: only {kept} of 32 samples continue it");
    }
}

#[test]
fn cbet_bins_keep_both_modes() {
    common::keep_freed_memory();
    // C-BeT draws each step's bin from its softmax and feeds the action back, so a chunk follows one
    // mode; over 32 draws both modes appear (at least 3 on each, at most 10 stray; the average of the
    // modes, which GCBC predicts, would put all 32 on neither).
    tch::set_num_threads(1); // the harness runs two of these tests at once on the 2 cores
    tch::manual_seed(1);
    let config = common::tiny_config();
    let (play, a, b, threshold) = two_mode_play(&config);
    let (a, b) = (&a, &b);
    let mut settings = BaselineSettings::default();
    // Drawn at temperature 0.5: at 1 a stray bin at any of the 16 steps takes a draw off its mode
    // (measured 4 and 12 of 32 across runs; libtorch's global RNG is shared by the parallel tests).
    (settings.cbet.bins, settings.cbet.width, settings.cbet.temperature) = (16, 64, 0.5);
    let mut cbet = BaselineKind::Cbet.build(&config, &settings, Device::Cpu);
    train_baseline(cbet.as_mut(), &play);
    let (near_a, near_b, on_neither) = mode_counts(&cbet.predict(&play.observation(0, 32), Some(5)), a, b, threshold);
    eprintln!("C-BeT: {near_a} near A, {near_b} near B, {on_neither} on neither of 32 draws (threshold {threshold:.4})");
    assert!(on_neither <= 10, "{on_neither} of 32 C-BeT draws lie on neither mode");
    assert!(near_a >= 3 && near_b >= 3, "both modes covered: {near_a} near A, {near_b} near B of 32");
}

#[test]
fn play_lmp_recognises_each_mode_as_its_own_plan() {
    common::keep_freed_memory();
    // Plan recognition encodes which way the chunk went: decoding the posterior mean of mode A's chunk
    // gives A, of B's gives B. Draws from the plan proposal are reported: a unimodal Gaussian prior can
    // cover both modes only if the decoder splits its latent space between them.
    tch::set_num_threads(1); // the harness runs two of these tests at once on the 2 cores
    tch::manual_seed(2);
    let config = common::tiny_config();
    let (play, a, b, threshold) = two_mode_play(&config);
    let (a, b) = (&a, &b);
    let mut settings = BaselineSettings::default();
    (settings.play_lmp.hidden_dim, settings.play_lmp.recognition_dim) = (128, 32);
    let mut lmp = PlayLmpPolicy::new(&config, &settings.play_lmp, Device::Cpu);
    train_baseline(&mut lmp, &play);
    let obs = play.observation(0, 1);
    for (mode, other, name) in [(a, b, "A"), (b, a, "B")] {
        let decoded = lmp.reconstruct(&obs, &mode.unsqueeze(0)).unwrap().get(0);
        let (own, away) = (chunk_rms(&decoded, mode), chunk_rms(&decoded, other));
        eprintln!("Play-LMP, mode {name}'s plan decoded: {own:.4} from {name}, {away:.4} from the other");
        assert!(own < threshold && away > threshold, "mode {name}'s recognised plan decodes to {name}: {own:.4} / {away:.4}");
    }
    let (near_a, near_b, on_neither) = mode_counts(&lmp.predict(&play.observation(0, 32), Some(5)), a, b, threshold);
    eprintln!("Play-LMP prior draws: {near_a} near A, {near_b} near B, {on_neither} on neither of 32");
}
