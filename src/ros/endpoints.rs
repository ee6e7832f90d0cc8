//! The node's topics: its subscriptions (cameras, joint states, instructions, /clock, its own status) and
//! publishers (commands, trajectory, chunks, status, diagnostics), with the QoS ARCHITECTURE.md names.

use super::config::NodeConfig;
use super::input::{Subscriptions, TopicNames};
use super::outputs::Outputs;
use super::ros_args::RosArgs;
use super::topics::{self, NodeTopics};
use crate::model::config::ModelConfig;
use crate::msgs::messages::*;
use ros2_client::{MessageTypeName, Node, QosProfile};

pub struct Endpoints {
    pub out: Outputs,
    pub subs: Subscriptions,
    pub names: TopicNames,
}

pub fn create(node: &mut Node, ros_args: &RosArgs, cfg: &NodeConfig, model: &ModelConfig) -> anyhow::Result<Endpoints> {
    let sensor_qos = QosProfile::subscription_default();
    // Reliable, but a full send window fails the write at once instead of blocking the control loop.
    let reliable = QosProfile::publisher_default()
        .reliability(ros2_client::qos::Reliability::Reliable { when_full: ros2_client::qos::WhenFull::Fail });
    let command_qos = reliable.clone().history(ros2_client::qos::History::KeepLast { depth: 1 });
    macro_rules! topic {
        ($t:expr, $pkg:expr, $ty:expr, $qos:expr) => {
            node.create_topic(&topics::name(&$t)?, MessageTypeName::new($pkg, $ty), &$qos)?
        };
    }
    let camera_names: Vec<String> = model.cameras.iter().map(|c| c.name.clone()).collect();
    let names = NodeTopics::resolve(ros_args, cfg.robot, &camera_names);
    let mut camera_subs = Vec::new();
    for full in &names.cameras {
        let t = topic!(full, "sensor_msgs", "Image", sensor_qos);
        camera_subs.push(node.create_subscription::<Image>(&t, Some(sensor_qos.clone()))?);
    }
    let t = topic!(names.joint_states, "sensor_msgs", "JointState", sensor_qos);
    let joint_sub = node.create_subscription::<JointState>(&t, Some(sensor_qos.clone()))?;
    let t = topic!(names.instruction, "std_msgs", "String", reliable);
    let instruction_sub = node.create_subscription::<StringMsg>(&t, Some(reliable.clone()))?;
    let clock_sub = if cfg.use_sim_time {
        let t = topic!(names.clock, "rosgraph_msgs", "Clock", sensor_qos);
        Some(node.create_subscription::<Clock>(&t, Some(sensor_qos.clone()))?)
    } else {
        None
    };
    let status_topic = topic!(names.status, "playfusion_msgs", "PolicyStatus", reliable);
    let out = Outputs {
        command: node
            .create_publisher(&topic!(names.joint_command, "std_msgs", "Float64MultiArray", command_qos), Some(command_qos.clone()))?,
        gripper: node.create_publisher(&topic!(names.gripper_command, "std_msgs", "Float64", reliable), Some(reliable.clone()))?,
        trajectory: node
            .create_publisher(&topic!(names.joint_trajectory, "trajectory_msgs", "JointTrajectory", reliable), Some(reliable.clone()))?,
        chunk: node.create_publisher(&topic!(names.action_chunk, "playfusion_msgs", "ActionChunk", reliable), Some(reliable.clone()))?,
        status: node.create_publisher(&status_topic, Some(reliable.clone()))?,
        diagnostics: node
            .create_publisher(&topic!(names.diagnostics, "diagnostic_msgs", "DiagnosticArray", reliable), Some(reliable.clone()))?,
    };
    // The node's own status, received back: proof that its DDS participant still delivers.
    let status_loopback = node.create_subscription::<PolicyStatus>(&status_topic, Some(reliable.clone()))?;
    let subs =
        Subscriptions { cameras: camera_subs, joint_states: joint_sub, instructions: instruction_sub, clock: clock_sub, status_loopback };
    let names = TopicNames { cameras: names.cameras, joint_states: names.joint_states, instruction: names.instruction };
    Ok(Endpoints { out, subs, names })
}
