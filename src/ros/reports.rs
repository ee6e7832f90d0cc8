//! The node's reports: PolicyStatus at `status_rate_hz` and the `/diagnostics` status at
//! `diagnostics_rate_hz`, from the counters the node keeps, with the rates of accepted inputs (per camera
//! and joint states) over each diagnostics interval, so dropped or rejected sensor data shows up there.

use super::config::NodeConfig;
use crate::model::config::ModelConfig;
use crate::msgs::messages::*;
use ros2_client::builtin_interfaces::Time;
use ros2_client::Publisher;
use std::time::{Duration, Instant};

include!(concat!(env!("OUT_DIR"), "/node_state.rs"));

/// Counters reported in PolicyStatus and diagnostics.
#[derive(Default, Clone)]
pub struct Counters {
    /// Instructions taken as the new task (a repeat of the current one is not counted).
    pub instructions_accepted: u64,
    pub rejected_images: u64,
    pub rejected_joint_states: u64,
    pub rejected_instructions: u64,
    /// Instructions refused for being too far from every training instruction.
    pub refused_instructions: u64,
    pub superseded_instructions: u64,
    pub watchdog_holds: u64,
    pub chunks_planned: u64,
    pub plan_errors: u64,
    /// Messages stamped further ahead of the node's clock than max_future_stamp_ms (also counted as
    /// rejected images or joint states).
    pub future_stamps: u64,
    /// Samples that could not be deserialised (for example an instruction that is not UTF-8).
    pub undecodable_messages: u64,
    /// Chunks older than their horizon on arrival, dropped.
    pub stale_chunks: u64,
    pub tracking_errors: u64,
    /// Steps the workspace refused (the arm braked instead).
    pub workspace_stops: u64,
    /// Tasks completed that no step asked for (inference.rs StepProgress::unasked_tasks).
    pub unasked_tasks_completed: u64,
    /// Steps given up and tried again from the ready pose (`ready_pose.retry_after_s`).
    pub step_retries: u64,
    /// Accepted inputs, per camera (model order) and joint states: diagnostics report their rates.
    pub images_accepted: Vec<u64>,
    pub joint_states_accepted: u64,
}

/// What one report tells, at the node's time `now` (s).
pub struct Snapshot<'a> {
    pub now: f64,
    pub state: NodeState,
    pub instruction: Option<&'a str>,
    /// The instruction's nearest training instruction, once the planner has seen it.
    pub nearest: Option<&'a crate::model::instruction_index::Nearest>,
    /// The step the latest chunk executes (None before any plan of this instruction).
    pub progress: Option<&'a super::inference::StepProgress>,
    pub counters: &'a Counters,
    pub last_error: &'a str,
    pub last_inference_ms: f64,
}

/// What a report copies out of the shared state under its lock, so the publishing happens without it.
pub struct SharedReport {
    counters: Counters,
    last_error: String,
    instruction: Option<String>,
    nearest: Option<crate::model::instruction_index::Nearest>,
    progress: Option<super::inference::StepProgress>,
}

impl SharedReport {
    pub fn of(s: &super::shared_state::Shared) -> Self {
        Self {
            counters: s.counters.clone(),
            last_error: s.last_error.clone(),
            instruction: s.instruction.clone(),
            nearest: s.nearest.clone(),
            progress: s.progress.clone(),
        }
    }

    pub fn snapshot(&self, now: f64, state: NodeState, last_inference_ms: f64) -> Snapshot<'_> {
        Snapshot {
            now,
            state,
            instruction: self.instruction.as_deref(),
            nearest: self.nearest.as_ref(),
            progress: self.progress.as_ref(),
            counters: &self.counters,
            last_error: &self.last_error,
            last_inference_ms,
        }
    }
}

/// Publishes status and diagnostics when each is due (wall-clock periods, whatever the node's clock).
pub struct Reporter {
    status_period: Duration,
    diagnostics_period: Duration,
    next_status: Instant,
    next_diagnostics: Instant,
    camera_names: Vec<String>,
    checkpoint_name: String,
    /// diagnostic_msgs' hardware_id: the robot and the node driving it, e.g. "fr3 arm via /robot2/playfusion".
    hardware_id: String,
    /// Accepted-input counts at the last diagnostics message: the rates the next one reports.
    inputs_at_diagnostics: (Instant, Vec<u64>, u64),
}

/// A node time in seconds as a ROS Time.
pub fn to_time(s: f64) -> Time {
    Time::from_nanos((s * 1e9) as i64)
}

/// A span in milliseconds as a builtin_interfaces/Duration (negative spans as zero).
pub fn to_duration_ms(ms: f64) -> ros2_client::builtin_interfaces::Duration {
    Duration::from_secs_f64(ms.max(0.0) / 1e3).into()
}

