//! `playfusion train`: the training loop. Each update draws its batch and its noise from seeds derived
//! from (seed, step) alone, so an interrupted run resumed from its training state repeats the
//! uninterrupted one. Batches are assembled on a loader thread ahead of the update. Every
//! `checkpoint_every_steps` a servable checkpoint (EMA weights) and the training state are written (and
//! `step_0000000`, the untrained weights, when a run starts);
//! `last` and `best` (lowest held-out open-loop error) are kept up to date. SIGINT and SIGTERM save and stop.
//! Under torchrun the same loop runs on every rank (data_parallel.rs): each builds its slice of the global
//! batch, gradients are averaged before the step, and only rank 0 validates and writes.

use super::config::{PolicyKind, TrainConfig};
use super::data_parallel::{DataParallel, DistributedReport};
use super::ema::Ema;
use super::learner::{Learner, StepLoss};
use super::metrics::{MetricsLog, Row};
use super::state::{self, Progress};
use super::validation::{Scores, ValidationSet};
use crate::data::batch::{BatchBuilder, RawBatch};
use crate::data::play_set::PlaySet;
use crate::distributed::World;
use crate::model::config::ModelConfig;
use crate::model::embedding_cache::EmbeddingCache;
use crate::model::policy::BatchShard;
use crate::model::sentence_encoder::SentenceEncoder;
use crate::optimizer::{Optimizer, Update};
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
    /// A distillation's teacher, sampled its own way (its config's sampler), on the same windows.
    pub teacher: Option<Scores>,
    pub last: Option<Scores>,
    pub best_step: Option<i64>,
    pub best_val_action_rmse_rad: Option<f64>,
    pub last_checkpoint: PathBuf,
    pub best_checkpoint: Option<PathBuf>,
    /// Data-parallel runs: the world size, this rank, and the last update the ranks were checked identical.
    pub distributed: Option<DistributedReport>,
}

