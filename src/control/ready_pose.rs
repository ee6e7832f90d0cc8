//! The ready pose between the steps of a compound instruction. When a step is done, the arm can go
//! back to the pose its play recordings start from before the next step is planned: each step then
//! begins where the policy saw most of its training starts, instead of wherever the last task left
//! the arm. A step that is not seen done in `retry_after_s` can go back there too, and start over. The way back is a plain chunk, a straight line in joint space at a capped speed, and
//! passes the same scheduler, limits and workspace guard as the policy's chunks. Plain data: the
//! inference thread decides when it is used (ros/inference.rs).

use super::trajectory::TimedChunk;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReadyPoseConfig {
    /// After a step of a compound instruction is seen done (with a completion detector), go to
    /// `joints_rad` before planning the next step. False: plan the next step from where the arm is.
    pub between_steps: bool,
    /// The arm joints of the ready pose (rad, in `arm_joint_names` order): where the policy's play
    /// recordings start. The default is Franka's ready pose.
    pub joints_rad: Vec<f64>,
    /// The pose counts as reached when every measured arm joint is this close to it.
    pub tolerance_rad: f64,
    /// The gripper width at the ready pose (m, as the gripper is commanded): where play starts, so a
    /// step after a grasp does not begin with a hand the policy never saw at home. None: the gripper
    /// keeps its width.
    pub gripper_width_m: Option<f64>,
    /// The joint that has furthest to go moves at this speed; the others arrive with it.
    pub speed_rad_s: f64,
    /// Once reached, hold the pose this long (observation time, s) before the next step is planned,
    /// so the policy's observation window shows an arm at rest, as at the start of a recording.
    pub settle_s: f64,
    /// Plan the next step anyway when the pose is not reached in this long (observation time, s): an
    /// arm held by contact does not wait forever.
    pub timeout_s: f64,
    /// A step the detector has not seen done this long (observation time) after the policy began it
    /// is given up and tried again from the ready pose: a policy stuck in a changed scene starts over
    /// where its play recordings start. 0: never.
    pub retry_after_s: f64,
    /// How many times one step is tried again so; after that the policy keeps at it.
    pub max_retries: u32,
}

impl Default for ReadyPoseConfig {
    fn default() -> Self {
        use std::f64::consts::{FRAC_PI_2, FRAC_PI_4};
        Self {
            between_steps: false,
            joints_rad: vec![0.0, -FRAC_PI_4, 0.0, -3.0 * FRAC_PI_4, 0.0, FRAC_PI_2, FRAC_PI_4],
            tolerance_rad: 0.1,
            gripper_width_m: None,
            speed_rad_s: 0.5,
            settle_s: 0.0,
            timeout_s: 8.0,
            retry_after_s: 0.0,
            max_retries: 2,
        }
    }
}

impl ReadyPoseConfig {
    /// Whether the measured arm joints `q` (the gripper may follow) are within tolerance of the pose.
    pub fn reached(&self, q: &[f64]) -> bool {
        self.joints_rad.iter().zip(q).all(|(target, q)| (target - q).abs() <= self.tolerance_rad)
    }

    /// A chunk of `horizon` actions of `dt_s` from `t_obs_s` toward the pose. `from` is where the
    /// reference is at t_obs (arm joints then gripper). The first `frozen` rows repeat `prefix` (the
    /// executing chunk's, so that the hand-over is seamless), and the line starts from the last of
    /// them. The gripper goes to `gripper_width_m` with the arm, or keeps its width.
    pub fn chunk(&self, from: &[f64], prefix: Option<(&[Vec<f64>], usize)>, t_obs_s: f64, horizon: usize, dt_s: f64) -> TimedChunk {
        let (kept, frozen) = match prefix {
            Some((rows, frozen)) => (rows, frozen.min(rows.len()).min(horizon)),
            None => (&[][..], 0),
        };
        let start: Vec<f64> = frozen.checked_sub(1).and_then(|i| kept.get(i)).cloned().unwrap_or_else(|| from.to_vec());
        let arm = self.joints_rad.len().min(start.len());
        let delta: Vec<f64> = (0..arm).map(|j| self.joints_rad[j] - start[j]).collect();
        let furthest = delta.iter().fold(0.0_f64, |m, d| m.max(d.abs()));
        let actions = (0..horizon)
            .map(|k| {
                if k < frozen {
                    return kept[k].clone();
                }
                let travelled = self.speed_rad_s * (k + 1 - frozen) as f64 * dt_s;
                let s = if furthest > 0.0 { (travelled / furthest).min(1.0) } else { 1.0 };
                let mut row = start.clone();
                for j in 0..arm {
                    row[j] = start[j] + s * delta[j];
                }
                if let (Some(w), Some(g)) = (self.gripper_width_m, row.get_mut(arm)) {
                    *g = start[arm] + s * (w - start[arm]);
                }
                row
            })
            .collect();
        TimedChunk { t_obs_s, dt_s, actions }
    }

