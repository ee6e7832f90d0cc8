//! The consistency student (train/distillation.rs, model/consistency.rs) on the multimodality test's
//! two-mode task: a tiny teacher is trained, distilled, and the student is checked against it. It is
//! distilled as the bundled student is, on the teacher's own DDIM trajectories (`teacher_trajectory`)
//! and its own chain's points (`chain_points`), and chained deterministically; `PF_TARGET=next_step`
//! distils by eq. 7 and chains with fresh noise.
//! - Its output read as `v` (parameterisation.rs), its 1-, 2- and 3-step samples land on one mode or
//!   the other, not between them, under the teacher's bound (tests/multimodality.rs), and cover both.
//!   `PF_PARAM=epsilon` reads it as the bundled student is read, which misses the bound at 1 step.
//! - Golden: from the same initial noise, the 1-step student ends on the mode of the teacher's DDIM-10
//!   sample (the end of the teacher's ODE trajectory it was distilled on) more often than it matches
//!   the teacher's samples from other noise.
//! - Inpainted with one mode's first half (real-time chunking), its 3-step samples continue that mode.
//! - Its checkpoint says what it is and loads back as a student; a teacher refuses the consistency sampler.

mod common;

use playfusion::checkpoint;
use playfusion::control::prefix::weights;
use playfusion::data::synthetic::{chunk_rms, SyntheticPlay};
use playfusion::model::config::{ModelConfig, SamplerKind};
use playfusion::model::consistency::{ConsistencySettings, Renoise};
use playfusion::model::inpainting::Inpainting;
use playfusion::model::parameterisation::Parameterisation;
use playfusion::model::policy::PlayFusionPolicy;
use playfusion::optimizer::{Optimizer, OptimizerSettings};
use playfusion::train::distillation::{ConsistencyDistillation, DistillationSettings, DistillationTarget};
use playfusion::train::fit::fit;
use tch::{Device, Tensor};

fn steps(var: &str, default: i64) -> i64 {
    std::env::var(var).ok().and_then(|s| s.parse().ok()).unwrap_or(default)
}

/// The two-mode task, its modes and the "lands on a mode" distance (a quarter of the modes' distance).
fn two_mode_play(config: &ModelConfig) -> (SyntheticPlay, Tensor, Tensor, f64) {
    let play = SyntheticPlay::new(config, &["move the kettle"], &[2], 11, Device::Cpu);
    let (a, b) = (play.tasks[0].modes[0].shallow_clone(), play.tasks[0].modes[1].shallow_clone());
    let threshold = 0.25 * chunk_rms(&a, &b);
    (play, a, b, threshold)
}

/// (near a, near b, on neither) of the chunks [N, H, A].
fn mode_counts(chunks: &Tensor, a: &Tensor, b: &Tensor, threshold: f64) -> (usize, usize, usize) {
    let mut counts = (0, 0, 0);
    for i in 0..chunks.size()[0] {
        let s = chunks.get(i);
        match (chunk_rms(&s, a) < threshold, chunk_rms(&s, b) < threshold) {
            (true, _) => counts.0 += 1,
            (_, true) => counts.1 += 1,
            _ => counts.2 += 1,
        }
    }
    counts
}

/// A teacher trained on `play`, saved to `dir`, and its consistency student distilled on the same play
/// (loaded back from its file), its output read as `parameterisation`.
fn teacher_and_student(
    config: &ModelConfig,
    play: &SyntheticPlay,
    dir: &std::path::Path,
    (target, renoise, chain_points): (DistillationTarget, Renoise, bool),
    parameterisation: Parameterisation,
) -> (PlayFusionPolicy, PlayFusionPolicy) {
    let settings = OptimizerSettings { learning_rate: 2e-3, warmup_steps: 50, ..Default::default() };
    let mut teacher = PlayFusionPolicy::new(config, Device::Cpu);
    fit(&mut teacher, play, steps("PF_STEPS", 1200), 64, &settings, |_, _, _| {}).unwrap();
    let path = dir.join("teacher.safetensors");
    checkpoint::save(&teacher, &path).unwrap();
    let distill = DistillationSettings {
        teacher: path,
        discretisation_steps: 10,
        target,
        dsm_weight: 0.0,
        sampling: ConsistencySettings { chain_timesteps: vec![45, 25, 10], steps: 2, initial_noise_scale: 1.0, renoise, parameterisation },
        chain_points,
        unrolled_chain_weight: std::env::var("PF_UNROLLED").ok().and_then(|s| s.parse().ok()).unwrap_or(0.0),
    };
    let mut d = ConsistencyDistillation::new(&distill, config, Device::Cpu).unwrap();
    let n = steps("PF_DISTILL_STEPS", 2000);
    let mut opt = Optimizer::new(
        &d.student.vs,
        &OptimizerSettings {
            learning_rate: std::env::var("PF_LR").ok().and_then(|s| s.parse().ok()).unwrap_or(5e-4),
            warmup_steps: 20,
            ..Default::default()
        },
        n,
    )
    .unwrap();
    let mut last = 0.0;
    for _ in 0..n {
        let (obs, actions) = play.batch(64);
        let loss = d.loss(&obs, &actions, true).unwrap();
        last = loss.diffusion;
        opt.step(&loss.total);
    }
    eprintln!("distilled {n} steps: final consistency loss {last:.5}");
    // The student as it is served: saved and loaded back (fresh serving-kernel weights from the file).
    let path = dir.join("distilled.safetensors");
    checkpoint::save(&d.student, &path).unwrap();
    (teacher, checkpoint::load(&path, Device::Cpu).unwrap())
}