/// The seed of update `step`: splitmix64 of (seed, step).
fn step_seed(seed: u64, step: i64) -> u64 {
    let mut z = seed ^ (step as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seed of rank `rank`'s own draws (augmentation, a baseline's noise) at update `step`; rank 0's is
/// the single-process seed.
fn rank_seed(seed: u64, step: i64, rank: usize) -> u64 {
    step_seed(seed ^ (rank as u64).wrapping_mul(0xD6E8_FEB8_6659_FD93), step)
}

fn val_row(step: i64, s: &Scores) -> Row {
    Row {
        step: Some(step as f64),
        val_action_loss: Some(s.action_loss),
        val_action_rmse_rad: Some(s.action_rmse_rad),
        val_executed_rmse_rad: Some(s.executed_rmse_rad),
        val_teacher_gap_served: s.teacher_gap_served,
        ..Row::default()
    }
}

/// A training step's row: the loss terms, both VQs' statistics, the learning rate, the gradient norm and
/// the throughput.
fn train_row(step: i64, update: Update, total: f64, loss: &StepLoss, rate: f64) -> Row {
    let (u, l) = (loss.unet_vq, loss.language_vq);
    Row {
        step: Some(step as f64),
        learning_rate: Some(update.learning_rate),
        grad_norm: Some(update.grad_norm),
        loss: Some(total),
        action_loss: Some(loss.action_loss),
        unet_codebook_loss: u.map(|s| s.codebook_loss),
        unet_commitment_loss: u.map(|s| s.commitment_loss),
        unet_perplexity: u.map(|s| s.perplexity),
        unet_fraction_used: u.map(|s| s.fraction_used),
        language_codebook_loss: l.map(|s| s.codebook_loss),
        language_commitment_loss: l.map(|s| s.commitment_loss),
        language_perplexity: l.map(|s| s.perplexity),
        language_fraction_used: l.map(|s| s.fraction_used),
        samples_per_s: Some(rate),
        ..Row::default()
    }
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
    let dp = join_world(c)?;
    let leader = dp.as_ref().is_none_or(|d| d.world().is_leader());
    let model = c.model_config()?;
    let set = PlaySet::open(&c.dataset, &model, &c.validation.recordings, c.validation.fraction, c.seed)?;
    let state_path = c.out_dir.join("train_state.safetensors");
    if !o.resume && state_path.exists() {
        anyhow::bail!(
            "{} already holds a training state: continue it with `playfusion train --resume {}`, or set another out_dir",
            c.out_dir.display(),
            c.out_dir.display()
        );
    }
    std::fs::create_dir_all(checkpoint_dir(&c.out_dir)).with_context(|| format!("creating {}", c.out_dir.display()))?;
    if leader {
        c.save_in_run()?;
    }
    let encoder = SentenceEncoder::load(o.language_model_dir.as_deref(), Device::Cpu)?;
    let embeddings = EmbeddingCache::embedding_map(&encoder, &set.all_instructions())?;
    drop(encoder);

    let mut run = Run::start(o, &model, &set, state_path, dp)?;
    let builder = BatchBuilder { set: &set, model: &model, embeddings: &embeddings };
    let valset = ValidationSet::new(&builder, &set.held_out, c.validation.windows, c.batch_size as usize, o.device);
    if valset.is_none() {
        eprintln!(
            "warning: no held-out recording (the dataset has {} recording(s)); validation is skipped and `best` follows `last`",
            set.index.episodes.len()
        );
    }
    let untrained = run.score_untrained(valset.as_ref())?;
    let teacher = run.score_teacher(valset.as_ref())?;
    if let Some(d) = &run.dp {
        d.barrier("waiting for every rank before the first update")?;
    }
    let interrupted = Arc::new(AtomicBool::new(false));
    let _ = signal_hook::flag::register(signal_hook::consts::SIGINT, interrupted.clone());
    let _ = signal_hook::flag::register(signal_hook::consts::SIGTERM, interrupted.clone());
    let started = Instant::now();
    run.steps(&builder, valset.as_ref(), &interrupted)?;
    run.bar.finish_and_clear();
    if interrupted.load(Ordering::Relaxed) {
        println!(
            "interrupted at step {}; the state is saved: continue with `playfusion {} --resume {}`",
            run.progress.step,
            if c.policy == PolicyKind::Consistency { "distill" } else { "train" },
            c.out_dir.display()
        );
    }
    let mut summary = run.summary(&set, untrained, started.elapsed().as_secs_f64());
    summary.teacher = teacher;
    if leader {
        crate::util::durable::write(&c.out_dir.join("summary.json"), serde_json::to_string_pretty(&summary)?)?;
    }
    Ok(summary)
}

/// The process group when a launcher set RANK and WORLD_SIZE (None: a plain single-process run).
fn join_world(c: &TrainConfig) -> Result<Option<DataParallel>, anyhow::Error> {
    let Some(world) = World::from_env()? else { return Ok(None) };
    if c.batch_size % world.size as i64 != 0 {
        anyhow::bail!(
            "batch_size {} does not split over WORLD_SIZE {} ranks: set batch_size to a multiple of {} (it is the global batch)",
            c.batch_size,
            world.size,
            world.size
        );
    }
    eprintln!("rank {} of {}: joining the rendezvous at {}:{}", world.rank, world.size, world.master_addr, world.master_port);
    let dp = DataParallel::join(&world, &c.distributed)?;
    eprintln!(
        "rank {} of {}: joined; each rank trains on {} of the {} windows of a batch",
        world.rank,
        world.size,
        c.batch_size / world.size as i64,
        c.batch_size
    );
    Ok(Some(dp))
}

/// A training run's state between its named steps: the live and EMA learners, the optimiser, progress,
/// metrics and the progress bar.
struct Run<'a> {
    c: &'a TrainConfig,
    model: &'a ModelConfig,
    device: Device,
    resume: bool,
    stop_after: Option<i64>,
    live: Learner,
    shadow: Learner,
    ema: Ema,
    opt: Optimizer,
    progress: Progress,
    /// Rank 0's (and a single process's) metrics; other ranks write nothing.
    metrics: Option<MetricsLog>,
    bar: ProgressBar,
    dp: Option<DataParallel>,
    parameters: i64,
    rates: Vec<f64>,
    last_scores: Option<Scores>,
    state_path: PathBuf,
    last_ckpt: PathBuf,
    best_ckpt: PathBuf,
}