    /// Checks the pose against the arm: one value per arm joint, each inside its position limits.
    pub fn check(&self, joints: usize, position_limits: &[(f64, f64)]) -> Result<(), String> {
        if self.joints_rad.len() != joints {
            return Err(format!("lists {} joints, the arm has {joints} (arm_joint_names)", self.joints_rad.len()));
        }
        for (j, (&q, &(lo, hi))) in self.joints_rad.iter().zip(position_limits).enumerate() {
            if !(q.is_finite() && q >= lo && q <= hi) {
                return Err(format!("joint {} is {q} rad, outside the arm's position limits {lo}..{hi} rad", j + 1));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::ReadyPoseConfig;

    fn pose() -> ReadyPoseConfig {
        ReadyPoseConfig {
            between_steps: true,
            joints_rad: vec![0.0, 0.0],
            tolerance_rad: 0.05,
            speed_rad_s: 1.0,
            timeout_s: 5.0,
            ..Default::default()
        }
    }

    #[test]
    fn the_line_moves_the_furthest_joint_at_the_speed_and_the_others_arrive_with_it() {
        let c = pose().chunk(&[1.0, -0.5, 0.04], None, 2.0, 16, 0.1);
        assert_eq!(c.actions.len(), 16);
        assert_eq!(c.t_obs_s, 2.0);
        // 1 rad to go at 1 rad/s: 0.1 rad a step, arriving at step 10 and staying.
        assert!((c.actions[0][0] - 0.9).abs() < 1e-12 && (c.actions[0][1] + 0.45).abs() < 1e-12);
        assert!((c.actions[4][0] - 0.5).abs() < 1e-12 && (c.actions[4][1] + 0.25).abs() < 1e-12);
        for row in &c.actions[9..] {
            assert_eq!(&row[..2], &[0.0, 0.0]);
        }
        assert!(c.actions.iter().all(|r| r[2] == 0.04), "the gripper keeps its width");
        let opening = ReadyPoseConfig { gripper_width_m: Some(0.08), ..pose() }.chunk(&[1.0, -0.5, 0.04], None, 2.0, 16, 0.1);
        assert!((opening.actions[4][2] - 0.06).abs() < 1e-12, "half way with the arm: {:?}", opening.actions[4]);
        assert!(opening.actions[9..].iter().all(|r| (r[2] - 0.08).abs() < 1e-12), "open on arrival");
    }

    #[test]
    fn frozen_rows_repeat_the_executing_chunk_and_the_line_starts_from_the_last_of_them() {
        let prefix = vec![vec![0.3, 0.0, 0.01], vec![0.35, 0.0, 0.01], vec![0.4, 0.0, 0.01], vec![0.45, 0.0, 0.01]];
        let c = pose().chunk(&[9.0, 9.0, 9.0], Some((&prefix, 2)), 0.0, 6, 0.1);
        assert_eq!(c.actions[..2], prefix[..2]);
        assert!((c.actions[2][0] - 0.25).abs() < 1e-12, "0.35 less 0.1: {:?}", c.actions[2]);
        assert_eq!(c.actions[5][..2], [0.0, 0.0]);
    }

    #[test]
    fn reached_only_within_tolerance_on_every_joint() {
        let p = pose();
        assert!(p.reached(&[0.04, -0.05, 0.08]), "the gripper does not count");
        assert!(!p.reached(&[0.04, -0.06, 0.0]));
        assert!(p.chunk(&[0.0, 0.0, 0.0], None, 0.0, 3, 0.1).actions.iter().all(|r| r == &vec![0.0, 0.0, 0.0]));
    }

    #[test]
    fn a_pose_of_the_wrong_length_or_outside_the_limits_is_refused_with_the_joint() {
        let p = pose();
        assert!(p.check(2, &[(-1.0, 1.0), (-1.0, 1.0)]).is_ok());
        assert!(p.check(7, &[(-1.0, 1.0); 7]).unwrap_err().contains("lists 2 joints, the arm has 7"));
        let err = p.check(2, &[(-1.0, 1.0), (0.5, 1.0)]).unwrap_err();
        assert!(err.contains("joint 2 is 0 rad"), "{err}");
    }
}
