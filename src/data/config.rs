//! The dataset's configuration (config/dataset/*.yaml): which bags and annotations to read, which
//! topics carry the cameras, joint states and commands, and the policy period they are resampled to.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// What to read from the bags (config/dataset/*.yaml).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DatasetConfig {
    /// Bag folders or files, relative to this file.
    pub bags: Vec<PathBuf>,
    /// Hindsight annotations, relative to this file.
    pub annotations: PathBuf,
    /// Camera name -> (topic, height, width); raw sensor_msgs/Image or CompressedImage (JPEG, PNG).
    pub cameras: BTreeMap<String, CameraStream>,
    pub joint_states_topic: String,
    /// Commanded arm targets (std_msgs/Float64MultiArray, arm joints in `arm_joint_names` order).
    pub command_topic: String,
    /// Commanded gripper width (std_msgs/Float64); absent: the measured width is the target.
    pub gripper_command_topic: Option<String>,
    pub arm_joint_names: Vec<String>,
    pub gripper_joint_names: Vec<String>,
    /// Policy period the streams are resampled to, s.
    pub dt_s: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraStream {
    pub topic: String,
    pub height: u32,
    pub width: u32,
}
