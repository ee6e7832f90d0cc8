//! The observation buffer: the latest camera frames (already converted to the model's RGB size) and
//! joint states, each with its stamp, from which the node assembles T_o frames aligned by time with a
//! bounded camera-to-joint-state skew, or says why it cannot (the watchdog's input). Plain data only.

use std::collections::VecDeque;

/// One camera frame, RGB, row-major, at the model's size.
#[derive(Debug, Clone)]
pub struct Frame {
    pub stamp_s: f64,
    pub rgb: Vec<u8>,
}

/// One proprioceptive sample in policy order (arm joints, then gripper width).
#[derive(Debug, Clone)]
pub struct JointSample {
    pub stamp_s: f64,
    pub state: Vec<f64>,
}

/// T_o aligned frames: `images[camera][frame]`, `states[frame]`, oldest first.
#[derive(Debug, Clone)]
pub struct ObservationWindow {
    pub t_obs_s: f64,
    pub images: Vec<Vec<Vec<u8>>>,
    pub states: Vec<Vec<f64>>,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NotReady {
    #[error("no image yet from camera '{0}'")]
    NoImage(String),
    #[error("no joint state yet")]
    NoJointState,
    #[error("camera '{camera}' is {age_ms:.0} ms old (max {max_ms:.0} ms)")]
    StaleImage { camera: String, age_ms: f64, max_ms: f64 },
    #[error("joint state is {age_ms:.0} ms old (max {max_ms:.0} ms)")]
    StaleJointState { age_ms: f64, max_ms: f64 },
    #[error("camera '{camera}' and joint state are {skew_ms:.0} ms apart (max {max_ms:.0} ms)")]
    Skew { camera: String, skew_ms: f64, max_ms: f64 },
}

pub struct ObservationBuffer {
    cameras: Vec<String>,
    frames: Vec<VecDeque<Frame>>,
    joints: VecDeque<JointSample>,
    capacity: usize,
}

impl ObservationBuffer {
    /// Keeps `capacity` samples per stream (enough for T_o frames at the policy period).
    pub fn new(cameras: Vec<String>, capacity: usize) -> Self {
        let frames = cameras.iter().map(|_| VecDeque::new()).collect();
        Self { cameras, frames, joints: VecDeque::new(), capacity: capacity.max(2) }
    }

    pub fn push_frame(&mut self, camera: usize, frame: Frame) {
        let q = &mut self.frames[camera];
        if q.back().is_some_and(|f| frame.stamp_s < f.stamp_s) {
            q.clear(); // time went backwards (bag loop, sim reset): start over
        }
        q.push_back(frame);
        while q.len() > self.capacity {
            q.pop_front();
        }
    }

    pub fn push_joints(&mut self, sample: JointSample) {
        if self.joints.back().is_some_and(|j| sample.stamp_s < j.stamp_s) {
            self.joints.clear();
        }
        self.joints.push_back(sample);
        while self.joints.len() > self.capacity {
            self.joints.pop_front();
        }
    }

    /// Forgets every sample (the clock went back: a sim reset).
    pub fn clear(&mut self) {
        self.frames.iter_mut().for_each(VecDeque::clear);
        self.joints.clear();
    }

    /// The newest joint state, if any.
    pub fn latest_state(&self) -> Option<&JointSample> {
        self.joints.back()
    }

    /// The stamp t_obs a window assembled now would have (`window`): the oldest of the cameras' newest
    /// frames and the newest joint state. None while a stream has nothing yet.
    pub fn newest_stamp(&self) -> Option<f64> {
        let joint = self.joints.back()?.stamp_s;
        self.frames.iter().map(|q| q.back().map(|f| f.stamp_s)).try_fold(joint, |t, s| s.map(|s| t.min(s)))
    }

