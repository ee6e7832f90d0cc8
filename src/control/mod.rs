//! Executing planned chunks on the arm. In: timed chunks from the policy (robot units, stamped from
//! their observation time), hold requests, the measured joint positions at start-up. Out: one command
//! per control period that never breaks the preset's joint position, velocity, acceleration and jerk
//! limits or the gripper range, and, with a workspace, never puts a checked point of the arm outside it.
//! Knows nothing of ROS or tensors.

pub mod kinematics;
pub mod limits;
pub mod observation;
pub mod prefix;
pub mod ready_pose;
pub mod robot_description;
pub mod scheduler;
pub mod stop_words;
pub mod tracking_monitor;
pub mod trajectory;
pub mod workspace;
pub mod workspace_guard;
