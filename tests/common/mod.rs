//! Shared by the integration tests: a tiny model config that trains in seconds on 2 cores.
#![allow(dead_code)]

use playfusion::config::{CameraConfig, ModelConfig, VisionBackbone};

pub fn tiny_config() -> ModelConfig {
    let mut c = ModelConfig { obs_horizon: 1, horizon: 16, action_horizon: 8, ..Default::default() };
    c.cameras = vec![CameraConfig { name: "front".into(), height: 16, width: 16 }];
    c.vision.backbone = VisionBackbone::Small;
    c.vision.base_channels = 8;
    c.vision.feature_dim = 8;
    c.vision.group_norm_groups = 4;
    c.language.hidden_dim = 64;
    c.language.goal_dim = 16;
    c.language.vq.codebook_size = 32;
    c.unet.down_dims = vec![32, 64, 128];
    c.unet.timestep_embed_dim = 32;
    c.unet.vq.codebook_size = 64;
    c.validate("tiny test config").expect("tiny config is valid");
    c
}
