//! `playfusion train-completion`: fits the completion detector (model/completion.rs) on an imported play
//! dataset from its hindsight annotations alone. Every single-step segment (a compound one names several
//! tasks) says its task was done at the segment's end, so at any step of that recording the pair
//! (observation, instruction) is labelled done from the end on and not done up to `margin_s` before it
//! (the margin leaves the completion moment itself unlabelled). Kitchen tasks stay done once done, as
//! most play tasks do; a recording where a task is undone later would need shorter positive spans.
//! Batches are half done, half not, and `hard_fraction` of the not-done half comes from the hard pairs:
//! nearly done, or just after another task finished (a detector trained without them fired for a
//! plan's next step the moment the previous one finished). Another `other_fraction` comes from other-task
//! pairs: a recording's scenes against instructions surely none of its tasks (completion_tasks.rs).
//! Held out: the policy's validation recordings, scored per pair, per segment with the node's rule
//! (model/completion.rs, CompletionWatch), and for fires on tasks a recording never did. The trained
//! detector's task groups (which instructions name one task) go into its report for the node.

use crate::checkpoint;
use crate::data::batch::BatchBuilder;
use crate::data::play_set::PlaySet;
use crate::data::windows::Window;
use crate::model::completion::{CompletionDetector, CompletionRule, CompletionWatch};
use crate::model::config::ModelConfig;
use crate::model::embedding_cache::EmbeddingCache;
use crate::model::instruction_plan;
use crate::model::normalizer::LimitsNormalizer;
use crate::model::sentence_encoder::SentenceEncoder;
use crate::optimizer::{Optimizer, OptimizerSettings};
use crate::train::completion_tasks::{self, InstructionTasks, UnaskedFires};
use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};
use std::time::Instant;
use tch::{Device, Tensor};

pub struct CompletionOptions {
    /// The policy the detector serves beside: its model config shapes the inputs, its condition weights
    /// warm-start the detector's, and its validation split is reused.
    pub checkpoint: PathBuf,
    pub dataset: PathBuf,
    pub out: PathBuf,
    pub steps: i64,
    pub batch_size: usize,
    pub learning_rate: f64,
    pub hidden_dim: i64,
    /// Steps before a segment's end left unlabelled, seconds.
    pub margin_s: f64,
    /// Label every `stride`-th step of a recording.
    pub stride: usize,
    /// Share of the not-done half of a batch drawn from the hard pairs (see `Pairs`).
    pub hard_fraction: f64,
    /// Share of the not-done half drawn from other-task pairs (completion_tasks.rs).
    pub other_fraction: f64,
    /// Instructions at this cosine or nearer may name the same task: never paired as other tasks.
    pub same_task_cosine: f64,
    /// Share of the training recordings' last scenes two instructions must agree on to name one task.
    pub group_agreement: f64,
    pub validation_fraction: f64,
    /// Recordings to hold out by name (instead of `validation_fraction` of them).
    pub held_out: Vec<String>,
    pub seed: u64,
    /// The node's rule, used to score held-out segments.
    pub threshold: f64,
    pub confirmations: usize,
    /// Continue from this detector instead of a fresh one warm-started from the policy (with
    /// `steps` 0: only score it).
    pub init: Option<PathBuf>,
    pub language_model_dir: Option<PathBuf>,
    pub device: Device,
}

/// Held-out per-pair scores.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct PairScores {
    pub pairs: usize,
    pub accuracy: f64,
    /// Of the pairs called done, the fraction that were.
    pub precision: f64,
    /// Of the done pairs, the fraction called done.
    pub recall: f64,
    /// Mean p(done) over the done and over the not-done pairs (threshold-free separation).
    pub mean_p_done: f64,
    pub mean_p_not_done: f64,
}