impl<'a> Run<'a> {
    /// Fresh learners with normalisers fitted to the training recordings, or the saved state (--resume).
    fn start(
        o: &'a TrainOptions,
        model: &'a ModelConfig,
        set: &PlaySet,
        state_path: PathBuf,
        dp: Option<DataParallel>,
    ) -> Result<Self, anyhow::Error> {
        let c = &o.config;
        tch::manual_seed(c.seed as i64 & i64::MAX);
        if dp.is_some() && c.policy == PolicyKind::Consistency {
            anyhow::bail!("distillation runs in one process: start `playfusion distill` without torchrun");
        }
        let mut live = Learner::for_config(c, model, o.device)?;
        let (actions, states) = training_rows(set);
        live.fit_normalizers(&actions.to_device(o.device), &states.to_device(o.device));
        let training_instructions = set.training_instructions();
        let instruction_count = training_instructions.len();
        live.set_training_instructions(training_instructions);
        let mut shadow = Learner::for_config(c, model, o.device)?;
        let ema = Ema::new(&c.ema, &live, &mut shadow);
        let mut opt = Optimizer::new(live.vs(), &c.optimizer, c.steps)?;
        let mut progress = Progress { step: 0, best_val_action_rmse_rad: None, best_step: None, quantisers: Vec::new() };
        if o.resume {
            progress = state::load(&state_path, &mut live, &mut shadow, &mut opt).with_context(|| match &dp {
                Some(_) => "every rank reads the training state: keep out_dir on a filesystem all nodes share",
                None => "reading the training state",
            })?;
            if progress.step > c.steps {
                anyhow::bail!(
                    "{} is at step {}, past the {} steps asked: pass `--steps` of at least {}",
                    c.out_dir.display(),
                    progress.step,
                    c.steps,
                    progress.step
                );
            }
            println!("resumed {} at step {} of {}", c.out_dir.display(), progress.step, c.steps);
        }
        if let Some(d) = &dp {
            live.set_batch_shard(BatchShard { start: d.shard(c.batch_size).0, global: c.batch_size });
            d.start(&mut live, &mut shadow, &opt)?;
        }
        let leader = dp.as_ref().is_none_or(|d| d.world().is_leader());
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
        let metrics = if leader { Some(MetricsLog::open(&c.out_dir, o.resume.then_some(progress.step))?) } else { None };
        let bar = if leader { ProgressBar::new(c.steps as u64) } else { ProgressBar::hidden() };
        bar.set_style(ProgressStyle::with_template("train {bar:30} {pos}/{len} [{elapsed_precise}<{eta_precise}] {per_sec} {msg}")?);
        bar.set_position(progress.step as u64);
        let dir = checkpoint_dir(&c.out_dir);
        Ok(Self {
            c,
            model,
            device: o.device,
            resume: o.resume,
            stop_after: o.stop_after,
            live,
            shadow,
            ema,
            opt,
            progress,
            metrics,
            bar,
            dp,
            parameters,
            rates: Vec::new(),
            last_scores: None,
            state_path,
            last_ckpt: dir.join("last.safetensors"),
            best_ckpt: dir.join("best.safetensors"),
        })
    }

    /// A fresh run saves its untrained weights (servable: the baseline any trained checkpoint is compared
    /// with) and scores them on the held-out windows.
    fn score_untrained(&mut self, valset: Option<&ValidationSet>) -> Result<Option<Scores>, anyhow::Error> {
        let Some(metrics) = self.metrics.as_mut().filter(|_| !self.resume) else { return Ok(None) };
        self.shadow.save(&checkpoint_dir(&self.c.out_dir).join(format!("step_{:07}.safetensors", 0)))?;
        let Some(v) = valset else { return Ok(None) };
        let s = v.score(&mut self.shadow)?;
        metrics.push(val_row(0, &s))?;
        println!(
            "untrained: held-out action loss {:.4}, open-loop RMS {:.4} rad (executed part {:.4})",
            s.action_loss, s.action_rmse_rad, s.executed_rmse_rad
        );
        Ok(Some(s))
    }

