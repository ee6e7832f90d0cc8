//! The committed prefix a new chunk must continue (real-time chunking; model/inpainting.rs samples
//! with it). Planning from an observation at t_obs takes time, and the arm keeps executing the current
//! chunk meanwhile: the new chunk's first d steps, those before it can take over, are frozen to the
//! executing chunk (weight 1); the next `overlap` steps are guided toward it with weights falling
//! linearly to 0; the rest is free. Plain data: the inference thread turns it into tensors.

use super::trajectory::TimedChunk;

#[derive(Debug, Clone, PartialEq)]
pub struct Prefix {
    /// H rows (arm joints then gripper): the executing chunk's reference at t_obs + k dt.
    pub actions: Vec<Vec<f64>>,
    /// H weights in [0, 1].
    pub weights: Vec<f64>,
    /// d: steps frozen (weight 1).
    pub frozen_steps: usize,
    /// Steps of decaying weight after the frozen ones.
    pub overlap_steps: usize,
}

/// 1 for the first `frozen` of `horizon` steps, then 1 - i/(overlap + 1) for the i-th overlap step
/// (i from 1), then 0.
pub fn weights(horizon: usize, frozen: usize, overlap: usize) -> Vec<f64> {
    (0..horizon)
        .map(|k| match k.checked_sub(frozen) {
            None => 1.0,
            Some(i) if i < overlap => 1.0 - (i + 1) as f64 / (overlap + 1) as f64,
            Some(_) => 0.0,
        })
        .collect()
}

impl Prefix {
    /// The prefix for a chunk of `horizon` steps of `dt_s` planned from `t_obs_s`, continuing
    /// `executing`: frozen up to `frozen_until_s` (when the new chunk is expected to take over), then an
    /// overlap of `overlap_s`. Steps past the executing chunk's end get weight 0 (nothing to continue).
    pub fn continuing(executing: &TimedChunk, t_obs_s: f64, horizon: usize, dt_s: f64, frozen_until_s: f64, overlap_s: f64) -> Self {
        let frozen = (((frozen_until_s - t_obs_s) / dt_s).ceil().max(0.0) as usize).min(horizon);
        let overlap = ((overlap_s / dt_s).round().max(0.0) as usize).min(horizon - frozen);
        let width = executing.actions[0].len();
        let mut w = weights(horizon, frozen, overlap);
        let actions = (0..horizon)
            .map(|k| {
                let t = t_obs_s + k as f64 * dt_s;
                if t > executing.end_s() + 1e-9 {
                    w[k] = 0.0;
                }
                (0..width).map(|col| executing.sample(t, col).0).collect()
            })
            .collect();
        let frozen_steps = w.iter().take_while(|&&x| x == 1.0).count();
        Self { actions, weights: w, frozen_steps, overlap_steps: overlap }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_are_frozen_then_fall_linearly_then_free() {
        assert_eq!(weights(6, 2, 3), vec![1.0, 1.0, 0.75, 0.5, 0.25, 0.0]);
        assert_eq!(weights(3, 0, 0), vec![0.0, 0.0, 0.0]);
        assert_eq!(weights(3, 5, 2), vec![1.0, 1.0, 1.0]);
    }

    #[test]
    fn the_prefix_samples_the_executing_chunk_on_the_new_grid() {
        let executing = TimedChunk { t_obs_s: 0.0, dt_s: 0.1, actions: (0..8).map(|k| vec![k as f64, 0.5]).collect() };
        // New chunk planned from t = 0.3, expected to take over at 0.45: steps 0 and 1 (0.3, 0.4) run
        // before it, so d = 2; the executing chunk ends at 0.7, so steps past 0.7 are free.
        let p = Prefix::continuing(&executing, 0.3, 8, 0.1, 0.45, 0.2);
        assert_eq!(p.frozen_steps, 2);
        assert_eq!(p.overlap_steps, 2);
        assert!((p.actions[0][0] - 3.0).abs() < 1e-9 && (p.actions[4][0] - 7.0).abs() < 1e-9);
        let want = [1.0, 1.0, 2.0 / 3.0, 1.0 / 3.0, 0.0, 0.0];
        assert!(p.weights[..6].iter().zip(want).all(|(w, x)| (w - x).abs() < 1e-12), "{:?}", p.weights);
        assert!(p.weights[5..].iter().all(|&w| w == 0.0), "past the executing chunk's end nothing is known");
    }
}