/// Held-out per-segment scores under one rule, from 2 s before the attempt to 3 s after its end.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct SegmentScores {
    pub threshold: f64,
    pub confirmations: usize,
    pub segments: usize,
    /// Fired after the task was done, within 3 s of the segment's end.
    pub on_time: usize,
    /// Fired before the task was done (more than `margin_s` before the end): would skip a step.
    pub early: usize,
    /// Never fired in the span: would stall a plan.
    pub missed: usize,
    /// Median of (fired - end) over the on-time segments, seconds.
    pub median_delay_s: Option<f64>,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct CompletionReport {
    pub policy_checkpoint: String,
    pub dataset: String,
    pub steps: i64,
    pub wall_s: f64,
    pub warm_started_tensors: usize,
    pub training_pairs_done: usize,
    pub training_pairs_not_done: usize,
    pub training_pairs_hard: usize,
    pub training_pairs_other: usize,
    pub hard_fraction: f64,
    pub other_fraction: f64,
    pub same_task_cosine: f64,
    pub group_agreement: f64,
    pub threshold: f64,
    pub confirmations: usize,
    pub held_out_recordings: Vec<String>,
    pub held_out_pairs: PairScores,
    pub held_out_segments: SegmentScores,
    /// The same spans under other thresholds and confirmation counts, to choose the node's.
    pub held_out_sweep: Vec<SegmentScores>,
    pub held_out_traces: Vec<SegmentTrace>,
    /// The rule's fires on tasks a held-out recording never did (each watched from start to end).
    pub held_out_unasked: UnaskedFires,
    /// The same under other thresholds and confirmation counts (the node's `completion.unasked`).
    pub held_out_unasked_sweep: Vec<UnaskedFires>,
    /// The single-step training instructions grouped into tasks by the trained detector.
    pub tasks: Vec<Vec<String>>,
}

/// The labelled pairs of some episodes: done, not done, and the hard part of not done (the last 3 s
/// before the margin, where the task looks nearly done, and the 3 s after another task of the same
/// recording finished, where the arm is in a just-finished pose).
struct Pairs {
    done: Vec<Window>,
    not_done: Vec<Window>,
    hard: Vec<Window>,
    /// Scenes against instructions surely not done in their recording.
    other: Vec<Window>,
}

/// Every `stride`-th step of the episodes `ids` against each of their single-step segments.
fn labelled_pairs(set: &PlaySet, ids: &[usize], margin_steps: usize, stride: usize, dt_s: f64, tasks: &InstructionTasks) -> Pairs {
    let near = (3.0 / dt_s).round() as usize;
    let mut out = Pairs { done: Vec::new(), not_done: Vec::new(), hard: Vec::new(), other: Vec::new() };
    for &e in ids {
        out.other.extend(completion_tasks::other_task_pairs(set, e, stride, tasks));
        let ep = &set.episodes[e];
        let singles: Vec<_> = ep.index.segments.iter().filter(|s| instruction_plan::steps(&s.instruction).len() == 1).collect();
        for s in &singles {
            for step in (0..ep.index.steps).step_by(stride.max(1)) {
                let w = Window { episode: e, step, instruction: s.instruction.clone() };
                if step >= s.end {
                    out.done.push(w);
                } else if step + margin_steps <= s.end {
                    let nearly = step + margin_steps + near > s.end;
                    let after_other = singles.iter().any(|o| o.end != s.end && step >= o.end && step < o.end + near);
                    if nearly || after_other {
                        out.hard.push(w.clone());
                    }
                    out.not_done.push(w);
                }
            }
        }
    }
    out
}

fn probabilities(detector: &mut CompletionDetector, builder: &BatchBuilder, windows: &[&Window], batch: usize, device: Device) -> Vec<f64> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(0);
    windows
        .chunks(batch.max(1))
        .flat_map(|c| {
            let (obs, _) = builder.build(c, 0, &mut rng).to_tensors(builder.model, device);
            detector.probability(&obs)
        })
        .collect()
}

fn score_pairs(
    detector: &mut CompletionDetector,
    builder: &BatchBuilder,
    done: &[Window],
    not_done: &[Window],
    o: &CompletionOptions,
) -> PairScores {
    fn pick(v: &[Window], n: usize) -> Vec<&Window> {
        v.iter().step_by((v.len() / n).max(1)).take(n).collect()
    }
    let (d, n) = (pick(done, 512), pick(not_done, 512));
    let (pd, pn) = (probabilities(detector, builder, &d, 64, o.device), probabilities(detector, builder, &n, 64, o.device));
    let tp = pd.iter().filter(|&&p| p >= o.threshold).count();
    let fp = pn.iter().filter(|&&p| p >= o.threshold).count();
    let total = pd.len() + pn.len();
    PairScores {
        pairs: total,
        accuracy: (tp + pn.len() - fp) as f64 / total.max(1) as f64,
        precision: tp as f64 / (tp + fp).max(1) as f64,
        recall: tp as f64 / pd.len().max(1) as f64,
        mean_p_done: pd.iter().sum::<f64>() / pd.len().max(1) as f64,
        mean_p_not_done: pn.iter().sum::<f64>() / pn.len().max(1) as f64,
    }
}

