//! `playfusion serve`: the ROS 2 policy node, configured from a preset, `--params-file`s and `-p`
//! overrides in ROS order.

use crate::ros::node::{serve, ServeOptions};
use crate::ros::parameters::node_config;
use crate::ros::ros_args::RosArgs;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Node preset, a ROS 2 params file applied before any --params-file, e.g.
    /// config/node/franka_fr3.yaml. Without one the node starts from the built-in defaults.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Policy checkpoint (.safetensors).
    #[arg(long)]
    checkpoint: PathBuf,
    /// Completion detector (`playfusion train-completion`): compound instructions ("A, then B")
    /// run one step at a time, moving on when the detector sees the step done.
    #[arg(long)]
    completion_detector: Option<PathBuf>,
    /// Stop after this many seconds (for tests and benchmarks).
    #[arg(long)]
    run_for_s: Option<f64>,
    /// Write control-loop timing statistics (JSON) here on exit.
    #[arg(long)]
    stats_json: Option<PathBuf>,
    /// Start as a managed (lifecycle) node, unconfigured: `ros2 lifecycle set NODE configure` loads
    /// the policy, `activate` lets instructions move the arm, `deactivate` brakes to a hold
    /// (docs/lifecycle.md).
    #[arg(long)]
    lifecycle: bool,
    /// ROS arguments (everything after --ros-args).
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    ros_args: Vec<String>,
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let ros_args = RosArgs::parse(&a.ros_args)?;
    let files: Vec<PathBuf> = a.config.into_iter().collect();
    let config = node_config(&files, &ros_args)?;
    let origin = files.iter().chain(&ros_args.params_files).map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ");
    let config_origin = if origin.is_empty() { "the default parameters".to_string() } else { origin };
    let (checkpoint, completion_detector, run_for_s, stats_json) = (a.checkpoint, a.completion_detector, a.run_for_s, a.stats_json);
    serve(ServeOptions {
        config,
        config_origin,
        checkpoint,
        completion_detector,
        ros_args,
        run_for_s,
        stats_json,
        lifecycle: a.lifecycle,
    })?;
    Ok(())
}
