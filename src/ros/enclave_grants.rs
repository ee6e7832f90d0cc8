//! What each participant around the node may publish and subscribe under SROS2 (security/): the
//! grants `playfusion security create-enclave --role` writes into permissions.xml, as DDS topic names
//! (ROS topic `/a/b` is DDS `rt/a/b`; service requests `rq/<node>/<service>Request`, replies `rr/...Reply`).
//!
//! Only the `operator` role may publish the instruction topic, and only the `robot` role the sensor
//! topics the policy reads; with read and write access controlled on every topic (the governance),
//! a participant outside those enclaves can neither instruct the node nor stand in for the robot.

use super::topics::NodeTopics;
use crate::security::Grant;

/// The participants of a secured deployment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Role {
    /// `playfusion serve` itself: exactly its subscriptions, publications and parameter services.
    Node,
    /// Sends instructions (topic and action) and sets parameters; reads status, diagnostics, chunks,
    /// the action's feedback and the lifecycle's events.
    Operator,
    /// Reads status, diagnostics, chunks and commands; sends nothing to the node.
    Monitor,
    /// The arm's driver (or the replay harness): publishes joint states, images, /clock and the URDF;
    /// reads the node's commands.
    Robot,
}

fn rt(topic: &str) -> String {
    format!("rt{topic}")
}

/// Every ROS 2 participant announces its nodes on `ros_discovery_info` and may log and publish
/// parameter events.
fn graph() -> Vec<String> {
    vec!["ros_discovery_info".into(), rt("/rosout"), rt("/parameter_events")]
}

pub fn grant(role: Role, t: &NodeTopics) -> Grant {
    let services_request = format!("rq{}/*Request", t.node);
    let services_reply = format!("rr{}/*Reply", t.node);
    let sensors: Vec<String> = t.cameras.iter().chain([&t.joint_states, &t.clock, &t.robot_description]).map(|x| rt(x)).collect();
    let commands: Vec<String> = [&t.joint_command, &t.gripper_command, &t.joint_trajectory].iter().map(|x| rt(x)).collect();
    // The ExecuteInstruction action's feedback and goal status, and a managed node's transition events
    // (its services, the action's included, are the `rq`/`rr` patterns below).
    let action = format!("{}/execute_instruction/_action", t.node);
    let node_events = [format!("{action}/feedback"), format!("{action}/status"), format!("{}/transition_event", t.node)];
    let mut reports: Vec<String> = [&t.status, &t.diagnostics, &t.action_chunk].iter().map(|x| rt(x)).collect();
    reports.extend(node_events.iter().map(|x| rt(x)));
    let (mut publish, mut subscribe) = (graph(), graph());
    match role {
        Role::Node => {
            publish.extend(commands.iter().chain(&reports).cloned());
            publish.push(services_reply);
            subscribe.extend(sensors);
            subscribe.push(rt(&t.instruction));
            subscribe.push(rt(&t.status)); // its own status, read back (endpoints.rs)
            subscribe.push(services_request);
        }
        Role::Operator => {
            publish.push(rt(&t.instruction));
            publish.push(services_request);
            subscribe.extend(reports);
            subscribe.push(services_reply);
        }
        Role::Monitor => {
            subscribe.extend(reports.into_iter().chain(commands));
        }
        Role::Robot => {
            publish.extend(sensors);
            subscribe.extend(commands);
        }
    }
    Grant { publish, subscribe }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::config::Robot;
    use crate::ros::ros_args::RosArgs;

    fn topics(args: &str) -> NodeTopics {
        let a = RosArgs::parse(&args.split_whitespace().map(String::from).collect::<Vec<_>>()).unwrap();
        NodeTopics::resolve(&a, Robot::Fr3, &["image".into()])
    }

    #[test]
    fn only_the_operator_may_publish_instructions_and_only_the_robot_sensor_data() {
        let t = topics("--ros-args -r __ns:=/robot2 -r joint_states:=/franka/joint_states");
        let instruction = "rt/robot2/playfusion/instruction".to_string();
        for role in [Role::Node, Role::Operator, Role::Monitor, Role::Robot] {
            let g = grant(role, &t);
            assert_eq!(g.publish.contains(&instruction), role == Role::Operator, "{role:?}");
            assert_eq!(g.publish.contains(&"rt/franka/joint_states".to_string()), role == Role::Robot, "{role:?}");
            assert_eq!(g.publish.contains(&"rt/robot2/playfusion/joint_command".to_string()), role == Role::Node, "{role:?}");
        }
        let node = grant(Role::Node, &t);
        assert!(node.subscribe.contains(&instruction) && node.subscribe.contains(&"rt/robot2/camera/image_raw".to_string()));
        assert!(node.publish.contains(&"rr/robot2/playfusion/*Reply".to_string()));
        let feedback = "rt/robot2/playfusion/execute_instruction/_action/feedback".to_string();
        assert!(node.publish.contains(&feedback) && grant(Role::Operator, &t).subscribe.contains(&feedback));
        assert!(node.publish.contains(&"rt/robot2/playfusion/transition_event".to_string()));
    }
}