/// The probabilities over one held-out single-step segment, 2 s before the attempt to 3 s after its end.
struct Span {
    recording: String,
    instruction: String,
    start: usize,
    end: usize,
    /// (step, p)
    points: Vec<(usize, f64)>,
}

/// One held-out segment under the chosen rule, for finding which tasks the detector gets wrong.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SegmentTrace {
    pub recording: String,
    pub instruction: String,
    pub start_s: f64,
    pub end_s: f64,
    /// When the rule fired (None: never in the span).
    pub fired_s: Option<f64>,
    /// Highest p in the span more than the margin before the task was done.
    pub max_p_before: f64,
}

fn segment_spans(detector: &mut CompletionDetector, builder: &BatchBuilder, ids: &[usize], device: Device) -> Vec<Span> {
    let dt = builder.model.dt_s;
    let (before, after) = ((2.0 / dt).round() as usize, (3.0 / dt).round() as usize);
    let mut out = Vec::new();
    for &e in ids {
        let ep = &builder.set.episodes[e];
        for s in ep.index.segments.iter().filter(|s| instruction_plan::steps(&s.instruction).len() == 1) {
            let span: Vec<Window> = (s.start.saturating_sub(before)..(s.end + after).min(ep.index.steps))
                .map(|step| Window { episode: e, step, instruction: s.instruction.clone() })
                .collect();
            let p = probabilities(detector, builder, &span.iter().collect::<Vec<_>>(), 64, device);
            let points = span.iter().map(|w| w.step).zip(p).collect();
            out.push(Span {
                recording: builder.set.index.episodes[e].clone(),
                instruction: s.instruction.clone(),
                start: s.start,
                end: s.end,
                points,
            });
        }
    }
    out
}

/// The step at which the node's rule (CompletionWatch) fires, watching from the span's start.
fn fired(span: &Span, threshold: f64, confirmations: usize) -> Option<usize> {
    let mut watch = CompletionWatch::new(CompletionRule { threshold, confirmations, ..Default::default() });
    span.points.iter().find_map(|&(step, p)| watch.update(p).then_some(step))
}

fn score_segments(spans: &[Span], threshold: f64, confirmations: usize, margin_steps: usize, dt: f64) -> SegmentScores {
    let mut out = SegmentScores { threshold, confirmations, ..Default::default() };
    let mut delays = Vec::new();
    for span in spans {
        out.segments += 1;
        match fired(span, threshold, confirmations) {
            None => out.missed += 1,
            Some(t) if t + margin_steps <= span.end => out.early += 1,
            Some(t) => {
                out.on_time += 1;
                delays.push((t as f64 - span.end as f64) * dt);
            }
        }
    }
    delays.sort_by(f64::total_cmp);
    out.median_delay_s = delays.get(delays.len() / 2).copied();
    out
}

fn traces(spans: &[Span], threshold: f64, confirmations: usize, margin_steps: usize, dt: f64) -> Vec<SegmentTrace> {
    spans
        .iter()
        .map(|s| SegmentTrace {
            recording: s.recording.clone(),
            instruction: s.instruction.clone(),
            start_s: s.start as f64 * dt,
            end_s: s.end as f64 * dt,
            fired_s: fired(s, threshold, confirmations).map(|t| t as f64 * dt),
            max_p_before: s.points.iter().filter(|(k, _)| k + margin_steps <= s.end).map(|&(_, p)| p).fold(0.0, f64::max),
        })
        .collect()
}

