//! The node's topic names. They are relative, as ROS 2 nodes name theirs, so `-r __ns:=/robot2` moves
//! them all and two arms run side by side; rename one with the standard remap
//! (`-r joint_states:=/franka/joint_states`, ros_args.rs). Under the root namespace they resolve to
//! `/joint_states`, `/camera/image_raw`, `/playfusion/instruction`, and so on.

use super::config::Robot;
use ros2_client::Name;

pub const JOINT_STATES: &str = "joint_states";
pub const INSTRUCTION: &str = "~/instruction";
/// std_msgs/Float64MultiArray at control rate (`output: stream`).
pub const JOINT_COMMAND: &str = "~/joint_command";
pub const GRIPPER_COMMAND: &str = "~/gripper_command";
pub const ACTION_CHUNK: &str = "~/action_chunk";
pub const STATUS: &str = "~/status";
/// Absolute, as diagnostic aggregators expect.
pub const DIAGNOSTICS: &str = "/diagnostics";
pub const CLOCK: &str = "/clock";
/// std_msgs/String, transient local: the URDF robot_state_publisher publishes.
pub const ROBOT_DESCRIPTION: &str = "robot_description";

/// A fully qualified topic name (ros_args.rs resolves it) split for ros2-client.
pub fn name(full: &str) -> anyhow::Result<Name> {
    let (ns, base) = full.rsplit_once('/').unwrap_or(("", full));
    let ns = if ns.is_empty() { "/" } else { ns };
    Name::new(ns, base).map_err(|e| anyhow::anyhow!("topic {full}: {e:?} (check the remaps and the namespace)"))
}

/// sensor_msgs/Image of a model camera: `camera/image_raw` for a one-camera model, else
/// `camera/NAME/image_raw`.
pub fn camera(name: &str, cameras: usize) -> String {
    if cameras == 1 {
        "camera/image_raw".into()
    } else {
        format!("camera/{name}/image_raw")
    }
}

/// The JointTrajectory input of the robot's arm controller (`output: trajectory`), as its
/// ros2_control bringup names it.
pub fn joint_trajectory(robot: Robot) -> &'static str {
    match robot {
        Robot::Fr3 => "fr3_arm_controller/joint_trajectory",
        Robot::Panda => "panda_arm_controller/joint_trajectory",
    }
}

/// Every topic of the node, fully qualified for its namespace, name and remaps: what endpoints.rs opens,
/// what `playfusion config` prints and what the node's SROS2 permissions allow (enclave_grants.rs).
#[derive(Debug, Clone)]
pub struct NodeTopics {
    /// The node's fully qualified name (its parameter services live under it).
    pub node: String,
    /// One per model camera, in model order.
    pub cameras: Vec<String>,
    pub joint_states: String,
    pub instruction: String,
    pub clock: String,
    pub robot_description: String,
    pub joint_command: String,
    pub gripper_command: String,
    pub joint_trajectory: String,
    pub action_chunk: String,
    pub status: String,
    pub diagnostics: String,
}

impl NodeTopics {
    pub fn resolve(ros_args: &super::ros_args::RosArgs, robot: Robot, cameras: &[String]) -> Self {
        let r = |t: &str| ros_args.resolve(t);
        Self {
            node: ros_args.fully_qualified_name(),
            cameras: cameras.iter().map(|c| r(&camera(c, cameras.len()))).collect(),
            joint_states: r(JOINT_STATES),
            instruction: r(INSTRUCTION),
            clock: r(CLOCK),
            robot_description: r(ROBOT_DESCRIPTION),
            joint_command: r(JOINT_COMMAND),
            gripper_command: r(GRIPPER_COMMAND),
            joint_trajectory: r(joint_trajectory(robot)),
            action_chunk: r(ACTION_CHUNK),
            status: r(STATUS),
            diagnostics: r(DIAGNOSTICS),
        }
    }
}
