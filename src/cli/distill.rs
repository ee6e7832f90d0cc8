//! `playfusion distill`: a consistency student from a trained PlayFusion checkpoint (train/distillation.rs),
//! on the trainer's loop, so it logs, validates, checkpoints and resumes as `train` does.

use super::train::{launch, Launch};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Distillation config (YAML, `policy: consistency`), e.g. config/distill/kitchen.yaml: the teacher
    /// checkpoint, its model config, the dataset, the time grid (`consistency.discretisation_steps`), the
    /// student's chaining timesteps and default steps (`consistency.sampling`), the optimiser and the
    /// schedule. Fields: docs/distillation.md.
    #[arg(long, required_unless_present = "resume", conflicts_with = "resume")]
    config: Option<PathBuf>,
    #[command(flatten)]
    run: Launch,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    launch(a.config, a.run, true)
}
