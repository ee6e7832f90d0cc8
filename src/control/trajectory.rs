//! A planned chunk on the clock: action k is meant for t_obs + k dt (the observation's time, so that
//! inference latency does not replay stale motion: whatever lies before "now" is simply never queried).
//! Between waypoints the reference is a Catmull-Rom cubic, so velocity is continuous at waypoints.

/// A chunk of H actions stamped from its observation time.
#[derive(Debug, Clone, PartialEq)]
pub struct TimedChunk {
    /// Observation time of the chunk, s (node clock: wall or /clock).
    pub t_obs_s: f64,
    pub dt_s: f64,
    /// H rows of arm joint targets followed by the gripper width.
    pub actions: Vec<Vec<f64>>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum ChunkError {
    #[error("chunk has no actions")]
    Empty,
    #[error("chunk action {row} has {got} values, expected {expected}")]
    Width { row: usize, got: usize, expected: usize },
    #[error("chunk action {row} value {col} is not finite")]
    NotFinite { row: usize, col: usize },
    #[error("chunk dt {0} s is not a positive number")]
    Period(f64),
    #[error("chunk planned from an observation at {t_obs_s:.3} s ended at {end_s:.3} s, before it arrived at {now_s:.3} s: dropped (inference slower than the horizon)")]
    Expired { t_obs_s: f64, end_s: f64, now_s: f64 },
}

impl TimedChunk {
    /// Checks shape and values; `width` is joints + 1 (gripper).
    pub fn validate(&self, width: usize) -> Result<(), ChunkError> {
        if !(self.dt_s > 0.0 && self.dt_s.is_finite()) {
            return Err(ChunkError::Period(self.dt_s));
        }
        if self.actions.is_empty() {
            return Err(ChunkError::Empty);
        }
        for (row, a) in self.actions.iter().enumerate() {
            if a.len() != width {
                return Err(ChunkError::Width { row, got: a.len(), expected: width });
            }
            if let Some(col) = a.iter().position(|x| !x.is_finite()) {
                return Err(ChunkError::NotFinite { row, col });
            }
        }
        Ok(())
    }

    /// Time of the last action.
    pub fn end_s(&self) -> f64 {
        self.t_obs_s + (self.actions.len() - 1) as f64 * self.dt_s
    }

    /// True if `t` lies within the chunk's planned span.
    pub fn covers(&self, t: f64) -> bool {
        t >= self.t_obs_s && t <= self.end_s()
    }

    /// Reference position and velocity of value `col` at time `t` (held flat outside the span).
    pub fn sample(&self, t: f64, col: usize) -> (f64, f64) {
        let n = self.actions.len();
        let u = (t - self.t_obs_s) / self.dt_s;
        if n == 1 || u <= 0.0 {
            return (self.actions[0][col], 0.0);
        }
        if u >= (n - 1) as f64 {
            return (self.actions[n - 1][col], 0.0);
        }
        let k = u.floor() as usize;
        let s = u - k as f64;
        let p = |i: isize| self.actions[i.clamp(0, n as isize - 1) as usize][col];
        let (p0, p1, p2, p3) = (p(k as isize - 1), p(k as isize), p(k as isize + 1), p(k as isize + 2));
        // Catmull-Rom tangents (per unit of u).
        let (m1, m2) = (0.5 * (p2 - p0), 0.5 * (p3 - p1));
        let (s2, s3) = (s * s, s * s * s);
        let pos = (2.0 * s3 - 3.0 * s2 + 1.0) * p1 + (s3 - 2.0 * s2 + s) * m1 + (-2.0 * s3 + 3.0 * s2) * p2 + (s3 - s2) * m2;
        let dpos = (6.0 * s2 - 6.0 * s) * p1 + (3.0 * s2 - 4.0 * s + 1.0) * m1 + (-6.0 * s2 + 6.0 * s) * p2 + (3.0 * s2 - 2.0 * s) * m2;
        (pos, dpos / self.dt_s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn passes_through_waypoints_and_holds_outside() {
        let c = TimedChunk { t_obs_s: 10.0, dt_s: 0.1, actions: vec![vec![0.0], vec![1.0], vec![1.0], vec![3.0]] };
        for (k, want) in [0.0, 1.0, 1.0, 3.0].iter().enumerate() {
            assert!((c.sample(10.0 + k as f64 * 0.1, 0).0 - want).abs() < 1e-9);
        }
        assert_eq!(c.sample(9.0, 0), (0.0, 0.0));
        assert_eq!(c.sample(11.0, 0), (3.0, 0.0));
        assert!(c.covers(10.25) && !c.covers(10.31));
    }

    #[test]
    fn bad_chunks_are_named() {
        let c = TimedChunk { t_obs_s: 0.0, dt_s: 0.1, actions: vec![vec![0.0, f64::NAN]] };
        assert_eq!(c.validate(2), Err(ChunkError::NotFinite { row: 0, col: 1 }));
        assert_eq!(c.validate(3), Err(ChunkError::Width { row: 0, got: 2, expected: 3 }));
    }
}
