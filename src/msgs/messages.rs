//! ROS 2 message structs, serde (CDR) with fields in .msg order: std_msgs, sensor_msgs,
//! trajectory_msgs, diagnostic_msgs, rosgraph_msgs, and this project's playfusion_msgs (msg/).

use ros2_client::builtin_interfaces::{Duration, Time};
use ros2_client::Message;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

impl Header {
    pub fn at(stamp: Time) -> Self {
        Self { stamp, frame_id: String::new() }
    }
}

/// std_msgs/String.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StringMsg {
    pub data: String,
}
impl Message for StringMsg {}

/// std_msgs/Float64.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Float64 {
    pub data: f64,
}
impl Message for Float64 {}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MultiArrayDimension {
    pub label: String,
    pub size: u32,
    pub stride: u32,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct MultiArrayLayout {
    pub dim: Vec<MultiArrayDimension>,
    pub data_offset: u32,
}

/// std_msgs/Float64MultiArray (what forward position controllers take).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Float64MultiArray {
    pub layout: MultiArrayLayout,
    pub data: Vec<f64>,
}
impl Message for Float64MultiArray {}

/// sensor_msgs/Image.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Image {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    pub step: u32,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}
impl Message for Image {}

/// sensor_msgs/JointState.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}
impl Message for JointState {}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JointTrajectoryPoint {
    pub positions: Vec<f64>,
    pub velocities: Vec<f64>,
    pub accelerations: Vec<f64>,
    pub effort: Vec<f64>,
    pub time_from_start: Duration,
}

/// trajectory_msgs/JointTrajectory.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JointTrajectory {
    pub header: Header,
    pub joint_names: Vec<String>,
    pub points: Vec<JointTrajectoryPoint>,
}
impl Message for JointTrajectory {}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct KeyValue {
    pub key: String,
    pub value: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    pub level: u8,
    pub name: String,
    pub message: String,
    pub hardware_id: String,
    pub values: Vec<KeyValue>,
}

impl DiagnosticStatus {
    pub const OK: u8 = 0;
    pub const WARN: u8 = 1;
    pub const ERROR: u8 = 2;
    pub const STALE: u8 = 3;
}

/// diagnostic_msgs/DiagnosticArray.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DiagnosticArray {
    pub header: Header,
    pub status: Vec<DiagnosticStatus>,
}
impl Message for DiagnosticArray {}

/// playfusion_msgs/ActionChunk (msg/msg/ActionChunk.msg).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ActionChunk {
    pub header: Header,
    pub instruction: String,
    pub language_code: i32,
    pub unet_codes: Vec<i32>,
    pub joint_names: Vec<String>,
    pub dt: Duration,
    pub horizon: u32,
    pub action_horizon: u32,
    pub action_dim: u32,
    pub actions: Vec<f64>,
    pub actions_layout: MultiArrayLayout,
    pub inference_time: Duration,
    pub nearest_instruction: String,
    pub instruction_similarity: f64,
    pub frozen_steps: u32,
    pub overlap_steps: u32,
    pub seam_discontinuity_rad: f64,
    pub within_chunk_step_rad: f64,
    pub step: u32,
    pub steps: u32,
    pub step_instruction: String,
    pub done_probability: f64,
}
impl Message for ActionChunk {}

/// playfusion_msgs/PolicyStatus (msg/msg/PolicyStatus.msg).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PolicyStatus {
    pub header: Header,
    pub state: u8,
    pub state_name: String,
    pub instruction: String,
    pub checkpoint: String,
    pub chunks_planned: u64,
    pub last_inference_time: Duration,
    pub rejected_images: u64,
    pub rejected_joint_states: u64,
    pub rejected_instructions: u64,
    pub watchdog_holds: u64,
    pub last_error: String,
    pub nearest_instruction: String,
    pub instruction_similarity: f64,
    pub step: u32,
    pub steps: u32,
    pub step_instruction: String,
    pub done_probability: f64,
    pub unasked_tasks_completed: u64,
    pub unasked_tasks: Vec<String>,
}
impl Message for PolicyStatus {}

/// rosgraph_msgs/Clock (simulation time).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Clock {
    pub clock: Time,
}
impl Message for Clock {}

/// sensor_msgs/CompressedImage (JPEG or PNG; real robots often record these).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct CompressedImage {
    pub header: Header,
    pub format: String,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}
impl Message for CompressedImage {}

/// The goal of playfusion_msgs/action/ExecuteInstruction (msg/action/ExecuteInstruction.action).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ExecuteInstructionGoal {
    pub instruction: String,
    /// Seconds the goal may run before it is aborted (0: no budget).
    pub time_budget_s: f64,
}
impl Message for ExecuteInstructionGoal {}

/// The result of playfusion_msgs/action/ExecuteInstruction.
#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct ExecuteInstructionResult {
    pub reason: String,
    pub state: u8,
    pub state_name: String,
    pub steps_completed: u32,
    pub steps: u32,
    pub elapsed_s: f64,
    pub chunks_executed: u64,
    pub unasked_tasks: Vec<String>,
}
impl Message for ExecuteInstructionResult {}

/// The feedback of playfusion_msgs/action/ExecuteInstruction.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ExecuteInstructionFeedback {
    pub state: u8,
    pub state_name: String,
    pub step: u32,
    pub steps: u32,
    pub step_instruction: String,
    pub done_probability: f64,
    pub elapsed_s: f64,
    pub chunks_executed: u64,
}
impl Message for ExecuteInstructionFeedback {}

/// lifecycle_msgs/State.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct LifecycleState {
    pub id: u8,
    pub label: String,
}
impl Message for LifecycleState {}

/// lifecycle_msgs/Transition.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct LifecycleTransition {
    pub id: u8,
    pub label: String,
}
impl Message for LifecycleTransition {}

/// lifecycle_msgs/TransitionDescription.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TransitionDescription {
    pub transition: LifecycleTransition,
    pub start_state: LifecycleState,
    pub goal_state: LifecycleState,
}
impl Message for TransitionDescription {}

/// lifecycle_msgs/TransitionEvent, on `~/transition_event`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TransitionEvent {
    /// Nanoseconds since the epoch.
    pub timestamp: u64,
    pub transition: LifecycleTransition,
    pub start_state: LifecycleState,
    pub goal_state: LifecycleState,
}
impl Message for TransitionEvent {}

/// The request of a service whose request has no fields (rosidl gives it one placeholder byte).
#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct EmptyRequest {
    pub structure_needs_at_least_one_member: u8,
}
impl Message for EmptyRequest {}

/// lifecycle_msgs/srv/ChangeState.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ChangeStateRequest {
    pub transition: LifecycleTransition,
}
impl Message for ChangeStateRequest {}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ChangeStateResponse {
    pub success: bool,
}
impl Message for ChangeStateResponse {}

/// lifecycle_msgs/srv/GetState.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GetStateResponse {
    pub current_state: LifecycleState,
}
impl Message for GetStateResponse {}

/// lifecycle_msgs/srv/GetAvailableStates.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GetAvailableStatesResponse {
    pub available_states: Vec<LifecycleState>,
}
impl Message for GetAvailableStatesResponse {}

/// lifecycle_msgs/srv/GetAvailableTransitions (also `~/get_transition_graph`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct GetAvailableTransitionsResponse {
    pub available_transitions: Vec<TransitionDescription>,
}
impl Message for GetAvailableTransitionsResponse {}
