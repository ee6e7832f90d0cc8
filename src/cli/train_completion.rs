//! `playfusion train-completion`: the completion detector p(done | images, joint state, instruction)
//! beside a policy, from the dataset's hindsight annotations.

use crate::train::completion::{default_out, train_completion, CompletionOptions};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// The policy checkpoint it serves beside (its inputs, warm start and validation split).
    #[arg(long)]
    checkpoint: PathBuf,
    /// Imported dataset folder (the policy's training data).
    #[arg(long)]
    dataset: PathBuf,
    /// Detector file to write (default: `<checkpoint stem>.completion.safetensors` beside it).
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long, default_value_t = 3000)]
    steps: i64,
    #[arg(long, default_value_t = 64)]
    batch: usize,
    #[arg(long, default_value_t = 3e-4)]
    learning_rate: f64,
    #[arg(long, default_value_t = 256)]
    hidden_dim: i64,
    /// Seconds before a segment's end left unlabelled (the completion moment is fuzzy).
    #[arg(long, default_value_t = 0.5)]
    margin_s: f64,
    /// Label every N-th step of each recording.
    #[arg(long, default_value_t = 2)]
    stride: usize,
    /// Share of the not-done half of each batch drawn from hard pairs (nearly done, or just after
    /// another task finished).
    #[arg(long, default_value_t = 0.5)]
    hard_fraction: f64,
    /// Share of the not-done half drawn from other-task pairs: scenes against instructions surely
    /// none of their recording's tasks (assumes the annotations name every task a recording completed;
    /// 0 turns them off).
    #[arg(long, default_value_t = 0.25)]
    other_fraction: f64,
    /// Instructions at this all-MiniLM-L6-v2 cosine or nearer (or on one language code) may name the
    /// same task, and are never paired as other tasks.
    #[arg(long, default_value_t = 0.5)]
    same_task_cosine: f64,
    /// Training instructions name one task when the training recordings' last scenes the trained
    /// detector calls each done overlap by this much on average (Jaccard); the groups go into its report.
    #[arg(long, default_value_t = 0.4)]
    group_agreement: f64,
    /// Fraction of recordings held out; with the policy's seed this is the policy's split.
    #[arg(long, default_value_t = 0.05)]
    validation_fraction: f64,
    /// Hold out these recordings by name instead (e.g. the policy's validation.recordings).
    #[arg(long, num_args = 1..)]
    held_out: Vec<String>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// The node's rule, used to score held-out segments: p >= threshold ...
    #[arg(long, default_value_t = 0.9)]
    threshold: f64,
    /// ... this many decisions in a row.
    #[arg(long, default_value_t = 3)]
    confirmations: usize,
    /// Continue from this detector instead of a fresh one (with --steps 0: only score it).
    #[arg(long)]
    init: Option<PathBuf>,
    #[arg(long)]
    model_dir: Option<PathBuf>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    anyhow::ensure!((0.0..=1.0).contains(&a.hard_fraction), "--hard-fraction {}: a share in [0, 1]", a.hard_fraction);
    anyhow::ensure!(
        a.other_fraction >= 0.0 && a.hard_fraction + a.other_fraction <= 1.0,
        "--other-fraction {}: a share in [0, 1 - hard fraction {}]",
        a.other_fraction,
        a.hard_fraction
    );
    anyhow::ensure!(a.steps >= 0 && a.batch >= 2, "--steps must be at least 0 and --batch at least 2");
    anyhow::ensure!((0.0..1.0).contains(&a.threshold), "--threshold {}: a probability in [0, 1)", a.threshold);
    let out = a.out.unwrap_or_else(|| default_out(&a.checkpoint));
    let json = a.json;
    let o = CompletionOptions {
        checkpoint: a.checkpoint,
        dataset: a.dataset,
        out: out.clone(),
        steps: a.steps,
        batch_size: a.batch,
        learning_rate: a.learning_rate,
        hidden_dim: a.hidden_dim,
        margin_s: a.margin_s,
        stride: a.stride,
        hard_fraction: a.hard_fraction,
        other_fraction: a.other_fraction,
        same_task_cosine: a.same_task_cosine,
        group_agreement: a.group_agreement,
        validation_fraction: a.validation_fraction,
        held_out: a.held_out,
        seed: a.seed,
        threshold: a.threshold,
        confirmations: a.confirmations,
        init: a.init,
        language_model_dir: a.model_dir,
        device: tch::Device::cuda_if_available(),
    };
    let r = train_completion(&o)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    let (p, s) = (&r.held_out_pairs, &r.held_out_segments);
    println!("{}: {} steps in {:.0} s", out.display(), r.steps, r.wall_s);
    println!("  held-out pairs ({}): accuracy {:.3}, precision {:.3}, recall {:.3}", p.pairs, p.accuracy, p.precision, p.recall);
    for s in std::iter::once(s).chain(&r.held_out_sweep) {
        let delay = s.median_delay_s.map_or("-".into(), |d| format!("{d:.2} s"));
        println!(
            "  held-out segments ({}), p >= {} for {} decisions: on time {}, early {}, missed {}; median delay {delay}",
            s.segments, s.threshold, s.confirmations, s.on_time, s.early, s.missed
        );
    }
    for u in std::iter::once(&r.held_out_unasked).chain(&r.held_out_unasked_sweep) {
        println!(
            "  held-out tasks never done, p >= {} for {} decisions: fired on {} of {} (recording, task) pairs; mean p(done) {:.3}",
            u.threshold, u.confirmations, u.fired, u.watched, u.mean_p
        );
    }
    println!("  {} task groups of single-step training instructions (written into the report for the node)", r.tasks.len());
    Ok(())
}
