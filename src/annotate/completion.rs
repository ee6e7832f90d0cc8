//! Proposed segment ends from a completion detector (model/completion.rs): the recording is replayed
//! on the detector's policy period, and for each watched instruction the point where its task became
//! done is proposed as "looks done", with that instruction. Offline, the whole recording is known, so
//! the rule looks both ways (the node's CompletionWatch can only look back): p(done) under the
//! threshold for most of `hold` decisions before, and at or above it for most of `hold` from then on.
//! A blip does not count, so 70 watched instructions do not propose 70 blips. Watched: the single-step instructions of a checkpoint's training set. The detector
//! sees what the node would: each camera's newest frame at or before the step, resized to the model's
//! size, and the arm joints (the model's names) with the gripper width, over T_o steps.

use super::proposals::Proposal;
use super::recording::Recording;
use crate::data::windows::observation_steps;
use crate::model::completion::CompletionDetector;
use crate::model::conditioning::Observation;
use crate::model::sentence_encoder::SentenceEncoder;
use tch::{Kind, Tensor};

/// Decisions scored in one forward pass.
const BATCH: usize = 256;
/// Firings of different instructions closer than this are one proposal (the likeliest kept), s.
const MERGE_S: f64 = 1.0;
/// Of the `hold` decisions each side, the share that must agree (one blip in ten is forgiven).
const AGREE: f64 = 0.9;

/// How a task's p(done) must change for it to count as becoming done.
#[derive(Debug, Clone, Copy)]
pub struct DoneRule {
    pub threshold: f64,
    /// Time before (not done) and after (done) that must agree, s.
    pub hold_s: f64,
    /// Watched instructions that must become done within MERGE_S of each other: a task completed is
    /// seen by most of its phrasings, a detector's slip by one or two.
    pub agree: usize,
}

/// The decisions where a p(done) series becomes done under `threshold`, `hold` decisions each side.
pub fn becomes_done(p: &[f64], threshold: f64, hold: usize) -> Vec<usize> {
    let hold = hold.max(1);
    let need = (AGREE * hold as f64).ceil() as usize;
    let done: Vec<bool> = p.iter().map(|&x| x >= threshold).collect(); // NaN: not done
    let mut out = Vec::new();
    let mut k = hold;
    while k + hold <= done.len() {
        let before = done[k - hold..k].iter().filter(|&&d| !d).count();
        let after = done[k..k + hold].iter().filter(|&&d| d).count();
        if done[k] && before >= need && after >= need {
            out.push(k);
            k += hold;
        } else {
            k += 1;
        }
    }
    out
}

pub struct CompletionProposer {
    detector: CompletionDetector,
    rule: DoneRule,
    /// Instruction and its sentence embedding.
    watched: Vec<(String, Vec<f32>)>,
}

/// The recording on the detector's grid: per step, each camera's frame as [3, H, W] floats, and the state.
struct Replay {
    times_s: Vec<f64>,
    frames: Vec<Vec<Vec<f32>>>,
    states: Vec<Vec<f32>>,
}

impl CompletionProposer {
    /// Watches every single-step instruction of `training` (compound ones name tasks already watched).
    pub fn new(detector: CompletionDetector, rule: DoneRule, training: &[String], encoder: &SentenceEncoder) -> Result<Self, String> {
        let mut texts: Vec<String> =
            training.iter().filter(|t| crate::model::instruction_steps::steps(t).len() == 1).map(|t| t.trim().to_string()).collect();
        texts.sort();
        texts.dedup();
        if texts.is_empty() {
            return Err("the checkpoint names no single-step training instruction to watch for completion".into());
        }
        let refs: Vec<&str> = texts.iter().map(String::as_str).collect();
        let e = encoder.embed_batch(&refs).map_err(|e| e.to_string())?;
        let e: Vec<Vec<f32>> = Vec::<Vec<f32>>::try_from(&e.to_kind(Kind::Float)).map_err(|e| e.to_string())?;
        Ok(Self { detector, rule, watched: texts.into_iter().zip(e).collect() })
    }

    pub fn watched(&self) -> usize {
        self.watched.len()
    }

    /// Every point where a watched task becomes done, one per place, time order.
    pub fn propose(&mut self, rec: &Recording) -> Result<Vec<Proposal>, String> {
        let replay = self.replay(rec)?;
        let mut fired: Vec<(f64, f64, usize)> = Vec::new(); // (t, p, instruction)
        let hold = (self.rule.hold_s / self.detector.config.dt_s).round() as usize;
        // Every watched instruction sees the same frames: encode each once (frame_cache.rs).
        self.detector.conditioning.cache_frames(replay.times_s.len() + 1);
        for i in 0..self.watched.len() {
            let p = self.probabilities(&replay, i);
            for k in becomes_done(&p, self.rule.threshold, hold) {
                fired.push((replay.times_s[k], p[k], i));
            }
        }
        self.detector.conditioning.frame_caches = None;
        fired.sort_by(|a, b| a.0.total_cmp(&b.0));
        // Clusters of firings: (first time, best p, its instruction, instructions that fired).
        let mut clusters: Vec<(f64, f64, usize, usize)> = Vec::new();
        for (t, p, i) in fired {
            match clusters.last_mut() {
                Some(c) if t - c.0 < MERGE_S => {
                    c.3 += 1;
                    if p > c.1 {
                        (c.1, c.2) = (p, i);
                    }
                }
                _ => clusters.push((t, p, i, 1)),
            }
        }
        for c in &clusters {
            tracing::debug!(target: "annotate", "{}: {:.2} s, {} instructions fired, best {:?}", rec.name, c.0, c.3, self.watched[c.2].0);
        }
        Ok(clusters
            .into_iter()
            .filter(|c| c.3 >= self.rule.agree)
            .map(|(t_s, _, i, _)| Proposal { t_s, kind: "looks done", instruction: Some(self.watched[i].0.clone()) })
            .collect())
    }

