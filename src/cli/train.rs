//! `playfusion train`: PlayFusion (or a baseline) on an imported play dataset, from a config or resumed.

use crate::train::config::{PolicyKind, TrainConfig};
use crate::train::run::{train, TrainOptions};
use anyhow::Context;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Train config (YAML), e.g. config/train/cpu.yaml. Its `policy` picks the method, all on the same
    /// condition g (language goal, vision, state) and action chunk: `playfusion` (the paper, eq. 5),
    /// `gcbc` (goal-conditioned BC, an MSE head), `cbet` (C-BeT, Cui et al. 2022: k-means bins, causal
    /// transformer, focal loss + offsets; section `cbet:`), `play_lmp` (Play-LMP, Lynch et al. 2019:
    /// latent plan with recognition, proposal and beta-KL; section `play_lmp:`).
    #[arg(long, required_unless_present = "resume", conflicts_with = "resume")]
    config: Option<PathBuf>,
    #[command(flatten)]
    run: Launch,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    launch(a.config, a.run, false)
}

/// What `train` and `distill` share besides their config: a run to resume, how far to go, and output.
#[derive(clap::Args)]
pub(crate) struct Launch {
    /// Continue the run in this folder exactly where it stopped (its train_config.yaml and
    /// train_state.safetensors).
    #[arg(long, value_name = "RUN_DIR")]
    resume: Option<PathBuf>,
    /// Stop after this many updates in total, saving the state (as an interruption would).
    #[arg(long)]
    stop_after: Option<i64>,
    /// Total updates of the run, replacing the config's `steps`. With --resume it extends (or
    /// shortens) a run: the cosine decay is re-spread over the new total from the step reached
    /// (a warm restart), and the run's train_config.yaml records the new total.
    #[arg(long)]
    steps: Option<i64>,
    /// all-MiniLM-L6-v2 folder (default: $PLAYFUSION_MINILM_DIR, then the bootstrap's copy).
    #[arg(long)]
    model_dir: Option<PathBuf>,
    /// Print the run summary as JSON.
    #[arg(long)]
    json: bool,
}

/// Runs (or resumes) the training `config` describes; `distill` says which command asked, so each
/// refuses the other's configs with the command to use.
pub(crate) fn launch(config: Option<PathBuf>, a: Launch, distill: bool) -> anyhow::Result<()> {
    let (mut config, resume) = match (config, a.resume) {
        (Some(path), None) => (TrainConfig::from_yaml_file(&path)?, false),
        (None, Some(dir)) => {
            (TrainConfig::from_yaml_file(&dir.join("train_config.yaml")).with_context(|| format!("resuming {}", dir.display()))?, true)
        }
        _ => unreachable!("clap requires exactly one of --config and --resume"),
    };
    match (distill, config.policy == PolicyKind::Consistency) {
        (true, false) => anyhow::bail!(
            "this config trains `policy: {:?}`; distil with a config of `policy: consistency` (config/distill/), or run `playfusion train`",
            config.policy
        ),
        (false, true) => {
            anyhow::bail!("this config distils a consistency student (`policy: consistency`): run it with `playfusion distill`")
        }
        _ => {}
    }
    if let Some(n) = a.steps {
        anyhow::ensure!(n >= 1, "--steps {n}: a run needs at least 1 step");
        config.steps = n;
    }
    // Under torchrun each rank of a node takes its own GPU (LOCAL_RANK), as PyTorch DDP does.
    let device = match (tch::Device::cuda_if_available(), crate::distributed::World::from_env()?) {
        (tch::Device::Cuda(_), Some(w)) => tch::Device::Cuda(w.local_rank),
        (d, _) => d,
    };
    let what = if distill { "distilled" } else { "trained" };
    let s = train(&TrainOptions { config, resume, stop_after: a.stop_after, language_model_dir: a.model_dir, device })?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
        return Ok(());
    }
    println!(
        "{what} {} of {} steps in {:.0} s ({:.0} samples/s median); last checkpoint {}",
        s.steps_done,
        s.steps_total,
        s.wall_s,
        s.samples_per_s_median.unwrap_or(0.0),
        s.last_checkpoint.display()
    );
    if let (Some(u), Some(l)) = (s.untrained, s.last) {
        println!(
            "held-out open-loop RMS: {:.4} rad untrained -> {:.4} rad now (best {:.4} at step {})",
            u.action_rmse_rad,
            l.action_rmse_rad,
            s.best_val_action_rmse_rad.unwrap_or(f64::NAN),
            s.best_step.unwrap_or(0)
        );
    }
    Ok(())
}
