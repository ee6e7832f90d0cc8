//! The ROS 2 policy node (ros2-client, no ROS install needed). In: camera images, joint states and
//! instruction strings (a topic, or goals of the ExecuteInstruction action). Out: the control-rate command stream, per-chunk trajectories and metadata,
//! status and diagnostics. Tensors appear only in `inference.rs`, the node's one boundary to the model.

pub mod config;
pub mod control_loop;
pub mod dds_security;
pub mod enclave_grants;
pub mod endpoints;
pub mod execute_instruction;
pub mod hold_trajectory;
pub mod inference;
pub mod input;
pub mod lifecycle;
pub mod lifecycle_services;
pub mod live_parameters;
pub mod loop_stats;
pub mod node;
pub mod node_clock;
pub mod outputs;
pub mod parameter_bounds;
pub mod parameter_descriptors;
pub mod parameter_services;
pub mod parameters;
pub mod reports;
pub mod robot_description_topic;
pub mod ros_args;
pub mod served_policy;
pub mod service_server;
pub mod shared_state;
pub mod topics;
