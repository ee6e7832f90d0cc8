//! `playfusion train`: the training loop. Each update draws its batch and its noise from seeds derived
//! from (seed, step) alone, so an interrupted run resumed from its training state repeats the
//! uninterrupted one. Batches are assembled on a loader thread ahead of the update. Every
//! `checkpoint_every_steps` a servable checkpoint (EMA weights) and the training state are written (and
//! `step_0000000`, the untrained weights, when a run starts);
//! `last` and `best` (lowest held-out open-loop error) are kept up to date. SIGINT and SIGTERM save and stop.

use super::config::{PolicyKind, TrainConfig};
use super::ema::Ema;
use super::learner::Learner;
use super::metrics::{MetricsLog, Row};
use super::state::{self, Progress};
use super::validation::{Scores, ValidationSet};
use crate::data::batch::{BatchBuilder, RawBatch};
use crate::data::play_set::PlaySet;
use crate::model::embedding_cache::EmbeddingCache;
use crate::model::policy::VqStats;
use crate::model::sentence_encoder::SentenceEncoder;
use crate::optimizer::Optimizer;
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;
use tch::{Device, Tensor};

pub struct TrainOptions {
    pub config: TrainConfig,
    /// Continue from `out_dir/train_state.safetensors`.
    pub resume: bool,
    /// Stop (saving the state) once this many updates are done, as if interrupted.
    pub stop_after: Option<i64>,
    pub language_model_dir: Option<PathBuf>,
    pub device: Device,
}

#[derive(Debug, serde::Serialize)]
pub struct TrainSummary {
    pub policy: PolicyKind,
    pub steps_done: i64,
    pub steps_total: i64,
    pub finished: bool,
    pub parameters: i64,
    pub training_windows: usize,
    pub held_out_recordings: Vec<String>,
    pub wall_s: f64,
    pub samples_per_s_median: Option<f64>,
    pub untrained: Option<Scores>,
    pub last: Option<Scores>,
    pub best_step: Option<i64>,
    pub best_val_action_rmse_rad: Option<f64>,
    pub last_checkpoint: PathBuf,
    pub best_checkpoint: Option<PathBuf>,
}

