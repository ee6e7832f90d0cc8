//! `playfusion inspect-scheduler`: a noise schedule's betas and alphas_cumprod and the sampler's timesteps.

use crate::model::config::{BetaSchedule, DiffusionConfig, ModelConfig, SamplerKind};
use crate::model::diffusion::NoiseScheduler;
use clap::ValueEnum;

/// Beta schedules, spelled as diffusers and the model config spell them (`squaredcos_cap_v2`); the
/// kebab-case `squaredcos-cap-v2` is accepted too.
#[derive(Clone, Copy, ValueEnum)]
enum ScheduleArg {
    #[value(name = "squaredcos_cap_v2", alias = "squaredcos-cap-v2")]
    SquaredcosCapV2,
    Linear,
}

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, value_enum, default_value_t = ScheduleArg::SquaredcosCapV2)]
    schedule: ScheduleArg,
    /// N, number of diffusion timesteps.
    #[arg(long, default_value_t = 50)]
    train_steps: usize,
    #[arg(long, value_enum, default_value_t = SamplerKind::Ddpm)]
    sampler: SamplerKind,
    /// K, DDIM steps.
    #[arg(long, default_value_t = 10)]
    inference_steps: usize,
    #[arg(long, default_value_t = 1e-4)]
    beta_start: f64,
    #[arg(long, default_value_t = 0.02)]
    beta_end: f64,
    /// Machine-readable output.
    #[arg(long)]
    json: bool,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let beta_schedule = match a.schedule {
        ScheduleArg::SquaredcosCapV2 => BetaSchedule::SquaredcosCapV2,
        ScheduleArg::Linear => BetaSchedule::Linear,
    };
    let cfg = DiffusionConfig {
        beta_schedule,
        train_steps: a.train_steps,
        beta_start: a.beta_start,
        beta_end: a.beta_end,
        inference_steps: a.inference_steps,
        ..Default::default()
    };
    let probe = ModelConfig { diffusion: cfg.clone(), ..Default::default() };
    probe.validate("command line")?;
    let s = NoiseScheduler::new(&cfg);
    let timesteps = s.timesteps(a.sampler, a.inference_steps);
    if a.json {
        let v = serde_json::json!({
            "schedule": format!("{beta_schedule:?}"), "train_steps": a.train_steps, "sampler": format!("{:?}", a.sampler),
            "betas": s.betas, "alphas_cumprod": s.alphas_cumprod, "timesteps": timesteps,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!("{:>5} {:>12} {:>14}", "t", "beta", "alpha_cumprod");
    for t in 0..a.train_steps {
        println!("{t:>5} {:>12.8} {:>14.8}", s.betas[t], s.alphas_cumprod[t]);
    }
    println!("{:?} timesteps ({}): {timesteps:?}", a.sampler, timesteps.len());
    Ok(())
}
