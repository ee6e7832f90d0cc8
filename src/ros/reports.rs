//! The node's reports: PolicyStatus at `status_rate_hz` and the `/diagnostics` status at
//! `diagnostics_rate_hz`, from the counters the node keeps, with the rates of accepted inputs (per camera
//! and joint states) over each diagnostics interval, so dropped or rejected sensor data shows up there.

use super::messages::*;
use super::node_config::NodeConfig;
use crate::config::ModelConfig;
use ros2_client::builtin_interfaces::Time;
use ros2_client::Publisher;
use std::time::{Duration, Instant};

pub const WAITING_FOR_OBSERVATIONS: u8 = 0;
pub const WAITING_FOR_INSTRUCTION: u8 = 1;
pub const RUNNING: u8 = 2;
pub const HOLDING: u8 = 3;
pub const STALE_INPUT: u8 = 4;
pub const REFUSED_INSTRUCTION: u8 = 5;
pub const STATE_NAMES: [&str; 6] = ["WAITING_FOR_OBSERVATIONS", "WAITING_FOR_INSTRUCTION", "RUNNING", "HOLDING", "STALE_INPUT", "REFUSED_INSTRUCTION"];

/// Counters reported in PolicyStatus and diagnostics.
#[derive(Default, Clone)]
pub struct Counters {
    pub rejected_images: u64,
    pub rejected_joint_states: u64,
    pub rejected_instructions: u64,
    /// Instructions refused for being too far from every training instruction.
    pub refused_instructions: u64,
    pub superseded_instructions: u64,
    pub watchdog_holds: u64,
    pub chunks_planned: u64,
    pub plan_errors: u64,
    /// Accepted inputs, per camera (model order) and joint states: diagnostics report their rates.
    pub images_accepted: Vec<u64>,
    pub joint_states_accepted: u64,
}

/// What one report tells, at the node's time `now` (s).
pub struct Snapshot<'a> {
    pub now: f64,
    pub state: u8,
    pub instruction: Option<&'a str>,
    /// The instruction's nearest training instruction, once the planner has seen it.
    pub nearest: Option<&'a crate::model::instruction_index::Nearest>,
    pub counters: &'a Counters,
    pub last_error: &'a str,
    pub last_inference_ms: f64,
}

/// Publishes status and diagnostics when each is due (wall-clock periods, whatever the node's clock).
pub struct Reporter {
    status_period: Duration,
    diagnostics_period: Duration,
    next_status: Instant,
    next_diagnostics: Instant,
    camera_names: Vec<String>,
    checkpoint_name: String,
    /// Accepted-input counts at the last diagnostics message: the rates the next one reports.
    inputs_at_diagnostics: (Instant, Vec<u64>, u64),
}

/// A node time in seconds as a ROS Time.
pub fn to_time(s: f64) -> Time {
    Time::from_nanos((s * 1e9) as i64)
}

impl Reporter {
    pub fn new(cfg: &NodeConfig, model: &ModelConfig, checkpoint_name: &str) -> Self {
        let now = Instant::now();
        Self {
            status_period: Duration::from_secs_f64(1.0 / cfg.status_rate_hz),
            diagnostics_period: Duration::from_secs_f64(1.0 / cfg.diagnostics_rate_hz),
            next_status: now,
            next_diagnostics: now,
            camera_names: model.cameras.iter().map(|c| c.name.clone()).collect(),
            checkpoint_name: checkpoint_name.into(),
            inputs_at_diagnostics: (now, vec![0; model.cameras.len()], 0),
        }
    }

    /// Whether status or diagnostics are due now (the caller then takes a snapshot for `publish_due`).
    pub fn due(&self) -> bool {
        Instant::now() >= self.next_status.min(self.next_diagnostics)
    }

    pub fn publish_due(&mut self, status: &Publisher<PolicyStatus>, diagnostics: &Publisher<DiagnosticArray>, r: &Snapshot) {
        let wall = Instant::now();
        let c = r.counters;
        if wall >= self.next_status {
            self.next_status = wall + self.status_period;
            let _ = status.publish(PolicyStatus {
                stamp: to_time(r.now),
                state: r.state,
                state_name: STATE_NAMES[r.state as usize].into(),
                instruction: r.instruction.unwrap_or_default().into(),
                checkpoint: self.checkpoint_name.clone(),
                chunks_planned: c.chunks_planned,
                last_inference_ms: r.last_inference_ms,
                rejected_images: c.rejected_images,
                rejected_joint_states: c.rejected_joint_states,
                rejected_instructions: c.rejected_instructions,
                watchdog_holds: c.watchdog_holds,
                last_error: r.last_error.into(),
                nearest_instruction: r.nearest.map_or_else(String::new, |n| n.instruction.clone()),
                instruction_similarity: r.nearest.map_or(f64::NAN, |n| n.cosine_similarity),
            });
        }
        if wall >= self.next_diagnostics {
            self.next_diagnostics = wall + self.diagnostics_period;
            let level = match r.state {
                RUNNING | HOLDING | WAITING_FOR_INSTRUCTION => DiagnosticStatus::OK,
                REFUSED_INSTRUCTION => DiagnosticStatus::WARN,
                STALE_INPUT => DiagnosticStatus::WARN,
                _ => DiagnosticStatus::STALE,
            };
            let kv = |k: &str, v: String| KeyValue { key: k.into(), value: v };
            let (since, images0, joints0) = &self.inputs_at_diagnostics;
            let span_s = since.elapsed().as_secs_f64().max(1e-3);
            let mut values = vec![
                kv("chunks_planned", c.chunks_planned.to_string()),
                kv("last_inference_ms", format!("{:.1}", r.last_inference_ms)),
                kv("rejected_images", c.rejected_images.to_string()),
                kv("rejected_joint_states", c.rejected_joint_states.to_string()),
                kv("rejected_instructions", c.rejected_instructions.to_string()),
                kv("refused_instructions", c.refused_instructions.to_string()),
                kv("superseded_instructions", c.superseded_instructions.to_string()),
                kv("watchdog_holds", c.watchdog_holds.to_string()),
                kv("plan_errors", c.plan_errors.to_string()),
                kv("last_error", r.last_error.into()),
            ];
            for (name, (n, n0)) in self.camera_names.iter().zip(c.images_accepted.iter().zip(images0)) {
                values.push(kv(&format!("image_rate_hz/{name}"), format!("{:.1}", (n - n0) as f64 / span_s)));
            }
            values.push(kv("joint_state_rate_hz", format!("{:.1}", (c.joint_states_accepted - joints0) as f64 / span_s)));
            self.inputs_at_diagnostics = (wall, c.images_accepted.clone(), c.joint_states_accepted);
            let _ = diagnostics.publish(DiagnosticArray {
                header: Header::at(to_time(r.now)),
                status: vec![DiagnosticStatus {
                    level,
                    name: "playfusion: policy".into(),
                    message: STATE_NAMES[r.state as usize].into(),
                    hardware_id: self.checkpoint_name.clone(),
                    values,
                }],
            });
        }
    }
}
