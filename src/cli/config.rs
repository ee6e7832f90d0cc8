//! `playfusion config --json`: the node's configuration as `serve` would resolve it from the same preset,
//! params files, `-p` overrides and remaps: its fully qualified name, every topic, every parameter and the
//! joint limits it enforces. The Python harness reads its topic names and limits from here, so the node
//! and its tests cannot disagree.

use crate::ros::parameters::node_config;
use crate::ros::ros_args::RosArgs;
use crate::ros::topics::NodeTopics;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Node preset (a ROS 2 params file), as `serve --config`.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The model's camera names, in order (a one-camera model's topic is `camera/image_raw`).
    #[arg(long = "camera", default_value = "image")]
    cameras: Vec<String>,
    /// Print JSON (the only format; the flag is for symmetry with the other commands).
    #[arg(long)]
    json: bool,
    /// ROS arguments (everything after --ros-args), as `serve` takes them.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    ros_args: Vec<String>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let ros_args = RosArgs::parse(&a.ros_args)?;
    let files: Vec<PathBuf> = a.config.into_iter().collect();
    let cfg = node_config(&files, &ros_args)?;
    let (limits, disagreements) = cfg.limits()?;
    let t = NodeTopics::resolve(&ros_args, cfg.robot, &a.cameras);
    let cameras: serde_json::Map<String, serde_json::Value> =
        a.cameras.iter().cloned().zip(t.cameras.iter().map(|c| c.as_str().into())).collect();
    let v = serde_json::json!({
        "node": t.node,
        "topics": {
            "joint_states": t.joint_states,
            "cameras": cameras,
            "instruction": t.instruction,
            "joint_command": t.joint_command,
            "gripper_command": t.gripper_command,
            "action_chunk": t.action_chunk,
            "status": t.status,
            "joint_trajectory": t.joint_trajectory,
            "diagnostics": t.diagnostics,
            "clock": t.clock,
            "robot_description": t.robot_description,
        },
        "limits": limits,
        "limit_notes": disagreements,
        "parameters": cfg,
    });
    println!("{}", serde_json::to_string_pretty(&v)?);
    Ok(())
}