/// The seed of update `step`: splitmix64 of (seed, step).
fn step_seed(seed: u64, step: i64) -> u64 {
    let mut z = seed ^ (step as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn vq_cells(s: Option<VqStats>) -> [Option<f64>; 4] {
    s.map_or([None; 4], |s| [Some(s.codebook_loss), Some(s.commitment_loss), Some(s.perplexity), Some(s.fraction_used)])
}

fn val_row(step: i64, s: &Scores) -> Row {
    let mut r: Row = [None; 16];
    r[0] = Some(step as f64);
    r[13] = Some(s.action_loss);
    r[14] = Some(s.action_rmse_rad);
    r[15] = Some(s.executed_rmse_rad);
    r
}

/// Normaliser data: every step of the training recordings ([N, action_dim], [N, state_dim]).
fn training_rows(set: &PlaySet) -> (Tensor, Tensor) {
    let (mut a, mut s) = (Vec::new(), Vec::new());
    for (name, ep) in set.index.episodes.iter().zip(&set.episodes) {
        if set.held_out_recordings.contains(name) {
            continue;
        }
        for k in 0..ep.index.steps {
            a.extend(ep.action(k));
            s.extend(ep.state(k));
        }
    }
    (Tensor::from_slice(&a).view([-1, set.index.action_dim as i64]), Tensor::from_slice(&s).view([-1, set.index.state_dim as i64]))
}

pub fn checkpoint_dir(out_dir: &Path) -> PathBuf {
    out_dir.join("checkpoints")
}

pub fn train(o: &TrainOptions) -> Result<TrainSummary, anyhow::Error> {
    let c = &o.config;
    let model = c.model_config()?;
    let set = PlaySet::open(&c.dataset, &model, &c.validation.recordings, c.validation.fraction, c.seed)?;
    let state_path = c.out_dir.join("train_state.safetensors");
    if !o.resume && state_path.exists() {
        anyhow::bail!("{} already holds a training state: continue it with `playfusion train --resume {}`, or set another out_dir", c.out_dir.display(), c.out_dir.display());
    }
    std::fs::create_dir_all(checkpoint_dir(&c.out_dir)).with_context(|| format!("creating {}", c.out_dir.display()))?;
    c.save_in_run()?;

    let encoder = SentenceEncoder::load(o.language_model_dir.as_deref(), Device::Cpu)?;
    let embeddings = EmbeddingCache::embedding_map(&encoder, &set.all_instructions())?;
    drop(encoder);

    tch::manual_seed(c.seed as i64 & i64::MAX);
    let mut live = Learner::new(c.policy, &model, c.gcbc_hidden_dim, o.device);
    let (actions, states) = training_rows(&set);
    live.fit_normalizers(&actions.to_device(o.device), &states.to_device(o.device));
    let training_instructions = set.training_instructions();
    let instruction_count = training_instructions.len();
    live.set_training_instructions(training_instructions);
    let mut shadow = Learner::new(c.policy, &model, c.gcbc_hidden_dim, o.device);
    let mut ema = Ema::new(&c.ema, &live, &mut shadow);
    let mut opt = Optimizer::new(live.vs(), &c.optimizer, c.steps)?;
    let mut progress = Progress { step: 0, best_val_action_rmse_rad: None, best_step: None, quantisers: Vec::new() };
    if o.resume {
        progress = state::load(&state_path, &mut live, &mut shadow, &mut opt)?;
        if progress.step > c.steps {
            anyhow::bail!("{} is at step {}, past the {} steps asked: pass `--steps` of at least {}", c.out_dir.display(), progress.step, c.steps, progress.step);
        }
        println!("resumed {} at step {} of {}", c.out_dir.display(), progress.step, c.steps);
    }
    let parameters: i64 = live.vs().trainable_variables().iter().map(|t| t.numel() as i64).sum();
    println!(
        "{:?}: {parameters} parameters; {} training windows from {} recordings, {} held-out windows from {:?}; {} instructions",
        c.policy,
        set.train.len(),
        set.index.episodes.len() - set.held_out_recordings.len(),
        set.held_out.len(),
        set.held_out_recordings,
        instruction_count
    );

    let builder = BatchBuilder { set: &set, model: &model, embeddings: &embeddings };
    let valset = ValidationSet::new(&builder, &set.held_out, c.validation.windows, c.batch_size as usize, o.device);
    if valset.is_none() {
        eprintln!("warning: no held-out recording (the dataset has {} recording(s)); validation is skipped and `best` follows `last`", set.index.episodes.len());
    }
    let mut metrics = MetricsLog::open(&c.out_dir, o.resume.then_some(progress.step))?;
    let mut untrained = None;
    if !o.resume {
        // The untrained weights, servable: the baseline any trained checkpoint is compared with.
        shadow.save(&checkpoint_dir(&c.out_dir).join(format!("step_{:07}.safetensors", 0)))?;
    }
    if let (Some(v), false) = (&valset, o.resume) {
        let s = v.score(&mut shadow)?;
        metrics.push(val_row(0, &s))?;
        println!("untrained: held-out action loss {:.4}, open-loop RMS {:.4} rad (executed part {:.4})", s.action_loss, s.action_rmse_rad, s.executed_rmse_rad);
        untrained = Some(s);
    }

    let interrupted = Arc::new(AtomicBool::new(false));
    let _ = signal_hook::flag::register(signal_hook::consts::SIGINT, interrupted.clone());
    let _ = signal_hook::flag::register(signal_hook::consts::SIGTERM, interrupted.clone());
    let end = o.stop_after.unwrap_or(c.steps).min(c.steps);
    let bar = ProgressBar::new(c.steps as u64);
    bar.set_style(ProgressStyle::with_template("train {bar:30} {pos}/{len} [{elapsed_precise}<{eta_precise}] {per_sec} {msg}")?);
    bar.set_position(progress.step as u64);
    let started = Instant::now();
    let mut rates = Vec::new();
    let mut last_scores = None;
    let last_ckpt = checkpoint_dir(&c.out_dir).join("last.safetensors");
    let best_ckpt = checkpoint_dir(&c.out_dir).join("best.safetensors");

    std::thread::scope(|scope| -> Result<(), anyhow::Error> {
        let (tx, rx) = std::sync::mpsc::sync_channel::<RawBatch>(c.prefetch_batches.max(1));
        let builder = &builder;
        let first = progress.step;
        scope.spawn(move || {
            for step in first..end {
                let mut rng = rand::rngs::StdRng::seed_from_u64(step_seed(c.seed, step));
                let picked: Vec<_> = (0..c.batch_size).map(|_| &builder.set.train[rng.random_range(0..builder.set.train.len())]).collect();
                if tx.send(builder.build(&picked, c.augmentation.random_shift_px, &mut rng)).is_err() {
                    return;
                }
            }
        });
        let mut window_start = Instant::now();
        for step in first..end {
            let raw = rx.recv().context("the batch loader thread stopped")?;
            tch::manual_seed(step_seed(c.seed, step) as i64 & i64::MAX);
            let (obs, actions) = raw.to_tensors(&model, o.device);
            let loss = live.train_loss(&obs, &actions)?;
            let lr = opt.step(&loss.total);
            ema.update(step);
            progress.step = step + 1;
            let total = loss.total.double_value(&[]);
            if !total.is_finite() {
                anyhow::bail!("loss became {total} at step {}: lower optimizer.learning_rate or check the dataset's normalisation", step + 1);
            }
            bar.set_position(progress.step as u64);
            if progress.step % c.log_every_steps == 0 || progress.step == end {
                let rate = (c.log_every_steps.min(progress.step - first) * c.batch_size) as f64 / window_start.elapsed().as_secs_f64();
                rates.push(rate);
                window_start = Instant::now();
                bar.set_message(format!("loss {total:.4} {rate:.0} samples/s"));
                let [ucb, ucm, upp, uus] = vq_cells(loss.unet_vq);
                let [lcb, lcm, lpp, lus] = vq_cells(loss.language_vq);
                let s = Some(progress.step as f64);
                metrics.push([s, Some(lr), Some(total), Some(loss.action_loss), ucb, ucm, upp, uus, lcb, lcm, lpp, lus, Some(rate), None, None, None])?;
            }
            let stop = progress.step == end || interrupted.load(Ordering::Relaxed);
            if let Some(v) = valset.as_ref().filter(|_| progress.step % c.validation.every_steps == 0 || progress.step == c.steps) {
                let s = v.score(&mut shadow)?;
                metrics.push(val_row(progress.step, &s))?;
                let line = format!("step {}: held-out action loss {:.4}, open-loop RMS {:.4} rad (executed {:.4})", progress.step, s.action_loss, s.action_rmse_rad, s.executed_rmse_rad);
                if bar.is_hidden() { println!("{line}") } else { bar.println(line) }
                if progress.best_val_action_rmse_rad.is_none_or(|b| s.action_rmse_rad < b) {
                    progress.best_val_action_rmse_rad = Some(s.action_rmse_rad);
                    progress.best_step = Some(progress.step);
                    shadow.save(&best_ckpt)?;
                }
                last_scores = Some(s);
            }
            if progress.step % c.checkpoint_every_steps == 0 || stop {
                if progress.step % c.checkpoint_every_steps == 0 {
                    shadow.save(&checkpoint_dir(&c.out_dir).join(format!("step_{:07}.safetensors", progress.step)))?;
                }
                shadow.save(&last_ckpt)?;
                if valset.is_none() {
                    shadow.save(&best_ckpt)?;
                }
                state::save(&state_path, &mut live, &shadow, &opt, &mut progress)?;
                metrics.plot()?;
            }
            if stop {
                break;
            }
        }
        Ok(())
    })?;
    bar.finish_and_clear();
    if interrupted.load(Ordering::Relaxed) {
        println!("interrupted at step {}; the state is saved: continue with `playfusion train --resume {}`", progress.step, c.out_dir.display());
    }
    let mut sorted = rates.clone();
    sorted.sort_by(f64::total_cmp);
    let summary = TrainSummary {
        policy: c.policy,
        steps_done: progress.step,
        steps_total: c.steps,
        finished: progress.step >= c.steps,
        parameters,
        training_windows: set.train.len(),
        held_out_recordings: set.held_out_recordings.clone(),
        wall_s: started.elapsed().as_secs_f64(),
        samples_per_s_median: sorted.get(sorted.len() / 2).copied(),
        untrained,
        last: last_scores,
        best_step: progress.best_step,
        best_val_action_rmse_rad: progress.best_val_action_rmse_rad,
        last_checkpoint: last_ckpt,
        best_checkpoint: best_ckpt.exists().then_some(best_ckpt),
    };
    crate::util::durable::write(&c.out_dir.join("summary.json"), serde_json::to_string_pretty(&summary)?)?;
    Ok(summary)
}