/// The detector to train: `--init`'s, or a fresh one warm-started from the policy's vision and language
/// weights (with the count of tensors copied).
fn initial_detector(o: &CompletionOptions, model: &ModelConfig) -> anyhow::Result<(CompletionDetector, usize)> {
    Ok(match &o.init {
        Some(path) => (checkpoint::load_completion(path, o.device)?.0, 0),
        None => {
            let mut d = CompletionDetector::new(model, o.hidden_dim, o.device);
            let (meta, tensors) = checkpoint::read_tensors(&o.checkpoint)?;
            let normalizer: LimitsNormalizer = serde_json::from_str(meta.get("state_normalizer").map(String::as_str).unwrap_or("null"))
                .with_context(|| format!("{}: no state normaliser in its metadata", o.checkpoint.display()))?;
            let warm = d.warm_start(&tensors, &normalizer);
            (d, warm)
        }
    })
}

/// `o.steps` updates on balanced batches: half done pairs, half not-done (a share of them hard).
fn fit_detector(
    detector: &mut CompletionDetector,
    opt: &mut Optimizer,
    builder: &BatchBuilder,
    pairs: &Pairs,
    model: &ModelConfig,
    o: &CompletionOptions,
) -> anyhow::Result<()> {
    let bar = ProgressBar::new(o.steps as u64);
    bar.set_style(ProgressStyle::with_template("train-completion {bar:30} {pos}/{len} [{elapsed_precise}<{eta_precise}] {msg}")?);
    let mut rng = rand::rngs::StdRng::seed_from_u64(o.seed);
    let half = (o.batch_size / 2).max(1);
    for step in 0..o.steps {
        let mut picked: Vec<&Window> = (0..half).map(|_| &pairs.done[rng.random_range(0..pairs.done.len())]).collect();
        for _ in 0..half {
            let u: f64 = rng.random();
            let pool = match () {
                _ if u < o.hard_fraction && !pairs.hard.is_empty() => &pairs.hard,
                _ if u >= o.hard_fraction && u < o.hard_fraction + o.other_fraction && !pairs.other.is_empty() => &pairs.other,
                _ => &pairs.not_done,
            };
            picked.push(&pool[rng.random_range(0..pool.len())]);
        }
        let labels: Vec<f32> = (0..2 * half).map(|i| if i < half { 1.0 } else { 0.0 }).collect();
        let (obs, _) = builder.build(&picked, 2, &mut rng).to_tensors(model, o.device);
        let loss = detector.loss(&obs, &Tensor::from_slice(&labels).to_device(o.device));
        opt.step(&loss);
        bar.inc(1);
        if (step + 1) % 50 == 0 {
            bar.set_message(format!("loss {:.4}", loss.double_value(&[])));
        }
    }
    bar.finish_and_clear();
    Ok(())
}