    /// Checks freshness at `now` without assembling a window.
    pub fn check(&self, now_s: f64, max_age_s: f64) -> Result<(), NotReady> {
        let j = self.joints.back().ok_or(NotReady::NoJointState)?;
        if now_s - j.stamp_s > max_age_s {
            return Err(NotReady::StaleJointState { age_ms: (now_s - j.stamp_s) * 1e3, max_ms: max_age_s * 1e3 });
        }
        for (name, q) in self.cameras.iter().zip(&self.frames) {
            let f = q.back().ok_or_else(|| NotReady::NoImage(name.clone()))?;
            if now_s - f.stamp_s > max_age_s {
                return Err(NotReady::StaleImage { camera: name.clone(), age_ms: (now_s - f.stamp_s) * 1e3, max_ms: max_age_s * 1e3 });
            }
        }
        Ok(())
    }

    /// T_o frames spaced `dt_s` apart, ending at the newest camera frame (or joint state without cameras).
    pub fn window(
        &self,
        obs_horizon: usize,
        dt_s: f64,
        now_s: f64,
        max_age_s: f64,
        max_skew_s: f64,
    ) -> Result<ObservationWindow, NotReady> {
        self.check(now_s, max_age_s)?;
        let t_obs = self
            .frames
            .iter()
            .filter_map(|q| q.back().map(|f| f.stamp_s))
            .fold(f64::INFINITY, f64::min)
            .min(self.joints.back().map_or(f64::INFINITY, |j| j.stamp_s));
        let nearest_joint =
            |t: f64| self.joints.iter().min_by(|a, b| (a.stamp_s - t).abs().total_cmp(&(b.stamp_s - t).abs())).expect("checked non-empty");
        let mut images = vec![Vec::with_capacity(obs_horizon); self.cameras.len()];
        let mut states = Vec::with_capacity(obs_horizon);
        for i in 0..obs_horizon {
            let t = t_obs - (obs_horizon - 1 - i) as f64 * dt_s;
            let joint = nearest_joint(t);
            for (c, q) in self.frames.iter().enumerate() {
                // The newest frame at or before t (the oldest one if the buffer starts after t).
                let f = q.iter().rev().find(|f| f.stamp_s <= t + 1e-9).unwrap_or_else(|| q.front().expect("checked non-empty"));
                let skew = (f.stamp_s - joint.stamp_s).abs();
                if i + 1 == obs_horizon && skew > max_skew_s {
                    return Err(NotReady::Skew { camera: self.cameras[c].clone(), skew_ms: skew * 1e3, max_ms: max_skew_s * 1e3 });
                }
                images[c].push(f.rgb.clone());
            }
            states.push(joint.state.clone());
        }
        Ok(ObservationWindow { t_obs_s: t_obs, images, states })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn buffer() -> ObservationBuffer {
        let mut b = ObservationBuffer::new(vec!["front".into()], 10);
        for k in 0..5 {
            let t = k as f64 * 0.1;
            b.push_frame(0, Frame { stamp_s: t, rgb: vec![k as u8] });
            b.push_joints(JointSample { stamp_s: t + 0.01, state: vec![k as f64] });
        }
        b
    }

    #[test]
    fn aligns_t_o_frames_by_stamp() {
        let w = buffer().window(2, 0.1, 0.45, 0.5, 0.05).unwrap();
        assert!((w.t_obs_s - 0.4).abs() < 1e-9);
        assert_eq!(w.images[0], vec![vec![3], vec![4]]);
        assert_eq!(w.states, vec![vec![3.0], vec![4.0]]);
    }

    #[test]
    fn stale_and_skewed_inputs_are_reported() {
        let b = buffer();
        assert!(matches!(b.window(2, 0.1, 2.0, 0.5, 0.05), Err(NotReady::StaleJointState { .. })));
        assert!(matches!(b.window(2, 0.1, 0.45, 0.5, 0.001), Err(NotReady::Skew { .. })));
        let empty = ObservationBuffer::new(vec!["front".into()], 4);
        assert_eq!(empty.check(0.0, 1.0), Err(NotReady::NoJointState));
    }
}