/// The mode (0: a, 1: b) nearer to each chunk of [N, H, A].
fn nearer_mode(chunks: &Tensor, a: &Tensor, b: &Tensor) -> Vec<usize> {
    (0..chunks.size()[0]).map(|i| usize::from(chunk_rms(&chunks.get(i), b) < chunk_rms(&chunks.get(i), a))).collect()
}

/// libtorch's random generator is the process's: the two tests take turns, so that each draws from its
/// own seed alone and measures the same on every run.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

#[test]
fn the_student_lands_on_the_modes_follows_its_teacher_and_continues_a_committed_prefix() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    common::keep_freed_memory();
    tch::set_num_threads(1); // the figures below were measured at one thread
    tch::manual_seed(0);
    let config = common::tiny_config();
    let (play, a, b, threshold) = two_mode_play(&config);
    let dir = tempfile::tempdir().unwrap();
    let obs = play.observation(0, 32);
    let method = match std::env::var("PF_TARGET").as_deref() {
        Ok("next_step") => (DistillationTarget::NextStep, Renoise::Fresh, false),
        _ => (DistillationTarget::TeacherTrajectory, Renoise::Deterministic, true),
    };
    // `v`, as a student served at 1 step should be read; PF_PARAM=epsilon (the bundled student's
    // reading) or sample to compare.
    let parameterisation = match std::env::var("PF_PARAM").as_deref() {
        Ok("epsilon") => Parameterisation::Epsilon,
        Ok("sample") => Parameterisation::Sample,
        _ => Parameterisation::V,
    };
    let (mut teacher, mut student) = teacher_and_student(&config, &play, dir.path(), method, parameterisation);
    let reference = teacher.sample(&obs, SamplerKind::Ddim, 10, Some(5)).unwrap().actions;
    let other = teacher.sample(&obs, SamplerKind::Ddim, 10, Some(99)).unwrap().actions;
    let samples: Vec<Tensor> = (1..=3).map(|n| student.sample(&obs, SamplerKind::Consistency, n, Some(5)).unwrap().actions).collect();
    eprintln!("teacher, DDIM 10: (near A, near B, on neither) {:?} of 32", mode_counts(&reference, &a, &b, threshold));
    for (n, s) in samples.iter().enumerate() {
        let (strict, loose) = (mode_counts(s, &a, &b, threshold), mode_counts(s, &a, &b, 2.0 * threshold));
        eprintln!("student, {} step(s): {strict:?} within a quarter of the modes' distance, {loose:?} within half", n + 1);
    }

    let nearest =
        |s: &Tensor| (0..s.size()[0]).map(|i| chunk_rms(&s.get(i), &a).min(chunk_rms(&s.get(i), &b))).sum::<f64>() / s.size()[0] as f64;
    let d_one = nearest(&samples[0]);
    let teacher_modes = nearer_mode(&reference, &a, &b);
    let agree = |s: &Tensor, r: &[usize]| nearer_mode(s, &a, &b).iter().zip(r).filter(|(x, y)| x == y).count();
    let (same, chance) = (agree(&samples[0], &teacher_modes), agree(&samples[0], &nearer_mode(&other, &a, &b)));
    eprintln!("1 step ({parameterisation}), mean distance to the nearer mode: {d_one:.4} (modes {:.4} apart)", 4.0 * threshold);
    eprintln!("1-step student's mode = the teacher's from the same noise: {same} of 32 (against the teacher's from other noise: {chance})");

    // 1, 2 (what the node serves by default) and 3 steps: on a mode, not between them, under the
    // teacher's bound (tests/multimodality.rs), both modes covered. Measured, of 32 on neither at 1, 2
    // and 3 steps: `v` 3, 1, 0 (1-step mean distance 0.066); `sample` 2, 1, 1 (0.059). Read as
    // `epsilon`, 1 step misses the bound (24 of 32 on neither even after 6000 updates, 0.140): the
    // chunk is then the network's error in reproducing x_T, amplified 8x (parameterisation.rs).
    for (n, s) in samples.iter().enumerate() {
        let (na, nb, neither) = mode_counts(s, &a, &b, threshold);
        assert!(
            neither <= 8 && na >= 5 && nb >= 5,
            "{} step(s), {parameterisation}: {na} near A, {nb} near B, {neither} on neither (threshold {threshold:.4})",
            n + 1
        );
    }

    // Golden: from the same initial noise (the same seed draws the same x_T for both samplers) the
    // 1-step student chooses the mode the teacher's DDIM-10 trajectory ends on (measured: 31 of 32),
    // far more often than it matches the teacher's samples from other noise (16 to 19 of 32).
    assert!(
        same >= 26 && same > chance + 6,
        "the student follows the teacher's trajectories ({same} of 32), not just its distribution ({chance})"
    );

    // Real-time chunking: half the chunk frozen to one mode, a short guided overlap; 22 of 32 is the
    // teacher's bar (under an even split, below 2.6 % by chance).
    for (mode, name) in [(&a, "A"), (&b, "B")] {
        let known = mode.to_kind(tch::Kind::Double);
        let w = weights(config.horizon as usize, config.horizon as usize / 2, 2);
        let rows: Vec<Vec<f64>> = (0..w.len() as i64).map(|k| Vec::<f64>::try_from(&known.get(k)).unwrap()).collect();
        let prefix = Inpainting::from_rows(&rows, &w, Device::Cpu);
        let chunk = student.sample_inpainted(&obs, SamplerKind::Consistency, 3, Some(6), Some(&prefix)).unwrap().actions;
        let kept = (0..32).filter(|&i| chunk_rms(&chunk.get(i), mode) < threshold).count();
        let frozen = config.horizon / 2;
        let gap = (chunk.narrow(1, 0, frozen) - mode.unsqueeze(0).narrow(1, 0, frozen)).abs().max().double_value(&[]);
        eprintln!("student, 3 steps, inpainted with mode {name}'s first half: {kept} of 32 continue it; frozen steps off by {gap:.2e}");
        assert!(kept >= 22, "inpainting keeps mode {name}: only {kept} of 32 student samples continue it");
        assert!(gap < 1e-4, "frozen steps come out equal to the executing chunk: off by {gap}");
    }

    // The checkpoint says what it is and loads back as a student that samples the same.
    let path = dir.path().join("student.safetensors");
    checkpoint::save(&student, &path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
    let meta = header.metadata().clone().unwrap();
    assert_eq!(meta["format"], checkpoint::CONSISTENCY_FORMAT);
    assert_eq!(meta["consistency_steps"], "2");
    let mut back = checkpoint::load(&path, Device::Cpu).unwrap();
    assert_eq!(back.consistency, student.consistency);
    let again = back.sample(&obs, SamplerKind::Consistency, 1, Some(5)).unwrap().actions;
    assert!((again - &samples[0]).abs().max().double_value(&[]) < 1e-5, "the reloaded student samples the same");
    assert!(matches!(checkpoint::load_served(&path, Device::Cpu).unwrap(), checkpoint::Served::PlayFusion(p) if p.consistency.is_some()));

    // A teacher has no consistency function to chain; asking for more steps than the chain is an error.
    let e = teacher.sample(&obs, SamplerKind::Consistency, 1, Some(0)).err().expect("a teacher refuses").to_string();
    assert!(e.contains("playfusion distill"), "{e}");
    let e = student.sample(&obs, SamplerKind::Consistency, 4, Some(0)).err().expect("4 of 3 steps").to_string();
    assert!(e.contains("1..=3"), "{e}");
}

