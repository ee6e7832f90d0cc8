//! `playfusion inspect-checkpoint`: what a checkpoint holds (which policy, config, horizons, joints),
//! after fully validating it.

use crate::checkpoint::{self, Served};
use crate::model::baselines::BaselineKind;
use crate::model::config::ModelConfig;
use anyhow::Context;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// A policy checkpoint: PlayFusion (a diffusion policy or a consistency student), GCBC, C-BeT or
    /// Play-LMP (its `format` says which).
    file: PathBuf,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let served = checkpoint::load_served(&a.file, tch::Device::Cpu).with_context(|| format!("inspecting {}", a.file.display()))?;
    let c = served.config().clone();
    let parameters: i64 = match &served {
        Served::PlayFusion(p) => p.parameter_count(),
        Served::Baseline(p) => p.core().vs.trainable_variables().iter().map(|t| t.numel() as i64).sum(),
    };
    println!("{}: {} policy, {parameters} parameters", a.file.display(), served.name());
    println!(
        "  joints {:?} + gripper, dt {} s, T_o {}, horizon {}, T_a {}",
        c.joint_names, c.dt_s, c.obs_horizon, c.horizon, c.action_horizon
    );
    println!("  cameras {:?}", c.cameras.iter().map(|c| format!("{} {}x{}", c.name, c.height, c.width)).collect::<Vec<_>>());
    println!("  {} training instructions", served.training_instructions().len());
    match &served {
        Served::PlayFusion(p) => {
            print_playfusion(&c);
            if let Some(s) = &p.consistency {
                println!(
                    "  consistency student of {} (playfusion distill, {} grid steps, DSM weight {}): {} steps by default, chaining timesteps {:?}, initial noise scale {}, re-noised {}, output read as {}",
                    s.teacher,
                    s.discretisation_steps,
                    s.dsm_weight,
                    s.sampling.steps,
                    s.sampling.chain_timesteps,
                    s.sampling.initial_noise_scale,
                    s.sampling.renoise,
                    s.sampling.parameterisation
                );
            }
        }
        Served::Baseline(p) => {
            let s = p.settings();
            println!("  language VQ {} ({} codes)", p.core().config.language.vq.enabled, c.language.vq.codebook_size);
            match p.kind() {
                BaselineKind::Gcbc => println!("  GCBC head: hidden {}", s.gcbc.hidden_dim),
                BaselineKind::Cbet => println!(
                    "  C-BeT: {} k-means bins, transformer width {} x {} layers x {} heads, focal gamma {}, offset weight {}, temperature {}",
                    s.cbet.bins, s.cbet.width, s.cbet.layers, s.cbet.heads, s.cbet.focal_gamma, s.cbet.offset_loss_weight, s.cbet.temperature
                ),
                BaselineKind::PlayLmp => println!(
                    "  Play-LMP: latent plan {}, recognition GRU {} x 2 directions, MLPs {}, beta {}",
                    s.play_lmp.latent_dim, s.play_lmp.recognition_dim, s.play_lmp.hidden_dim, s.play_lmp.beta
                ),
            }
        }
    }
    Ok(())
}

fn print_playfusion(c: &ModelConfig) {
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
}
