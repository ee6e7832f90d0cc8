//! `playfusion inspect-checkpoint`: what a checkpoint holds (config, horizons, joints), after fully
//! validating it.

use crate::checkpoint;
use anyhow::Context;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    file: PathBuf,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let policy = checkpoint::load(&a.file, tch::Device::Cpu).with_context(|| format!("inspecting {}", a.file.display()))?;
    let c = &policy.config;
    println!("{}: PlayFusion policy, {} parameters", a.file.display(), policy.parameter_count());
    println!(
        "  joints {:?} + gripper, dt {} s, T_o {}, horizon {}, T_a {}",
        c.joint_names, c.dt_s, c.obs_horizon, c.horizon, c.action_horizon
    );
    println!("  cameras {:?}", c.cameras.iter().map(|c| format!("{} {}x{}", c.name, c.height, c.width)).collect::<Vec<_>>());
    println!(
        "  U-Net {:?}, VQ {} ({} codes, {:.0}% of channels); language VQ {} ({} codes)",
        c.unet.down_dims,
        c.unet.vq.enabled,
        c.unet.vq.codebook_size,
        c.unet.quantised_fraction * 100.0,
        c.language.vq.enabled,
        c.language.vq.codebook_size
    );
    println!(
        "  diffusion {:?}, N {}, sampler {:?} K {}",
        c.diffusion.beta_schedule, c.diffusion.train_steps, c.diffusion.sampler, c.diffusion.inference_steps
    );
    Ok(())
}
