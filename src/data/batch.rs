//! Training batches from windows (paper section 3.1): T_o image frames and joint states ending at t, the
//! next H actions, and the instruction's embedding, as flat buffers ready to become tensors. A batch is a
//! pure function of its windows and an RNG (the augmentation's shifts), so a resumed run sees the same
//! data as an uninterrupted one.

use super::play_set::PlaySet;
use super::windows::{self, Window};
use crate::model::conditioning::Observation;
use crate::model::config::ModelConfig;
use rand::Rng;
use std::collections::BTreeMap;
use tch::{Device, Tensor};

/// One batch as flat row-major buffers.
pub struct RawBatch {
    pub size: usize,
    /// Per camera: [B, T_o, 3, H, W], floats in [0, 1].
    pub images: Vec<Vec<f32>>,
    /// [B, T_o, state_dim]
    pub state: Vec<f32>,
    /// [B, embedding_dim]
    pub instruction: Vec<f32>,
    /// [B, H, action_dim]
    pub actions: Vec<f32>,
}

/// Assembles batches for one model from one play set.
pub struct BatchBuilder<'a> {
    pub set: &'a PlaySet,
    pub model: &'a ModelConfig,
    /// Instruction -> sentence embedding z_l.
    pub embeddings: &'a BTreeMap<String, Vec<f32>>,
}

impl BatchBuilder<'_> {
    /// The batch of `windows`; images shifted by up to `shift_px` pixels when > 0.
    pub fn build(&self, windows: &[&Window], shift_px: u32, rng: &mut impl Rng) -> RawBatch {
        let m = self.model;
        let (to, h) = (m.obs_horizon as usize, m.horizon as usize);
        let mut images: Vec<Vec<f32>> =
            m.cameras.iter().map(|c| Vec::with_capacity(windows.len() * to * 3 * (c.height * c.width) as usize)).collect();
        let (mut state, mut instruction, mut actions) = (Vec::new(), Vec::new(), Vec::new());
        for w in windows {
            let ep = &self.set.episodes[w.episode];
            let obs_steps = windows::observation_steps(w.step, to);
            for (cam, out) in m.cameras.iter().zip(images.iter_mut()) {
                let p = shift_px as i64;
                let (dy, dx) = if p > 0 { (rng.random_range(-p..=p), rng.random_range(-p..=p)) } else { (0, 0) };
                let (ch, cw) = (cam.height as usize, cam.width as usize);
                for &k in &obs_steps {
                    push_chw_shifted(out, ep.image(&cam.name, k, ch * cw * 3), ch, cw, dy, dx);
                }
            }
            for &k in &obs_steps {
                state.extend(ep.state(k));
            }
            for k in windows::action_steps(w.step, h, ep.index.steps) {
                actions.extend(ep.action(k));
            }
            instruction.extend_from_slice(&self.embeddings[&w.instruction]);
        }
        RawBatch { size: windows.len(), images, state, instruction, actions }
    }
}

/// Appends an [H, W, 3] u8 frame as [3, H, W] floats in [0, 1], shifted by (dy, dx) with edge padding.
fn push_chw_shifted(out: &mut Vec<f32>, hwc: &[u8], h: usize, w: usize, dy: i64, dx: i64) {
    for c in 0..3 {
        for y in 0..h {
            let sy = (y as i64 + dy).clamp(0, h as i64 - 1) as usize;
            for x in 0..w {
                let sx = (x as i64 + dx).clamp(0, w as i64 - 1) as usize;
                out.push(hwc[(sy * w + sx) * 3 + c] as f32 / 255.0);
            }
        }
    }
}

impl RawBatch {
    /// The observation and the [B, H, action_dim] action chunk as tensors on `device`.
    pub fn to_tensors(&self, model: &ModelConfig, device: Device) -> (Observation, Tensor) {
        let b = self.size as i64;
        let images = model
            .cameras
            .iter()
            .zip(&self.images)
            .map(|(c, v)| Tensor::from_slice(v).view([b, model.obs_horizon, 3, c.height, c.width]).to_device(device))
            .collect();
        let obs = Observation {
            images,
            state: Tensor::from_slice(&self.state).view([b, model.obs_horizon, model.state_dim]).to_device(device),
            instruction: Tensor::from_slice(&self.instruction).view([b, model.language.embedding_dim]).to_device(device),
        };
        (obs, Tensor::from_slice(&self.actions).view([b, model.horizon, model.action_dim]).to_device(device))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shift_moves_the_frame_and_pads_with_the_edge() {
        // 1x3 frame, red channel 10, 20, 30.
        let hwc = [10, 0, 0, 20, 0, 0, 30, 0, 0];
        let mut out = Vec::new();
        push_chw_shifted(&mut out, &hwc, 1, 3, 0, 1);
        let red: Vec<u8> = out[..3].iter().map(|v| (v * 255.0).round() as u8).collect();
        assert_eq!(red, vec![20, 30, 30]);
        out.clear();
        push_chw_shifted(&mut out, &hwc, 1, 3, 0, -2);
        let red: Vec<u8> = out[..3].iter().map(|v| (v * 255.0).round() as u8).collect();
        assert_eq!(red, vec![10, 10, 10]);
    }
}
