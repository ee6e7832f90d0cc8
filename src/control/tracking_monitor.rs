//! The tracking monitor: compares the commanded stream with the measured joint positions and reports
//! a fault when some joint stays further than `max_error_rad` from its command for longer than
//! `max_duration_ms` (a blocked arm, a spoofed joint state, a controller that is not running). The
//! command compared is the one sent `lag_ms` before the measurement, so a controller's normal
//! tracking delay is not an error. Plain data, no ROS.

use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackingConfig {
    /// false: no monitoring (open-loop replays, where the recording, not the arm, sends joint states).
    pub enabled: bool,
    /// Largest |commanded - measured| on any joint, rad.
    pub max_error_rad: f64,
    /// How long the error may stay above the bound before the node holds, ms.
    pub max_duration_ms: f64,
    /// Expected delay from a command to the measured pose that follows it, ms.
    pub lag_ms: f64,
}

impl Default for TrackingConfig {
    fn default() -> Self {
        Self { enabled: true, max_error_rad: 0.2, max_duration_ms: 300.0, lag_ms: 50.0 }
    }
}

/// Why the monitor stopped the arm.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("joint {joint} is {error_rad:.3} rad from its command (bound {max_rad} rad) for {for_ms:.0} ms (bound {max_ms} ms): the arm is not following (blocked, its controller is not running, or its joint states are wrong); the stream braked and stopped, the next instruction starts again from the measured pose")]
pub struct TrackingFault {
    pub joint: usize,
    pub error_rad: f64,
    pub max_rad: f64,
    pub for_ms: f64,
    pub max_ms: f64,
}

pub struct TrackingMonitor {
    config: TrackingConfig,
    /// Recent commands (time, positions), oldest first.
    sent: VecDeque<(f64, Vec<f64>)>,
    above_since: Option<f64>,
}

impl TrackingMonitor {
    pub fn new(config: TrackingConfig) -> Self {
        Self { config, sent: VecDeque::new(), above_since: None }
    }

    /// Forgets everything (a new stream starts).
    pub fn reset(&mut self) {
        self.sent.clear();
        self.above_since = None;
    }

    /// Records the command sent at `t_s`.
    pub fn commanded(&mut self, t_s: f64, joints: &[f64]) {
        self.sent.push_back((t_s, joints.to_vec()));
        let keep_s = (self.config.lag_ms + self.config.max_duration_ms) / 1e3 + 1.0;
        while self.sent.front().is_some_and(|(t, _)| *t < t_s - keep_s) {
            self.sent.pop_front();
        }
    }

    /// Checks a measurement stamped `t_s` against the command sent `lag_ms` before it.
    pub fn measured(&mut self, t_s: f64, joints: &[f64]) -> Result<(), TrackingFault> {
        if !self.config.enabled {
            return Ok(());
        }
        let t_cmd = t_s - self.config.lag_ms / 1e3;
        let Some((_, cmd)) = self.sent.iter().rev().find(|(t, _)| *t <= t_cmd).or(self.sent.front()) else {
            return Ok(());
        };
        let (joint, error_rad) =
            cmd.iter().zip(joints).map(|(c, m)| (c - m).abs()).enumerate().fold((0, 0.0), |b, (i, e)| if e > b.1 { (i, e) } else { b });
        if error_rad <= self.config.max_error_rad {
            self.above_since = None;
            return Ok(());
        }
        let since = *self.above_since.get_or_insert(t_s);
        let for_ms = (t_s - since) * 1e3;
        if for_ms > self.config.max_duration_ms {
            return Err(TrackingFault {
                joint,
                error_rad,
                max_rad: self.config.max_error_rad,
                for_ms,
                max_ms: self.config.max_duration_ms,
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lagging_arm_is_fine_and_a_blocked_one_is_caught() {
        let mut m = TrackingMonitor::new(TrackingConfig { enabled: true, max_error_rad: 0.1, max_duration_ms: 200.0, lag_ms: 50.0 });
        // Commands ramp at 1 rad/s; the arm follows 50 ms late: never an error.
        for k in 0..200 {
            let t = k as f64 * 0.01;
            m.commanded(t, &[t, 0.0]);
            assert_eq!(m.measured(t, &[(t - 0.05).max(0.0), 0.0]), Ok(()));
        }
        // The arm stops at 2.0 rad while the commands go on: a fault once 200 ms above 0.1 rad.
        let mut fault = None;
        for k in 200..400 {
            let t = k as f64 * 0.01;
            m.commanded(t, &[t, 0.0]);
            if let Err(f) = m.measured(t, &[2.0, 0.0]) {
                fault = Some((t, f));
                break;
            }
        }
        let (t, f) = fault.expect("a blocked arm is caught");
        assert_eq!(f.joint, 0);
        assert!((2.3..2.4).contains(&t), "caught at {t}: 0.15 s to exceed 0.1 rad, then 0.2 s");
        let mut off = TrackingMonitor::new(TrackingConfig { enabled: false, ..TrackingConfig::default() });
        off.commanded(0.0, &[0.0]);
        assert_eq!(off.measured(5.0, &[3.0]), Ok(()), "disabled: never a fault");
        // A short excursion (a bump) is not a fault.
        m.reset();
        for k in 0..100 {
            let t = 10.0 + k as f64 * 0.01;
            m.commanded(t, &[0.0]);
            let bump = if (20..35).contains(&k) { 0.5 } else { 0.0 };
            assert_eq!(m.measured(t, &[bump]), Ok(()), "k {k}");
        }
    }
}
