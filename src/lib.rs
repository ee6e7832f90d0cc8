//! playfusion: the PlayFusion method (Chen, Bahl, Pathak, CoRL 2023) as a library: the policy network
//! (`model`), its configuration (`config`) and self-describing checkpoints (`checkpoint`); play data from
//! rosbag2 (`data`) and the trainer (`train`); the chunk scheduler and limit filter (`control`) and the
//! ROS 2 node (`ros`).

pub mod bench;
pub mod checkpoint;
pub mod codebook;
pub mod config;
pub mod control;
pub mod model;
pub mod synthetic;
pub mod data;
pub mod durable;
pub mod demo;
pub mod embed;
pub mod optimizer;
pub mod plot;
pub mod ros;
pub mod train;
