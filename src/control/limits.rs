//! The last stage before anything is published: a per-joint filter that turns desired targets into a
//! command stream whose finite differences respect the arm's position, velocity, acceleration and jerk
//! limits (Franka's published robot and interface specifications; libfranka rejects commands that break them).
//!
//! Each joint is a triple integrator sampled at the control period dt: the filter picks the jerk j of
//! the next step, then a' = a + j dt, v' = v + a' dt, q' = q + v' dt, so the published positions' first,
//! second and third differences are exactly v', a', j. A step is accepted only if it keeps every limit
//! and leaves a state from which the deterministic braking law `brake` reaches rest without breaking
//! any limit ("viable"). The braking step from a viable state is itself viable (it is the next state of
//! the checked braking sequence), so by induction the stream never breaks a limit, whatever the targets.

use serde::{Deserialize, Serialize};

/// Limits of one arm joint, in rad, rad/s, rad/s^2, rad/s^3.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AxisLimits {
    pub position_min: f64,
    pub position_max: f64,
    pub velocity: f64,
    pub acceleration: f64,
    pub jerk: f64,
}

/// Position, velocity and acceleration of one joint's command stream.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AxisState {
    pub q: f64,
    pub v: f64,
    pub a: f64,
}

/// Relative slack on velocity, acceleration and jerk checks (floating-point rounding only).
const SLACK: f64 = 1e-9;
/// Braking is finished once the joint is this still (rad/s).
const REST_VELOCITY: f64 = 1e-6;
const MAX_BRAKE_STEPS: usize = 100_000;

impl AxisLimits {
    fn step(&self, s: AxisState, j: f64, dt: f64) -> AxisState {
        let a = s.a + j * dt;
        let v = s.v + a * dt;
        AxisState { q: s.q + v * dt, v, a }
    }

    fn within(&self, next: &AxisState, j: f64) -> bool {
        next.q >= self.position_min
            && next.q <= self.position_max
            && next.v.abs() <= self.velocity * (1.0 + SLACK)
            && next.a.abs() <= self.acceleration * (1.0 + SLACK)
            && j.abs() <= self.jerk * (1.0 + SLACK)
    }

    /// The braking law: drive acceleration along -sign(v) sqrt(2 J |v|) (capped at A), the jerk-limited
    /// curve that brings v and a to zero together.
    pub fn brake(&self, s: AxisState, dt: f64) -> f64 {
        let target = -s.v.signum() * self.acceleration.min((2.0 * self.jerk * s.v.abs()).sqrt());
        // Never let this step's acceleration overshoot what would stop v within the step.
        let stop = -s.v / dt;
        let target = if s.v > 0.0 { target.max(stop) } else { target.min(stop) };
        ((target - s.a) / dt).clamp(-self.jerk, self.jerk)
    }

    /// The next state of the braking law from `s`.
    pub fn braking_step(&self, s: AxisState, dt: f64) -> AxisState {
        self.step(s, self.brake(s, dt), dt)
    }

    /// Whether braking from `s` has finished.
    pub fn at_rest(&self, s: AxisState, dt: f64) -> bool {
        s.v.abs() <= REST_VELOCITY && s.a.abs() <= self.jerk * dt
    }

    /// True if braking from `s` reaches rest without breaking a limit.
    pub fn viable(&self, s: AxisState, dt: f64) -> bool {
        let mut s = s;
        for _ in 0..MAX_BRAKE_STEPS {
            if s.v.abs() <= REST_VELOCITY && s.a.abs() <= self.jerk * dt {
                return true;
            }
            let j = self.brake(s, dt);
            s = self.step(s, j, dt);
            if !self.within(&s, j) {
                return false;
            }
        }
        false
    }

    /// One filtered step toward the desired jerk `j_des`: the admissible jerk closest to it.
    pub fn filter(&self, s: AxisState, j_des: f64, dt: f64) -> (AxisState, f64) {
        let ok = |j: f64| {
            let n = self.step(s, j, dt);
            self.within(&n, j) && self.viable(n, dt)
        };
        let j_des = j_des.clamp(-self.jerk, self.jerk);
        if ok(j_des) {
            return (self.step(s, j_des, dt), j_des);
        }
        let j_brake = self.brake(s, dt);
        // Bisection between the braking jerk (admissible) and the desired one.
        let (mut good, mut bad) = (j_brake, j_des);
        for _ in 0..12 {
            let mid = 0.5 * (good + bad);
            if ok(mid) {
                good = mid;
            } else {
                bad = mid;
            }
        }
        (self.step(s, good, dt), good)
    }
}

