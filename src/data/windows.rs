//! Training windows (paper section 3.1): at an annotated step t, the T_o observation frames ending at t
//! (repeating the first frame before an episode's start), the next H actions (repeating the last action
//! past its end), and the instruction of a segment covering t. Unannotated play yields no windows.

use super::cache::Episode;

#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    pub episode: usize,
    pub step: usize,
    pub instruction: String,
}

/// Every (step, instruction) pair of an episode; overlapping segments give one window each.
pub fn enumerate(episode_id: usize, ep: &Episode) -> Vec<Window> {
    let mut out = Vec::new();
    for s in &ep.index.segments {
        for step in s.start..=s.end.min(ep.index.steps.saturating_sub(1)) {
            out.push(Window { episode: episode_id, step, instruction: s.instruction.clone() });
        }
    }
    out
}

/// Observation step indices for T_o frames ending at `step`.
pub fn observation_steps(step: usize, obs_horizon: usize) -> Vec<usize> {
    (0..obs_horizon).map(|i| (step + i + 1).saturating_sub(obs_horizon)).collect()
}

/// Action step indices for a chunk of H starting at `step`, clamped to the episode.
pub fn action_steps(step: usize, horizon: usize, steps: usize) -> Vec<usize> {
    (0..horizon).map(|i| (step + i).min(steps - 1)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pads_at_both_ends() {
        assert_eq!(observation_steps(0, 2), vec![0, 0]);
        assert_eq!(observation_steps(5, 3), vec![3, 4, 5]);
        assert_eq!(action_steps(8, 4, 10), vec![8, 9, 9, 9]);
    }
}
