//! `playfusion config --json`: the node's configuration as `serve` would resolve it from the same preset,
//! params files, `-p` overrides and remaps: its fully qualified name, every topic, every parameter and the
//! joint limits it enforces. The Python harness reads its topic names and limits from here, so the node
//! and its tests cannot disagree.

use crate::ros::parameters::node_config;
use crate::ros::ros_args::RosArgs;
use crate::ros::topics;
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
    let r = |t: &str| ros_args.resolve(t);
    let cameras: serde_json::Map<String, serde_json::Value> =
        a.cameras.iter().map(|c| (c.clone(), r(&topics::camera(c, a.cameras.len())).into())).collect();
    let v = serde_json::json!({
        "node": ros_args.fully_qualified_name(),
        "topics": {
            "joint_states": r(topics::JOINT_STATES),
            "cameras": cameras,
            "instruction": r(topics::INSTRUCTION),
            "joint_command": r(topics::JOINT_COMMAND),
            "gripper_command": r(topics::GRIPPER_COMMAND),
            "action_chunk": r(topics::ACTION_CHUNK),
            "status": r(topics::STATUS),
            "joint_trajectory": r(topics::joint_trajectory(cfg.robot)),
            "diagnostics": r(topics::DIAGNOSTICS),
            "clock": r(topics::CLOCK),
            "robot_description": r(topics::ROBOT_DESCRIPTION),
        },
        "limits": limits,
        "limit_notes": disagreements,
        "parameters": cfg,
    });
    println!("{}", serde_json::to_string_pretty(&v)?);
    Ok(())
}