pub fn train_completion(o: &CompletionOptions) -> anyhow::Result<CompletionReport> {
    let started = Instant::now();
    let model = checkpoint::read_config(&o.checkpoint)
        .or_else(|_| checkpoint::load_served(&o.checkpoint, Device::Cpu).map(|s| s.config().clone()))
        .with_context(|| format!("reading the policy {}", o.checkpoint.display()))?;
    let set = PlaySet::open(&o.dataset, &model, &o.held_out, o.validation_fraction, o.seed)?;
    let held: Vec<usize> = (0..set.episodes.len()).filter(|&i| set.held_out_recordings.contains(&set.index.episodes[i])).collect();
    let train: Vec<usize> = (0..set.episodes.len()).filter(|i| !held.contains(i)).collect();
    let margin = (o.margin_s / model.dt_s).round() as usize;
    let encoder = SentenceEncoder::load(o.language_model_dir.as_deref(), Device::Cpu)?;
    let all = set.all_instructions();
    let embeddings = EmbeddingCache::embedding_map(&encoder, &all)?;
    drop(encoder);
    let tasks = InstructionTasks::new(&all, &embeddings, policy_codes(&o.checkpoint, &all, &embeddings), o.same_task_cosine);
    let Pairs { done, not_done, hard, other } = labelled_pairs(&set, &train, margin, o.stride, model.dt_s, &tasks);
    let held_pairs = labelled_pairs(&set, &held, margin, o.stride, model.dt_s, &tasks);
    anyhow::ensure!(
        !done.is_empty() && !not_done.is_empty(),
        "{}: no single-step segment gives both done and not-done pairs; the detector needs annotated task completions",
        o.dataset.display()
    );
    let builder = BatchBuilder { set: &set, model: &model, embeddings: &embeddings };

    tch::manual_seed(o.seed as i64);
    let (mut detector, warm) = initial_detector(o, &model)?;
    let settings = OptimizerSettings { learning_rate: o.learning_rate, warmup_steps: 100, ..Default::default() };
    let mut opt = Optimizer::new(&detector.vs, &settings, o.steps)?;
    let counts = (done.len(), not_done.len(), hard.len(), other.len());
    println!(
        "completion detector: {} done / {} not-done / {} other-task training pairs from {} recordings; {warm} tensors warm-started from {}",
        done.len(),
        not_done.len(),
        other.len(),
        train.len(),
        o.checkpoint.display()
    );

    fit_detector(&mut detector, &mut opt, &builder, &Pairs { done, not_done, hard, other }, &model, o)?;
    let held_out_pairs = if held_pairs.done.is_empty() {
        PairScores::default()
    } else {
        score_pairs(&mut detector, &builder, &held_pairs.done, &held_pairs.not_done, o)
    };
    let spans = segment_spans(&mut detector, &builder, &held, o.device);
    let held_out_segments = score_segments(&spans, o.threshold, o.confirmations, margin, model.dt_s);
    let held_out_sweep =
        [0.5, 0.7, 0.8, 0.9, 0.95].iter().flat_map(|&t| [3, 5, 8].map(|c| score_segments(&spans, t, c, margin, model.dt_s))).collect();
    let task_groups = completion_tasks::task_groups(&mut detector, &builder, &train, &tasks, o.group_agreement, o.device);
    let rules: Vec<CompletionRule> = std::iter::once((o.threshold, 8))
        .chain([0.9, 0.95].iter().flat_map(|&t| [3, 5, 8, 12].map(|c| (t, c))))
        .map(|(threshold, confirmations)| CompletionRule { threshold, confirmations, ..Default::default() })
        .collect();
    let mut unasked =
        completion_tasks::unasked_fires(&mut detector, &builder, &held, o.stride.max(5), &tasks, &task_groups, &rules, o.device);
    let held_out_unasked = unasked.remove(0);
    let report = CompletionReport {
        policy_checkpoint: o.checkpoint.display().to_string(),
        dataset: o.dataset.display().to_string(),
        steps: o.steps,
        wall_s: started.elapsed().as_secs_f64(),
        warm_started_tensors: warm,
        training_pairs_done: counts.0,
        training_pairs_not_done: counts.1,
        training_pairs_hard: counts.2,
        training_pairs_other: counts.3,
        hard_fraction: o.hard_fraction,
        other_fraction: o.other_fraction,
        same_task_cosine: o.same_task_cosine,
        group_agreement: o.group_agreement,
        threshold: o.threshold,
        confirmations: o.confirmations,
        held_out_recordings: set.held_out_recordings.clone(),
        held_out_pairs,
        held_out_segments,
        held_out_sweep,
        held_out_traces: traces(&spans, o.threshold, o.confirmations, margin, model.dt_s),
        held_out_unasked,
        held_out_unasked_sweep: unasked,
        tasks: task_groups,
    };
    checkpoint::save_completion(&detector, &serde_json::to_value(&report)?, &o.out)?;
    Ok(report)
}

/// The policy's language code of each instruction (empty for a policy without a language VQ).
fn policy_codes(
    policy: &Path,
    texts: &[String],
    embeddings: &std::collections::BTreeMap<String, Vec<f32>>,
) -> std::collections::HashMap<String, i64> {
    let Ok(served) = checkpoint::load_served(policy, Device::Cpu) else {
        return Default::default();
    };
    let rows: Vec<Tensor> = texts.iter().map(|t| Tensor::from_slice(&embeddings[t])).collect();
    match (rows.is_empty(), served.language_codes(&Tensor::stack(&rows, 0))) {
        (false, Some(codes)) => texts.iter().cloned().zip(codes).collect(),
        _ => Default::default(),
    }
}

/// Where a detector is written by default: beside the policy, `<stem>.completion.safetensors`.
pub fn default_out(policy: &Path) -> PathBuf {
    let stem = policy.file_stem().map(|s| s.to_string_lossy().to_string()).unwrap_or_else(|| "policy".into());
    policy.with_file_name(format!("{stem}.completion.safetensors"))
}