/// `renoise: deterministic` re-noises with the last evaluation's epsilon, i.e. each chaining step is a
/// DDIM jump: a student that still has its teacher's weights, chained deterministically over the whole
/// DDIM-10 grid, is the teacher's DDIM-10 sampler, chunk for chunk from the same seed. Re-noised with
/// fresh noise it is not.
#[test]
fn deterministic_chaining_over_the_grid_is_the_teachers_ddim() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    tch::set_num_threads(1);
    tch::manual_seed(3);
    let config = common::tiny_config();
    let (play, ..) = two_mode_play(&config);
    let dir = tempfile::tempdir().unwrap();
    let mut teacher = PlayFusionPolicy::new(&config, Device::Cpu);
    let path = dir.path().join("teacher.safetensors");
    checkpoint::save(&teacher, &path).unwrap();
    let grid: Vec<usize> = (0..10).rev().map(|i| i * 5).collect();
    let student = |renoise| {
        let sampling =
            ConsistencySettings { chain_timesteps: grid.clone(), steps: 10, initial_noise_scale: 1.0, renoise, ..Default::default() };
        let distill = DistillationSettings { teacher: path.clone(), sampling, ..Default::default() };
        ConsistencyDistillation::new(&distill, &config, Device::Cpu).unwrap().student
    };
    let obs = play.observation(0, 8);
    let ddim = teacher.sample(&obs, SamplerKind::Ddim, 10, Some(7)).unwrap().actions;
    let gap = |renoise| {
        let chunk = student(renoise).sample(&obs, SamplerKind::Consistency, 10, Some(7)).unwrap().actions;
        (chunk - &ddim).abs().max().double_value(&[])
    };
    let (det, fresh) = (gap(Renoise::Deterministic), gap(Renoise::Fresh));
    eprintln!("largest gap to the teacher's DDIM-10 chunk: deterministic {det:.2e}, fresh {fresh:.2e}");
    assert!(det < 1e-4, "deterministic chaining is DDIM: off by {det}");
    assert!(fresh > 100.0 * det.max(1e-6), "fresh noise makes another chunk: off by only {fresh}");
}