    /// A distillation scores its teacher once on the held-out windows: the reference for the student's
    /// open-loop error (the action loss is the teacher's own, the diffusion loss).
    fn score_teacher(&self, valset: Option<&ValidationSet>) -> Result<Option<Scores>, anyhow::Error> {
        let (Some(v), PolicyKind::Consistency) = (valset, self.c.policy) else { return Ok(None) };
        let mut teacher = Learner::PlayFusion(crate::checkpoint::load(&self.c.consistency.teacher, self.device)?);
        let s = v.score(&mut teacher)?;
        let d = &self.model.diffusion;
        println!(
            "teacher ({:?}, {} steps): held-out diffusion loss {:.4}, open-loop RMS {:.4} rad (executed part {:.4})",
            d.sampler, d.inference_steps, s.action_loss, s.action_rmse_rad, s.executed_rmse_rad
        );
        Ok(Some(s))
    }

    /// The updates from the step reached to the end (or `stop_after`), batches built on a loader thread.
    fn steps(&mut self, builder: &BatchBuilder, valset: Option<&ValidationSet>, interrupted: &AtomicBool) -> Result<(), anyhow::Error> {
        let c = self.c;
        let end = self.end();
        let first = self.progress.step;
        let (rank, (start, local)) = match &self.dp {
            Some(d) => (d.world().rank, d.shard(c.batch_size)),
            None => (0, (0, c.batch_size)),
        };
        std::thread::scope(|scope| -> Result<(), anyhow::Error> {
            let (tx, rx) = std::sync::mpsc::sync_channel::<RawBatch>(c.prefetch_batches.max(1));
            scope.spawn(move || {
                for step in first..end {
                    // The global batch's windows come from (seed, step); each rank builds its own slice.
                    let mut rng = rand::rngs::StdRng::seed_from_u64(step_seed(c.seed, step));
                    let picked: Vec<_> =
                        (0..c.batch_size).map(|_| &builder.set.train[rng.random_range(0..builder.set.train.len())]).collect();
                    let mine = &picked[start as usize..(start + local) as usize];
                    if rank != 0 {
                        rng = rand::rngs::StdRng::seed_from_u64(rank_seed(c.seed, step, rank));
                    }
                    if tx.send(builder.build(mine, c.augmentation.random_shift_px, &mut rng)).is_err() {
                        return;
                    }
                }
            });
            let mut window_start = Instant::now();
            for step in first..end {
                let raw = rx.recv().context("the batch loader thread stopped")?;
                self.update(step, raw, first, &mut window_start)?;
                let asked = match &self.dp {
                    Some(d) => d.any(interrupted.load(Ordering::Relaxed), step)?,
                    None => interrupted.load(Ordering::Relaxed),
                };
                if asked {
                    interrupted.store(true, Ordering::Relaxed);
                }
                let stop = self.progress.step == end || asked;
                if let Some(v) = valset.filter(|_| self.progress.step % c.validation.every_steps == 0 || self.progress.step == c.steps) {
                    self.validate(v)?;
                }
                if self.progress.step % c.checkpoint_every_steps == 0 || stop {
                    self.save(valset.is_none())?;
                }
                if stop {
                    break;
                }
            }
            Ok(())
        })
    }

    fn end(&self) -> i64 {
        self.stop_after.unwrap_or(self.c.steps).min(self.c.steps)
    }

    /// One optimiser update (and the EMA's), logged every `log_every_steps`.
    fn update(&mut self, step: i64, raw: RawBatch, first: i64, window_start: &mut Instant) -> Result<(), anyhow::Error> {
        let c = self.c;
        // PlayFusion draws its noise for the global batch (BatchShard), so every rank seeds alike.
        let rank = self.dp.as_ref().map_or(0, |d| d.world().rank);
        let seed = if matches!(self.live, Learner::PlayFusion(_)) { step_seed(c.seed, step) } else { rank_seed(c.seed, step, rank) };
        tch::manual_seed(seed as i64 & i64::MAX);
        let (obs, actions) = raw.to_tensors(self.model, self.device);
        let mut loss = self.live.train_loss(&obs, &actions)?;
        let update = match &mut self.dp {
            Some(d) => {
                let update = self.opt.step_with(&loss.total, |grads| d.average_gradients(grads, step))?;
                d.after_update(&mut self.live, step)?;
                update
            }
            None => self.opt.step(&loss.total),
        };
        self.ema.update(step);
        self.progress.step = step + 1;
        let mut total = loss.total.double_value(&[]);
        let logs = self.progress.step % c.log_every_steps == 0 || self.progress.step == self.end();
        if let Some(d) = self.dp.as_ref().filter(|_| logs) {
            let means = d.mean(&[total, loss.action_loss], &format!("averaging the logged loss of step {}", step + 1))?;
            (total, loss.action_loss) = (means[0], means[1]);
        }
        if !total.is_finite() {
            anyhow::bail!("loss became {total} at step {}: lower optimizer.learning_rate or check the dataset's normalisation", step + 1);
        }
        self.bar.set_position(self.progress.step as u64);
        if let Some(metrics) = self.metrics.as_mut().filter(|_| logs) {
            let rate = (c.log_every_steps.min(self.progress.step - first) * c.batch_size) as f64 / window_start.elapsed().as_secs_f64();
            self.rates.push(rate);
            *window_start = Instant::now();
            self.bar.set_message(format!("loss {total:.4} {rate:.0} samples/s"));
            metrics.push(train_row(self.progress.step, update, total, &loss, rate))?;
        }
        Ok(())
    }

