//! A generated stand-in for language-annotated play, for the demo, the tests and the benchmarks until
//! recorded play is imported: each instruction maps to its own smooth joint-space chunk around the
//! Franka home pose, optionally with several distinct ways ("modes") to do it, as human play has.
//! Instruction embeddings default to fixed pseudo-random unit vectors (one per instruction; the demo
//! swaps in real all-MiniLM-L6-v2 embeddings with `with_embeddings`); images carry no information about the instruction, so the policy can
//! only tell tasks apart through language.

use crate::model::conditioning::Observation;
use crate::model::config::ModelConfig;
use tch::{Device, Kind, Tensor};

/// Franka home pose (rad) plus an open gripper (m): the centre of every generated chunk.
pub const HOME: [f64; 8] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785, 0.04];

/// One instruction and the chunks that fulfil it.
pub struct Task {
    pub instruction: String,
    /// One [H, action_dim] chunk per mode (way of doing the task).
    pub modes: Vec<Tensor>,
    /// Stand-in sentence embedding \[embedding_dim\], unit norm.
    pub embedding: Tensor,
}

pub struct SyntheticPlay {
    pub tasks: Vec<Task>,
    horizon: i64,
    action_dim: i64,
    obs_horizon: i64,
    state_dim: i64,
    cameras: Vec<(i64, i64)>,
    device: Device,
}

/// A smooth chunk: per joint a sine with its own amplitude and phase, plus a per-joint offset.
fn trajectory(horizon: i64, action_dim: i64, amplitude: f64) -> Tensor {
    let g = Tensor::randn([3, action_dim], (Kind::Double, Device::Cpu));
    let t = Tensor::linspace(0.0, 1.0, horizon, (Kind::Double, Device::Cpu)).unsqueeze(1);
    let phase = g.get(0).unsqueeze(0) * std::f64::consts::PI;
    let amp = g.get(1).abs().unsqueeze(0) * amplitude + amplitude * 0.5;
    let offset = g.get(2).unsqueeze(0) * amplitude * 0.5;
    let home = Tensor::from_slice(&HOME[..action_dim.min(8) as usize]).to_kind(Kind::Double);
    let home = if action_dim > 8 { Tensor::cat(&[home, Tensor::zeros([action_dim - 8], (Kind::Double, Device::Cpu))], 0) } else { home };
    let x = (t * std::f64::consts::TAU + phase).sin() * amp + offset + home.unsqueeze(0);
    // The gripper (last dimension) moves a tenth as much and stays within Franka's 0..0.08 m.
    let last = action_dim - 1;
    let grip = ((x.select(1, last) - HOME[7]) * 0.1 + HOME[7]).clamp(0.0, 0.08);
    x.select(1, last).copy_(&grip);
    x.to_kind(Kind::Float)
}

impl SyntheticPlay {
    /// Replaces the stand-in embeddings with real ones (e.g. all-MiniLM-L6-v2), one row per task.
    pub fn with_embeddings(mut self, embeddings: &[Vec<f32>]) -> Self {
        for (task, e) in self.tasks.iter_mut().zip(embeddings) {
            task.embedding = Tensor::from_slice(e);
        }
        self
    }

    /// `modes[i]` is the number of distinct ways to do instruction i.
    pub fn new(config: &ModelConfig, instructions: &[&str], modes: &[usize], seed: i64, device: Device) -> Self {
        tch::manual_seed(seed);
        let tasks = instructions
            .iter()
            .zip(modes)
            .map(|(text, &m)| {
                let modes = (0..m).map(|_| trajectory(config.horizon, config.action_dim, 0.3)).collect();
                let e = Tensor::randn([config.language.embedding_dim], (Kind::Float, Device::Cpu));
                let embedding = &e / e.norm();
                Task { instruction: text.to_string(), modes, embedding }
            })
            .collect();
        Self {
            tasks,
            horizon: config.horizon,
            action_dim: config.action_dim,
            obs_horizon: config.obs_horizon,
            state_dim: config.state_dim,
            cameras: config.cameras.iter().map(|c| (c.height, c.width)).collect(),
            device,
        }
    }

    /// Observation for task `task` repeated `b` times (state = the chunk's first action, grey images).
    pub fn observation(&self, task: usize, b: i64) -> Observation {
        let tasks = vec![task as i64; b as usize];
        self.observation_for(&tasks)
    }

    fn observation_for(&self, tasks: &[i64]) -> Observation {
        let b = tasks.len() as i64;
        let instruction = Tensor::stack(&tasks.iter().map(|&t| self.tasks[t as usize].embedding.shallow_clone()).collect::<Vec<_>>(), 0);
        let start = Tensor::from_slice(&HOME[..self.state_dim.min(8) as usize]).to_kind(Kind::Float);
        let start = if self.state_dim > 8 {
            Tensor::cat(&[start, Tensor::zeros([self.state_dim - 8], (Kind::Float, Device::Cpu))], 0)
        } else {
            start
        };
        let state = start.view([1, 1, -1]).expand([b, self.obs_horizon, self.state_dim], false)
            + Tensor::randn([b, self.obs_horizon, self.state_dim], (Kind::Float, Device::Cpu)) * 0.01;
        let images = self
            .cameras
            .iter()
            .map(|&(h, w)| (Tensor::rand([b, self.obs_horizon, 3, h, w], (Kind::Float, Device::Cpu)) * 0.1 + 0.45).to_device(self.device))
            .collect();
        Observation { images, state: state.to_device(self.device), instruction: instruction.to_device(self.device) }
    }

    /// A random training batch: uniformly chosen task, uniformly chosen mode, small action noise.
    pub fn batch(&self, b: i64) -> (Observation, Tensor) {
        let n = self.tasks.len() as i64;
        let tasks = Vec::<i64>::try_from(&Tensor::randint(n, [b], (Kind::Int64, Device::Cpu))).expect("task ids");
        let chunks: Vec<Tensor> = tasks
            .iter()
            .map(|&t| {
                let modes = &self.tasks[t as usize].modes;
                let m = Tensor::randint(modes.len() as i64, [1], (Kind::Int64, Device::Cpu)).int64_value(&[0]);
                &modes[m as usize] + Tensor::randn([self.horizon, self.action_dim], (Kind::Float, Device::Cpu)) * 0.005
            })
            .collect();
        (self.observation_for(&tasks), Tensor::stack(&chunks, 0).to_device(self.device))
    }

    /// All chunks of all tasks [sum of modes, H, action_dim] (for fitting normalisers).
    pub fn all_actions(&self) -> Tensor {
        Tensor::stack(&self.tasks.iter().flat_map(|t| t.modes.iter().map(|m| m.shallow_clone())).collect::<Vec<_>>(), 0)
    }

    /// States as they appear in observations (for fitting normalisers).
    pub fn all_states(&self) -> Tensor {
        self.observation_for(&vec![0; 64]).state.to_device(Device::Cpu)
    }
}

/// Root-mean-square distance between two chunks [H, A] (over joints and time), in robot units.
pub fn chunk_rms(a: &Tensor, b: &Tensor) -> f64 {
    (a.to_device(Device::Cpu) - b.to_device(Device::Cpu)).pow_tensor_scalar(2).mean(Kind::Float).sqrt().double_value(&[])
}
