//! The node's configuration: rates, the robot's limits and joint names, freshness bounds and the
//! scheduler. Every field is a ROS 2 parameter of the node, set from params files (`config/node/*.yaml`)
//! and `-p` (parameters.rs); names and topics come from `--ros-args` (ros_args.rs, topics.rs).

use super::parameter_bounds::BOUNDS;
use crate::control::kinematics::{urdf_text, Chain};
use crate::control::limits::ArmLimits;
use crate::control::ready_pose::ReadyPoseConfig;
use crate::control::robot_description::{from_joint_limits_yaml, from_urdf, narrowed, DescriptionError};
use crate::control::scheduler::SchedulerConfig;
use crate::control::stop_words::default_stop_words;
use crate::control::tracking_monitor::TrackingConfig;
use crate::control::workspace::{Workspace, WorkspaceConfig};
use crate::control::workspace_guard::WorkspaceGuard;
use crate::model::completion::CompletionRule;
use crate::model::config::{ConfigError, SamplerKind};
use crate::model::instruction_index::InstructionGrounding;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Robot {
    Fr3,
    Panda,
}

/// Which output drives the arm: two controllers cannot own the same joints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Output {
    /// The control-rate position stream (`joint_command`), for a forward position controller.
    Stream,
    /// A JointTrajectory per chunk and on every hold (`joint_trajectory`), for a joint trajectory
    /// controller: the limit-filtered stream the node would command, sampled every action period.
    Trajectory,
    Both,
}

impl Output {
    pub fn stream(self) -> bool {
        matches!(self, Output::Stream | Output::Both)
    }

