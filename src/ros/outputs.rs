//! The node's publishers and how each output message is built: the control-rate command stream and
//! the gripper command, JointTrajectory (the scheduler's limit-respecting preview), ActionChunk,
//! status and diagnostics.

use super::config::NodeConfig;
use super::inference::Plan;
use super::reports::{to_duration_ms, to_time};
use crate::control::scheduler::{Command, Preview, Seam};
use crate::model::config::ModelConfig;
use crate::msgs::messages::*;
use ros2_client::builtin_interfaces::Duration as RosDuration;
use ros2_client::Publisher;
use std::time::Duration;

pub struct Outputs {
    pub command: Publisher<Float64MultiArray>,
    pub gripper: Publisher<Float64>,
    pub trajectory: Publisher<JointTrajectory>,
    pub chunk: Publisher<ActionChunk>,
    pub status: Publisher<PolicyStatus>,
    pub diagnostics: Publisher<DiagnosticArray>,
}

impl Outputs {
    /// One command of the stream (a full send window drops it rather than block the loop).
    pub fn publish_command(&self, cmd: &Command) {
        let n = cmd.joints.len() as u32;
        let _ = self.command.publish(Float64MultiArray {
            layout: MultiArrayLayout { dim: vec![MultiArrayDimension { label: "joints".into(), size: n, stride: n }], data_offset: 0 },
            data: cmd.joints.clone(),
        });
    }

    /// The gripper command, sent on change only; false when a full send window refused it (the caller
    /// sends it again).
    pub fn publish_gripper(&self, width_m: f64) -> bool {
        self.gripper.publish(Float64 { data: width_m }).is_ok()
    }

    /// A JointTrajectory from the scheduler's preview (positions, velocities, accelerations that keep
    /// the limits, starting at the current commanded state), stamped `now`.
    /// False when a full send window refused it.
    pub fn publish_trajectory(&self, cfg: &NodeConfig, preview: &[Preview], now: f64) -> bool {
        let points = preview
            .iter()
            .map(|p| JointTrajectoryPoint {
                positions: p.q.clone(),
                velocities: p.v.clone(),
                accelerations: p.a.clone(),
                effort: vec![],
                time_from_start: RosDuration::from(Duration::from_secs_f64(p.t_s)),
            })
            .collect();
        let msg = JointTrajectory { header: Header::at(to_time(now)), joint_names: cfg.arm_joint_names.clone(), points };
        self.trajectory.publish(msg).is_ok()
    }

    /// The chunk's metadata (ActionChunk).
    pub fn publish_chunk(&self, cfg: &NodeConfig, model: &ModelConfig, plan: &Plan, seam: Seam) {
        let c = &plan.chunk;
        let _ = self.chunk.publish(ActionChunk {
            header: Header::at(to_time(c.t_obs_s)),
            instruction: plan.instruction.clone(),
            language_code: plan.language_code,
            unet_codes: plan.unet_codes.clone(),
            joint_names: cfg.arm_joint_names.clone(),
            dt: to_duration_ms(c.dt_s * 1e3),
            horizon: c.actions.len() as u32,
            action_horizon: model.action_horizon as u32,
            action_dim: model.action_dim as u32,
            actions: c.actions.iter().flatten().copied().collect(),
            actions_layout: row_major(c.actions.len() as u32, model.action_dim as u32),
            inference_time: to_duration_ms(plan.inference_ms),
            nearest_instruction: plan.nearest.as_ref().map_or_else(String::new, |n| n.instruction.clone()),
            instruction_similarity: plan.nearest.as_ref().map_or(f64::NAN, |n| n.cosine_similarity),
            frozen_steps: plan.frozen_steps as u32,
            overlap_steps: plan.overlap_steps as u32,
            seam_discontinuity_rad: seam.discontinuity_rad,
            within_chunk_step_rad: seam.within_chunk_step_rad,
            step: plan.progress.step as u32,
            steps: plan.progress.steps as u32,
            step_instruction: plan.progress.step_instruction.clone(),
            done_probability: plan.progress.done_probability,
        });
    }
}

/// The std_msgs layout of `rows` x `cols` row-major data: dims "step" then "action".
fn row_major(rows: u32, cols: u32) -> MultiArrayLayout {
    let dim = |label: &str, size: u32, stride: u32| MultiArrayDimension { label: label.into(), size, stride };
    MultiArrayLayout { dim: vec![dim("step", rows, rows * cols), dim("action", cols, cols)], data_offset: 0 }
}