    /// p(done) of watched instruction `i` at every step of the replay.
    fn probabilities(&mut self, r: &Replay, i: usize) -> Vec<f64> {
        let c = self.detector.config.clone();
        let (to, n) = (c.obs_horizon as usize, r.times_s.len());
        let mut out = Vec::with_capacity(n);
        for start in (0..n).step_by(BATCH) {
            let ks: Vec<usize> = (start..(start + BATCH).min(n)).collect();
            let b = ks.len() as i64;
            let images = c
                .cameras
                .iter()
                .enumerate()
                .map(|(cam, cc)| {
                    let v: Vec<f32> =
                        ks.iter().flat_map(|&k| observation_steps(k, to)).flat_map(|s| r.frames[s][cam].iter().copied()).collect();
                    Tensor::from_slice(&v).view([b, c.obs_horizon, 3, cc.height, cc.width])
                })
                .collect();
            let state: Vec<f32> = ks.iter().flat_map(|&k| observation_steps(k, to)).flat_map(|s| r.states[s].iter().copied()).collect();
            let instruction: Vec<f32> = ks.iter().flat_map(|_| self.watched[i].1.iter().copied()).collect();
            let obs = Observation {
                images,
                state: Tensor::from_slice(&state).view([b, c.obs_horizon, c.state_dim]),
                instruction: Tensor::from_slice(&instruction).view([b, -1]),
            };
            out.extend(self.detector.probability(&obs));
        }
        out
    }

    /// The recording on the policy period: frames resized to the model's, joints in the model's order.
    fn replay(&self, rec: &Recording) -> Result<Replay, String> {
        let c = &self.detector.config;
        let s = &rec.signals;
        if s.times_s.is_empty() {
            return Err(format!("{}: no joint states, so nothing for the completion detector to see", rec.name));
        }
        let cameras: Vec<usize> = c
            .cameras
            .iter()
            .map(|cc| match rec.cameras.iter().position(|t| t.topic.split('/').any(|part| part == cc.name)) {
                Some(k) => Ok(k),
                None if c.cameras.len() == 1 && rec.cameras.len() == 1 => Ok(0),
                None => Err(format!(
                    "{}: no camera topic for the model's camera '{}' (topics: {:?}); name the topic after the camera",
                    rec.name,
                    cc.name,
                    rec.cameras.iter().map(|t| t.topic.as_str()).collect::<Vec<_>>()
                )),
            })
            .collect::<Result<_, _>>()?;
        let joints: Vec<usize> = c
            .joint_names
            .iter()
            .map(|j| {
                s.joint_names
                    .iter()
                    .position(|n| n == j)
                    .ok_or_else(|| format!("{}: the joint states have no '{j}' (they have {:?})", rec.name, s.joint_names))
            })
            .collect::<Result<_, _>>()?;
        if joints.len() + 1 != c.state_dim as usize {
            return Err(format!(
                "the detector's state has {} values, not its {} arm joints and the gripper width",
                c.state_dim,
                joints.len()
            ));
        }
        let dt = c.dt_s;
        let steps = (rec.duration_s / dt).floor() as usize + 1;
        let mut r = Replay { times_s: Vec::with_capacity(steps), frames: Vec::with_capacity(steps), states: Vec::with_capacity(steps) };
        for k in 0..steps {
            let t = k as f64 * dt;
            let j = s.times_s.partition_point(|&x| x <= t + 1e-6).saturating_sub(1);
            let mut state: Vec<f32> = joints.iter().map(|&q| s.positions[q][j] as f32).collect();
            state.push(s.gripper_width[j] as f32);
            let mut frames = Vec::with_capacity(cameras.len());
            for (&cam, cc) in cameras.iter().zip(&c.cameras) {
                let (rgb, w, h) = rec.frame_at(cam, t)?;
                frames.push(chw(rgb, w, h, cc.width as u32, cc.height as u32)?);
            }
            r.times_s.push(t);
            r.frames.push(frames);
            r.states.push(state);
        }
        Ok(r)
    }
}

/// An RGB frame as [3, H, W] floats in [0, 1] at the model's size (resized with a triangle filter,
/// as `dataset import` does for compressed images).
fn chw(rgb: Vec<u8>, w: u32, h: u32, to_w: u32, to_h: u32) -> Result<Vec<f32>, String> {
    let img = image::RgbImage::from_raw(w, h, rgb).ok_or_else(|| format!("a {w}x{h} frame has the wrong number of bytes"))?;
    let img = if (w, h) == (to_w, to_h) { img } else { image::imageops::resize(&img, to_w, to_h, image::imageops::FilterType::Triangle) };
    let (w, h) = (to_w as usize, to_h as usize);
    let raw = img.into_raw();
    Ok((0..3).flat_map(|c| (0..h * w).map(move |p| (c, p))).map(|(c, p)| raw[p * 3 + c] as f32 / 255.0).collect())
}

#[cfg(test)]
mod tests {
    use super::becomes_done;

    #[test]
    fn a_task_becomes_done_where_p_steps_up_and_stays_not_at_a_blip() {
        let mut p = vec![0.1; 40];
        p[8] = 0.95; // a blip
        p[9] = 0.95;
        for x in &mut p[20..] {
            *x = 0.97;
        }
        p[25] = 0.2; // one low reading inside the done span is forgiven
        assert_eq!(becomes_done(&p, 0.9, 10), vec![20]);
        assert!(becomes_done(&[0.95; 40], 0.9, 10).is_empty(), "done from the start: never seen not done");
        assert!(becomes_done(&[f64::NAN; 40], 0.9, 10).is_empty());
    }
}
