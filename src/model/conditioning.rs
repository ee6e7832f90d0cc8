//! The condition g = [quantised phi_l(z_l), phi_v(images over T_o), joint state over T_o] (paper
//! section 3.1), shared by PlayFusion and the GCBC baseline so both see exactly the same inputs.

use super::frame_cache::FrameCache;
use super::language_goal::LanguageGoal;
use super::normalizer::LimitsNormalizer;
use super::vision::VisionEncoder;
use super::vq::Quantised;
use crate::model::config::ModelConfig;
use tch::{nn, Tensor};

/// What the policy observes at one decision time (a batch of B).
pub struct Observation {
    /// One tensor per configured camera, [B, T_o, 3, H, W], floats in [0, 1].
    pub images: Vec<Tensor>,
    /// Joint positions and gripper width [B, T_o, state_dim], robot units.
    pub state: Tensor,
    /// Sentence embedding z_l of the instruction [B, embedding_dim].
    pub instruction: Tensor,
}

impl Observation {
    pub fn batch_size(&self) -> i64 {
        self.state.size()[0]
    }

    pub fn shallow_clone(&self) -> Self {
        Self {
            images: self.images.iter().map(|t| t.shallow_clone()).collect(),
            state: self.state.shallow_clone(),
            instruction: self.instruction.shallow_clone(),
        }
    }
}

pub struct Conditioning {
    pub language: LanguageGoal,
    vision: Vec<VisionEncoder>,
    /// One per camera when serving (`cache_frames`): frames already encoded are not encoded again.
    pub frame_caches: Option<Vec<FrameCache>>,
    pub state_normalizer: LimitsNormalizer,
    /// Outside training, encode images with the prepacked convolutions (vision.rs
    /// `forward_prepacked`, without autograd: every such caller runs under `no_grad`). False runs
    /// libtorch's, the reference the golden test holds them to.
    pub prepacked_vision: bool,
    dim: i64,
}

/// g and the language quantisation that went into it.
pub struct Condition {
    pub g: Tensor,
    pub language: Option<Quantised>,
}

impl Conditioning {
    pub fn new(p: nn::Path, config: &ModelConfig) -> Self {
        let vision = config.cameras.iter().map(|cam| VisionEncoder::new(&p / "vision" / cam.name.as_str(), &config.vision)).collect();
        let dim = config.language.goal_dim
            + config.cameras.len() as i64 * config.obs_horizon * config.vision.feature_dim
            + config.obs_horizon * config.state_dim;
        Self {
            language: LanguageGoal::new(&p / "language", &config.language),
            vision,
            frame_caches: None,
            state_normalizer: LimitsNormalizer::identity(config.state_dim as usize),
            prepacked_vision: true,
            dim,
        }
    }

    /// Size of g.
    pub fn dim(&self) -> i64 {
        self.dim
    }

    /// Serving: keep the visual features of the last `frames` frames of each camera (frame_cache.rs).
    pub fn cache_frames(&mut self, frames: usize) {
        self.frame_caches = Some(self.vision.iter().map(|_| FrameCache::new(frames)).collect());
    }

    pub fn forward(&mut self, obs: &Observation, train: bool) -> Condition {
        let goal = self.language.forward(&obs.instruction, train);
        let mut parts = vec![goal.goal];
        parts.extend(self.scene(obs, train));
        Condition { g: Tensor::cat(&parts, 1), language: goal.quantised }
    }

    /// g [K, dim] of one scene (`obs`, a batch of 1) under K instructions `z_l` [K, embedding_dim]:
    /// the images and the state are encoded once (serving: the completion detector watching every
    /// learned task at once, unasked_tasks.rs).
    pub fn forward_instructions(&mut self, obs: &Observation, z_l: &Tensor) -> Tensor {
        let k = z_l.size()[0];
        let goal = self.language.forward(z_l, false).goal;
        let mut parts = vec![goal];
        parts.extend(self.scene(obs, false).iter().map(|t| t.expand([k, -1], false)));
        Tensor::cat(&parts, 1)
    }

    /// The parts of g after the goal: the visual features of each camera, then the normalised state.
    fn scene(&mut self, obs: &Observation, train: bool) -> Vec<Tensor> {
        let b = obs.batch_size();
        let mut parts = Vec::with_capacity(self.vision.len() + 1);
        let prepacked = self.prepacked_vision;
        for (i, (encoder, images)) in self.vision.iter().zip(&obs.images).enumerate() {
            let flat = images.flatten(0, 1);
            let encode = |x: &Tensor| match (train, prepacked) {
                (true, _) => encoder.forward_training(x),
                (false, true) => encoder.forward_prepacked(x),
                (false, false) => encoder.forward(x),
            };
            let features = match self.frame_caches.as_mut().filter(|_| !train) {
                Some(caches) => caches[i].features(&flat, encoder.weights_version(), encode),
                None => encode(&flat),
            };
            parts.push(features.view([b, -1]));
        }
        parts.push(self.state_normalizer.normalize(&obs.state).view([b, -1]));
        parts
    }
}