impl Reporter {
    pub fn new(cfg: &NodeConfig, model: &ModelConfig, checkpoint_name: &str, node_name: &str) -> Self {
        let now = Instant::now();
        Self {
            status_period: Duration::from_secs_f64(1.0 / cfg.status_rate_hz),
            diagnostics_period: Duration::from_secs_f64(1.0 / cfg.diagnostics_rate_hz),
            next_status: now,
            next_diagnostics: now,
            camera_names: model.cameras.iter().map(|c| c.name.clone()).collect(),
            checkpoint_name: checkpoint_name.into(),
            hardware_id: format!(
                "{} arm via {node_name}",
                serde_json::to_value(cfg.robot).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default()
            ),
            inputs_at_diagnostics: (now, vec![0; model.cameras.len()], 0),
        }
    }

    /// Whether status or diagnostics are due now (the caller then takes a snapshot for `publish_due`).
    pub fn due(&self) -> bool {
        Instant::now() >= self.next_status.min(self.next_diagnostics)
    }

    /// Makes both reports due now (the last status before exit).
    pub fn force_due(&mut self) {
        let now = Instant::now();
        self.next_status = now;
        self.next_diagnostics = now;
    }

    /// Publishes what is due; true if that included a status.
    pub fn publish_due(&mut self, status: &Publisher<PolicyStatus>, diagnostics: &Publisher<DiagnosticArray>, r: &Snapshot) -> bool {
        let wall = Instant::now();
        let c = r.counters;
        let status_due = wall >= self.next_status;
        if status_due {
            self.next_status = wall + self.status_period;
            let _ = status.publish(PolicyStatus {
                header: Header::at(to_time(r.now)),
                state: r.state as u8,
                state_name: r.state.name().into(),
                instruction: r.instruction.unwrap_or_default().into(),
                checkpoint: self.checkpoint_name.clone(),
                chunks_planned: c.chunks_planned,
                last_inference_time: to_duration_ms(r.last_inference_ms),
                rejected_images: c.rejected_images,
                rejected_joint_states: c.rejected_joint_states,
                rejected_instructions: c.rejected_instructions,
                watchdog_holds: c.watchdog_holds,
                last_error: r.last_error.into(),
                nearest_instruction: r.nearest.map_or_else(String::new, |n| n.instruction.clone()),
                instruction_similarity: r.nearest.map_or(f64::NAN, |n| n.cosine_similarity),
                step: r.progress.map_or(0, |p| p.step as u32),
                steps: r.progress.map_or(0, |p| p.steps as u32),
                step_instruction: r.progress.map_or_else(String::new, |p| p.step_instruction.clone()),
                done_probability: r.progress.map_or(f64::NAN, |p| p.done_probability),
                unasked_tasks_completed: c.unasked_tasks_completed,
                unasked_tasks: r.progress.map_or_else(Vec::new, |p| p.unasked_tasks.clone()),
            });
        }
        if wall >= self.next_diagnostics {
            self.next_diagnostics = wall + self.diagnostics_period;
            use NodeState as S;
            let level = match r.state {
                S::Running | S::Holding | S::WaitingForInstruction | S::Inactive => DiagnosticStatus::OK,
                S::RefusedInstruction | S::StaleInput | S::WorkspaceLimit => DiagnosticStatus::WARN,
                S::TrackingError | S::OutOfLimits | S::Fault => DiagnosticStatus::ERROR,
                S::WaitingForObservations | S::WaitingForClock => DiagnosticStatus::STALE,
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
                kv("future_stamps", c.future_stamps.to_string()),
                kv("undecodable_messages", c.undecodable_messages.to_string()),
                kv("stale_chunks", c.stale_chunks.to_string()),
                kv("tracking_errors", c.tracking_errors.to_string()),
                kv("workspace_stops", c.workspace_stops.to_string()),
                kv("unasked_tasks_completed", c.unasked_tasks_completed.to_string()),
                kv("step_retries", c.step_retries.to_string()),
                kv("unasked_tasks", r.progress.map_or_else(String::new, |p| p.unasked_tasks.join("; "))),
                // RustDDS warnings held back by the log limit (one line per message and 5 s), e.g. the
                // packets an unauthenticated participant sends to a secured domain.
                kv("dds_log_lines_suppressed", crate::util::log_limiter::suppressed().to_string()),
                kv("last_error", r.last_error.into()),
                kv("checkpoint", self.checkpoint_name.clone()),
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
                    message: r.state.name().into(),
                    hardware_id: self.hardware_id.clone(),
                    values,
                }],
            });
        }
        status_due
    }
}