    pub fn trajectory(self) -> bool {
        matches!(self, Output::Trajectory | Output::Both)
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NodeConfig {
    /// `fr3` or `panda`: the built-in joint limits table (control/limits.rs) and the joint trajectory
    /// topic's controller name (`<robot>_arm_controller/joint_trajectory`).
    pub robot: Robot,
    /// The robot's URDF (XML, as robot_state_publisher's `robot_description` parameter holds it); its
    /// joint limits narrow the built-in table of `robot` (control/robot_description.rs). Empty: none.
    pub robot_description: String,
    /// With `robot_description` empty and this > 0, the node waits up to this long (s) at start-up for the
    /// URDF on the `robot_description` topic (robot_state_publisher's, transient local) and refuses to
    /// start without one. 0: the topic is not read.
    pub robot_description_wait_s: f64,
    /// A ros2_control joint_limits.yaml whose velocity, acceleration, jerk and position limits narrow
    /// the built-in table too. Null: none.
    pub joint_limits_file: Option<std::path::PathBuf>,
    /// Names in /joint_states of the arm joints, in the policy's action order.
    pub arm_joint_names: Vec<String>,
    /// Finger joints whose positions sum to the gripper width (m); empty: width 0.
    pub gripper_joint_names: Vec<String>,
    /// `stream`, `trajectory` or `both`.
    pub output: Output,
    /// Command stream rate (100 Hz default; up to 1000).
    pub control_rate_hz: f64,
    /// Rate of `~/status` (playfusion_msgs/PolicyStatus).
    pub status_rate_hz: f64,
    /// Rate of `/diagnostics` (diagnostic_msgs/DiagnosticArray).
    pub diagnostics_rate_hz: f64,
    /// Observations older than this stop planning and bring the arm to a hold (watchdog).
    pub max_obs_age_ms: f64,
    /// Largest allowed gap between the newest camera frame and the joint state it is paired with.
    pub max_camera_joint_skew_ms: f64,
    /// Sampler used when serving a diffusion policy: `ddim` (the default) or `ddpm`. A consistency
    /// student (`playfusion distill`) always samples by consistency, with its checkpoint's steps unless
    /// this is `consistency`, when `inference_steps` chooses them.
    pub sampler: SamplerKind,
    /// Denoising steps K of the DDIM sampler (DDPM always runs the checkpoint's training steps); with
    /// `sampler: consistency`, the student's steps (1..= its chaining timesteps).
    pub inference_steps: usize,
    /// Extra lead added to the measured inference latency when deciding to re-plan.
    pub replan_margin_ms: f64,
    /// Plan up to this much before a re-plan is due when a camera frame newer than the last plan's has
    /// arrived, so inference starts on a fresh frame instead of one up to a camera period old (and with
    /// `continuous_replanning`, plan only on a new frame). 0: plan exactly when due.
    pub fresh_frame_lookahead_ms: f64,
    /// Holds every planned chunk this long (node clock) before using it: stands in for a slower robot
    /// computer when measuring the blend modes (docs/realtime-chunking.md "Real-time chunking"). 0 in normal use.
    pub inference_delay_ms: f64,
    /// Longer instructions (UTF-8 bytes) are refused and counted.
    pub max_instruction_bytes: usize,
    /// Words that make an instruction a stop, wherever they appear in it (after Unicode NFKC and lower
    /// case: "Stop!", "please stop", "ＳＴＯＰ"). An empty instruction is a stop too.
    pub stop_words: Vec<String>,
    /// Messages stamped further ahead of the node's clock than this are rejected and counted.
    pub max_future_stamp_ms: f64,
    /// Camera frames with more pixels are rejected from their header, before anything is decoded.
    pub max_image_pixels: u64,
    /// An observation window that cannot be assembled (camera/joint skew) for this long sets
    /// last_error and STALE_INPUT, and the arm holds.
    pub window_grace_ms: f64,
    /// A stream starts only from a measured pose within the joint limits, or at most this far outside
    /// them (it then starts at the limit); further out the node refuses (OUT_OF_LIMITS).
    pub start_pose_tolerance_rad: f64,
    /// The tracking monitor: |commanded - measured| above max_error_rad for max_duration_ms holds the
    /// arm (TRACKING_ERROR).
    pub tracking: TrackingConfig,
    /// On SIGINT/SIGTERM, --run-for-s or a fault, the stream brakes to rest for at most this long
    /// (wall time) before the process exits.
    pub exit_brake_timeout_s: f64,
    /// The node exits non-zero (FAULT) when none of its own status messages has come back over DDS for
    /// this long (a dead middleware event loop); 0 disables the check.
    pub dds_liveness_timeout_s: f64,
    /// Instructions whose nearest training instruction has a lower cosine similarity (all-MiniLM-L6-v2)
    /// are refused: the arm holds and status names the nearest known instruction. -1 accepts all.
    pub min_instruction_similarity: f64,
    /// What the policy is conditioned on: `embedding`, the instruction's own all-MiniLM-L6-v2
    /// embedding (the paper), or `nearest_training_instruction`, the embedding of the nearest training
    /// instruction with as many steps (model/instruction_index.rs; docs/instructions.md "Instruction grounding").
    pub instruction_grounding: InstructionGrounding,
    /// Minimum interval between two rate-limited warnings of one kind.
    pub warn_interval_s: f64,
    /// Follow /clock instead of the wall clock.
    pub use_sim_time: bool,
    /// all-MiniLM-L6-v2 folder; null: $PLAYFUSION_MINILM_DIR, then the project venv.
    pub language_model_dir: Option<std::path::PathBuf>,
    /// Re-plan as soon as the previous plan arrives instead of when the executed part runs low (ACT-style
    /// querying for temporal ensembling; also the stress case of the benchmarks).
    pub continuous_replanning: bool,
    /// libtorch threads for inference; the default 1 leaves a core to the control loop on small machines.
    pub inference_threads: i32,
    /// SCHED_FIFO priority of the control loop (1-99; 0 keeps the normal scheduler). Needs CAP_SYS_NICE
    /// or an rtprio limit; without it the node warns once and runs at normal priority.
    pub realtime_priority: i32,
    pub scheduler: SchedulerConfig,
    /// How the completion detector (`serve --completion-detector`) decides that a step of a compound
    /// instruction is done; unused without a detector.
    pub completion: CompletionRule,
    /// Whether the arm goes back to a ready pose between the steps of a compound instruction, and which
    /// (control/ready_pose.rs; docs/instructions.md "Sequences"); unused without a detector.
    pub ready_pose: ReadyPoseConfig,
    /// Where the arm's links may be (a box, keep-out planes, the column), checked by forward kinematics
    /// at the command path's last step (docs/workspace.md); a step that would leave it is not sent and
    /// the arm brakes (WORKSPACE_LIMIT).
    pub workspace: WorkspaceConfig,
}

impl Default for NodeConfig {
    fn default() -> Self {
        Self {
            robot: Robot::Fr3,
            robot_description: String::new(),
            robot_description_wait_s: 0.0,
            joint_limits_file: None,
            arm_joint_names: (1..=7).map(|i| format!("fr3_joint{i}")).collect(),
            gripper_joint_names: vec!["fr3_finger_joint1".into(), "fr3_finger_joint2".into()],
            output: Output::Stream,
            control_rate_hz: 100.0,
            status_rate_hz: 10.0,
            diagnostics_rate_hz: 1.0,
            max_obs_age_ms: 500.0,
            max_camera_joint_skew_ms: 100.0,
            sampler: SamplerKind::Ddim,
            inference_steps: 10,
            replan_margin_ms: 30.0,
            fresh_frame_lookahead_ms: 100.0,
            inference_delay_ms: 0.0,
            max_instruction_bytes: 1024,
            stop_words: default_stop_words(),
            max_future_stamp_ms: 50.0,
            max_image_pixels: crate::msgs::convert::DEFAULT_MAX_IMAGE_PIXELS,
            window_grace_ms: 1000.0,
            start_pose_tolerance_rad: 0.005,
            tracking: TrackingConfig::default(),
            exit_brake_timeout_s: 2.0,
            dds_liveness_timeout_s: 3.0,
            min_instruction_similarity: -1.0,
            instruction_grounding: InstructionGrounding::Embedding,
            warn_interval_s: 5.0,
            use_sim_time: false,
            language_model_dir: None,
            continuous_replanning: false,
            inference_threads: 1,
            realtime_priority: 80,
            scheduler: SchedulerConfig::default(),
            completion: CompletionRule::default(),
            ready_pose: ReadyPoseConfig::default(),
            workspace: WorkspaceConfig::default(),
        }
    }
}

impl NodeConfig {
    /// The built-in limits table of `robot` (control/limits.rs).
    pub fn built_in_limits(&self) -> ArmLimits {
        match self.robot {
            Robot::Fr3 => ArmLimits::fr3(),
            Robot::Panda => ArmLimits::panda(),
        }
    }

    /// The limits the node enforces: the built-in table narrowed by `robot_description` and
    /// `joint_limits_file` where given, and one line per bound where a description disagrees with it.
    pub fn limits(&self) -> Result<(ArmLimits, Vec<String>), DescriptionError> {
        let mut limits = self.built_in_limits();
        let mut notes = Vec::new();
        if !self.robot_description.trim().is_empty() {
            let (l, n) = narrowed(&limits, &self.arm_joint_names, "robot_description", &from_urdf(&self.robot_description)?)?;
            (limits, notes) = (l, n);
        }
        if let Some(path) = &self.joint_limits_file {
            let shown = path.display().to_string();
            let text =
                std::fs::read_to_string(path).map_err(|e| DescriptionError::LimitsFile { path: shown.clone(), problem: e.to_string() })?;
            let (l, n) = narrowed(&limits, &self.arm_joint_names, &shown, &from_joint_limits_yaml(&text, &shown)?)?;
            limits = l;
            notes.extend(n);
        }
        Ok((limits, notes))
    }

    /// The workspace guard of `workspace`, or None when it is off; the chain is `workspace.urdf`'s (the
    /// bundled Panda / FR3 chain when empty) to `workspace.tip_link`, and must move the 7 arm joints.
    pub fn workspace_guard(&self) -> anyhow::Result<Option<WorkspaceGuard>> {
        let w = &self.workspace;
        if !w.enabled {
            return Ok(None);
        }
        let xml = urdf_text(&w.urdf).map_err(|e| anyhow::anyhow!("workspace.urdf: {e}"))?;
        let chain = Chain::from_urdf(&xml, &w.tip_link).map_err(|e| anyhow::anyhow!("workspace: {e}"))?;
        if chain.dof() != self.arm_joint_names.len() {
            anyhow::bail!(
                "workspace: the chain {} -> {} moves {} joints, the arm has {} (arm_joint_names): name the URDF and tip_link of this arm",
                chain.base,
                w.tip_link,
                chain.dof(),
                self.arm_joint_names.len()
            );
        }
        let workspace = Workspace::new(w, &chain).map_err(anyhow::Error::msg)?;
        Ok(Some(WorkspaceGuard::new(chain, workspace)))
    }

    pub fn validate(&self, origin: &str) -> Result<(), ConfigError> {
        let bad = |field: &str, value: String, allowed: &str| ConfigError::Invalid {
            origin: origin.into(),
            field: field.into(),
            value,
            allowed: allowed.into(),
        };
        // Every number against its range (parameter_descriptors.rs, which `ros2 param describe` shows).
        let tree = serde_json::to_value(self).expect("the node config serialises");
        for b in BOUNDS {
            let value = b.name.split('.').try_fold(&tree, |v, k| v.get(k)).and_then(|v| v.as_f64());
            if let Some(v) = value.filter(|v| !b.admits(*v)) {
                return Err(bad(b.name, v.to_string(), b.allowed));
            }
        }
        if self.arm_joint_names.len() != self.built_in_limits().joints.len() {
            return Err(bad("arm_joint_names", format!("{} names", self.arm_joint_names.len()), "must name the robot's 7 arm joints"));
        }
        let positions: Vec<(f64, f64)> = self.built_in_limits().joints.iter().map(|j| (j.position_min, j.position_max)).collect();
        if let Err(problem) = self.ready_pose.check(self.arm_joint_names.len(), &positions) {
            return Err(bad(
                "ready_pose.joints_rad",
                format!("{:?}", self.ready_pose.joints_rad),
                &format!("{problem}: list one angle per arm joint inside its limits"),
            ));
        }
        let lim = self.built_in_limits();
        if let Some(w) = self.ready_pose.gripper_width_m.filter(|w| !(*w >= lim.gripper_min_m && *w <= lim.gripper_max_m)) {
            return Err(bad(
                "ready_pose.gripper_width_m",
                w.to_string(),
                &format!("must be inside the gripper's {}..={} m, or null to keep the width", lim.gripper_min_m, lim.gripper_max_m),
            ));
        }
        if self.stop_words.iter().all(|w| w.trim().is_empty()) {
            return Err(bad("stop_words", format!("{:?}", self.stop_words), "must list at least one word (default: stop, halt, freeze)"));
        }
        Ok(())
    }
}