/// The whole arm plus the gripper.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmLimits {
    pub joints: Vec<AxisLimits>,
    /// Gripper opening range (m) and speed (m/s).
    pub gripper_min_m: f64,
    pub gripper_max_m: f64,
    pub gripper_speed_m_s: f64,
}

impl ArmLimits {
    /// Franka Research 3 (franka_description joint limits; libfranka rate limiting: 10 rad/s^2, 5000 rad/s^3).
    pub fn fr3() -> Self {
        let pos = [
            (-2.7437, 2.7437),
            (-1.7837, 1.7837),
            (-2.9007, 2.9007),
            (-3.0421, -0.1518),
            (-2.8065, 2.8065),
            (0.5445, 4.5169),
            (-3.0159, 3.0159),
        ];
        let vel = [2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26];
        let joints = pos
            .iter()
            .zip(vel)
            .map(|(&(lo, hi), v)| AxisLimits { position_min: lo, position_max: hi, velocity: v, acceleration: 10.0, jerk: 5000.0 })
            .collect();
        Self { joints, gripper_min_m: 0.0, gripper_max_m: 0.08, gripper_speed_m_s: 0.1 }
    }

    /// Franka Panda (Franka's published Panda limits table).
    pub fn panda() -> Self {
        let pos = [
            (-2.8973, 2.8973),
            (-1.7628, 1.7628),
            (-2.8973, 2.8973),
            (-3.0718, -0.0698),
            (-2.8973, 2.8973),
            (-0.0175, 3.7525),
            (-2.8973, 2.8973),
        ];
        let vel = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61];
        let acc = [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0];
        let jerk = [7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0];
        let joints = (0..7)
            .map(|i| AxisLimits { position_min: pos[i].0, position_max: pos[i].1, velocity: vel[i], acceleration: acc[i], jerk: jerk[i] })
            .collect();
        Self { joints, gripper_min_m: 0.0, gripper_max_m: 0.08, gripper_speed_m_s: 0.1 }
    }

    /// Checks a recorded stream of arm commands (positions per tick) against these limits; returns the
    /// first violation as text. Used by tests and by anyone auditing a log.
    pub fn audit(&self, commands: &[Vec<f64>], dt: f64) -> Result<(), String> {
        let tol = 1e-6;
        for (k, c) in commands.iter().enumerate() {
            for (i, (&q, l)) in c.iter().zip(&self.joints).enumerate() {
                if q < l.position_min - tol || q > l.position_max + tol || !q.is_finite() {
                    return Err(format!("tick {k} joint {i}: position {q} outside [{}, {}]", l.position_min, l.position_max));
                }
            }
        }
        let diff = |x: &[Vec<f64>]| -> Vec<Vec<f64>> {
            x.windows(2).map(|w| w[1].iter().zip(&w[0]).map(|(b, a)| (b - a) / dt).collect()).collect()
        };
        let v = diff(commands);
        let a = diff(&v);
        let j = diff(&a);
        for (name, series, limit) in [("velocity", &v, 0usize), ("acceleration", &a, 1), ("jerk", &j, 2)] {
            for (k, row) in series.iter().enumerate() {
                for (i, (&x, l)) in row.iter().zip(&self.joints).enumerate() {
                    let max = [l.velocity, l.acceleration, l.jerk][limit];
                    if x.abs() > max * (1.0 + 1e-6) + tol {
                        return Err(format!("tick {k} joint {i}: {name} {x:.6} exceeds {max}"));
                    }
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn braking_from_full_speed_stops_before_the_position_limit() {
        let l = ArmLimits::fr3().joints[0];
        let dt = 0.001;
        // Full speed toward the upper limit from far enough away: viable; 1 cm away: not.
        assert!(l.viable(AxisState { q: 2.0, v: 2.62, a: 0.0 }, dt));
        assert!(!l.viable(AxisState { q: 2.7337, v: 2.62, a: 0.0 }, dt));
        let mut s = AxisState { q: 2.0, v: 2.62, a: 0.0 };
        for _ in 0..2000 {
            // Ask for ever more speed toward the limit: the filter refuses and brakes in time.
            let (n, j) = l.filter(s, l.jerk, dt);
            assert!(l.within(&n, j), "{n:?}");
            s = n;
        }
        assert!(s.q <= l.position_max && s.v.abs() < 1e-3, "came to rest inside the limit: {s:?}");
    }
}
