//! Straight-through estimation: the diffusion loss alone reaches the layers in front of each VQ, and
//! every preset and ablation switch builds, trains one step and samples chunks of the right shape.

mod common;

use playfusion::data::synthetic::SyntheticPlay;
use playfusion::model::config::{ModelConfig, SamplerKind};
use playfusion::model::policy::PlayFusionPolicy;
use std::path::Path;
use tch::{Device, Kind};

fn grad_norm(policy: &PlayFusionPolicy, prefix: &str) -> f64 {
    let vars = policy.vs.variables();
    let mut total = 0.0;
    let mut seen = 0;
    for (name, t) in vars.iter().filter(|(n, _)| n.starts_with(prefix)) {
        let g = t.grad();
        assert!(g.defined(), "{name} has no gradient");
        total += g.pow_tensor_scalar(2).sum(Kind::Float).double_value(&[]);
        seen += 1;
    }
    assert!(seen > 0, "no parameters under {prefix}");
    total.sqrt()
}

#[test]
fn diffusion_loss_reaches_the_encoders_through_both_quantisers() {
    let mut config = common::tiny_config();
    // Quantise every bottleneck channel: the mid blocks then reach the output only through the VQ.
    config.unet.quantised_fraction = 1.0;
    let play = SyntheticPlay::new(&config, &["a", "b"], &[1, 1], 0, Device::Cpu);
    let mut policy = PlayFusionPolicy::new(&config, Device::Cpu);
    let (obs, actions) = play.batch(8);
    let terms = policy.loss(&obs, &actions).unwrap();
    assert!(terms.unet_vq.is_some() && terms.language_vq.is_some());
    terms.diffusion_loss.backward();
    assert!(grad_norm(&policy, "cond.language.mlp") > 0.0, "language MLP gets the diffusion gradient through the language VQ");
    assert!(grad_norm(&policy, "unet.mid") > 0.0, "U-Net encoder gets the diffusion gradient through the U-Net VQ");
    let codebook = policy.vs.variables()["unet.vq.codebook"].grad();
    assert!(!codebook.defined() || codebook.abs().sum(Kind::Float).double_value(&[]) == 0.0, "diffusion loss does not move the codebook");
}

fn exercise(config: &ModelConfig, label: &str) {
    let play = SyntheticPlay::new(config, &["a", "b"], &[1, 1], 0, Device::Cpu);
    let mut policy = PlayFusionPolicy::new(config, Device::Cpu);
    let (obs, actions) = play.batch(2);
    let terms = policy.loss(&obs, &actions).unwrap();
    assert!(terms.total.double_value(&[]).is_finite(), "{label}: finite loss");
    assert_eq!(terms.unet_vq.is_some(), config.unet.vq.enabled, "{label}");
    assert_eq!(terms.language_vq.is_some(), config.language.vq.enabled, "{label}");
    terms.total.backward();
    let chunk = policy.sample(&play.observation(0, 2), SamplerKind::Ddim, 2, Some(0)).unwrap();
    assert_eq!(chunk.actions.size(), vec![2, config.horizon, config.action_dim], "{label}");
    assert_eq!(chunk.language_codes.is_some(), config.language.vq.enabled, "{label}");
    if let Some(codes) = &chunk.unet_codes {
        assert_eq!(codes[0].len() as i64, config.horizon / 4, "{label}: one U-Net code per bottleneck position");
    }
}

#[test]
fn ablations_and_fractions_build_train_and_sample() {
    let base = common::tiny_config();
    for fraction in [0.25, 0.5, 1.0] {
        let mut c = base.clone();
        c.unet.quantised_fraction = fraction;
        exercise(&c, &format!("fraction {fraction}"));
    }
    let mut c = base.clone();
    c.unet.vq.enabled = false;
    exercise(&c, "no U-Net VQ");
    let mut c = base.clone();
    c.language.vq.enabled = false;
    exercise(&c, "no language VQ");
    let mut c = base;
    c.cameras.clear();
    exercise(&c, "no cameras");
}

#[test]
fn presets_load_and_build() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    for name in ["cpu", "paper"] {
        let mut config = ModelConfig::from_yaml_file(&root.join(format!("config/model/{name}.yaml"))).unwrap();
        // One denoising pass of the full network at batch 1 (a shorter horizon keeps the test quick).
        config.diffusion.inference_steps = 1;
        let play = SyntheticPlay::new(&config, &["a"], &[1], 0, Device::Cpu);
        let mut policy = PlayFusionPolicy::new(&config, Device::Cpu);
        let chunk = policy.sample(&play.observation(0, 1), SamplerKind::Ddim, 1, Some(0)).unwrap();
        assert_eq!(chunk.actions.size(), vec![1, config.horizon, 8], "{name}");
        eprintln!("{name}: {} parameters", policy.parameter_count());
    }
}

#[test]
fn wrong_observation_shapes_are_errors_not_panics() {
    let config = common::tiny_config();
    let play = SyntheticPlay::new(&config, &["a"], &[1], 0, Device::Cpu);
    let mut policy = PlayFusionPolicy::new(&config, Device::Cpu);
    let mut obs = play.observation(0, 2);
    obs.instruction = tch::Tensor::zeros([2, 100], (Kind::Float, Device::Cpu));
    let e = policy.sample(&obs, SamplerKind::Ddim, 2, None).err().expect("refused");
    assert!(e.to_string().contains("instruction embedding") && e.to_string().contains("384"), "{e}");
    let mut obs = play.observation(0, 2);
    obs.images[0] = tch::Tensor::zeros([2, 1, 3, 8, 8], (Kind::Float, Device::Cpu));
    let e = policy.sample(&obs, SamplerKind::Ddim, 2, None).err().expect("refused");
    assert!(e.to_string().contains("camera 'front'"), "{e}");
    let (obs, actions) = play.batch(2);
    let e = policy.loss(&obs, &actions.narrow(1, 0, 8)).err().expect("refused");
    assert!(e.to_string().contains("actions"), "{e}");
}