    /// Scores the EMA weights on the held-out windows; a new best is saved as best.safetensors.
    fn validate(&mut self, v: &ValidationSet) -> Result<(), anyhow::Error> {
        let step = self.progress.step;
        let Some(metrics) = self.metrics.as_mut() else { return Ok(()) }; // rank 0 validates for all
        let s = v.score(&mut self.shadow)?;
        metrics.push(val_row(step, &s))?;
        let served = s.teacher_gap_served.map_or(String::new(), |g| format!(", gap to the teacher at the served steps {g:.4}"));
        let line = format!(
            "step {step}: held-out action loss {:.4}, open-loop RMS {:.4} rad (executed {:.4}){served}",
            s.action_loss, s.action_rmse_rad, s.executed_rmse_rad
        );
        if self.bar.is_hidden() {
            println!("{line}")
        } else {
            self.bar.println(line)
        }
        if self.progress.best_val_action_rmse_rad.is_none_or(|b| s.action_rmse_rad < b) {
            self.progress.best_val_action_rmse_rad = Some(s.action_rmse_rad);
            self.progress.best_step = Some(step);
            self.shadow.save(&self.best_ckpt)?;
        }
        self.last_scores = Some(s);
        Ok(())
    }

    /// The numbered checkpoint (every `checkpoint_every_steps`), last (and best without validation),
    /// the training state for --resume, and the metrics plot.
    fn save(&mut self, best_follows_last: bool) -> Result<(), anyhow::Error> {
        let step = self.progress.step;
        let Some(metrics) = self.metrics.as_ref() else { return Ok(()) }; // only rank 0 writes
        if step % self.c.checkpoint_every_steps == 0 {
            self.shadow.save(&checkpoint_dir(&self.c.out_dir).join(format!("step_{step:07}.safetensors")))?;
        }
        self.shadow.save(&self.last_ckpt)?;
        if best_follows_last {
            self.shadow.save(&self.best_ckpt)?;
        }
        state::save(&self.state_path, &mut self.live, &self.shadow, &self.opt, &mut self.progress)?;
        metrics.plot()?;
        Ok(())
    }

    fn summary(self, set: &PlaySet, untrained: Option<Scores>, wall_s: f64) -> TrainSummary {
        let mut sorted = self.rates.clone();
        sorted.sort_by(f64::total_cmp);
        let c = self.c;
        TrainSummary {
            policy: c.policy,
            steps_done: self.progress.step,
            steps_total: c.steps,
            finished: self.progress.step >= c.steps,
            parameters: self.parameters,
            training_windows: set.train.len(),
            held_out_recordings: set.held_out_recordings.clone(),
            wall_s,
            samples_per_s_median: sorted.get(sorted.len() / 2).copied(),
            untrained,
            teacher: None,
            last: self.last_scores,
            best_step: self.progress.best_step,
            best_val_action_rmse_rad: self.progress.best_val_action_rmse_rad,
            best_checkpoint: self.best_ckpt.exists().then_some(self.best_ckpt),
            last_checkpoint: self.last_ckpt,
            distributed: self.dp.as_ref().map(DataParallel::report),
        }
    }
}
