//! playfusion: the PlayFusion method (Chen, Bahl, Pathak, CoRL 2023) as a library. Layers, each using
//! only the ones above it in this list:
//! - `util`: statistics, process memory, PNG plots, all-or-nothing files;
//! - `msgs`: ROS 2 message structs, CDR and conversions, as plain data;
//! - `model`: the policy network, its configuration and the samplers; `checkpoint`: self-describing files;
//! - `data`: play from rosbag2 into the training cache; `optimizer` and `train`: the trainer;
//! - `control`: the chunk scheduler and limit filter (no ROS, no tensors);
//! - `security`: SROS2 keystores: certificates, governance and permissions, signed (no ROS);
//! - `ros`: the ROS 2 node; `annotate`: the local web tool for hindsight annotation (no ROS);
//! - `cli`: one file per `playfusion` command.

pub mod annotate;
pub mod checkpoint;
pub mod cli;
pub mod control;
pub mod data;
pub mod distributed;
pub mod model;
pub mod msgs;
pub mod optimizer;
pub mod ros;
pub mod security;
pub mod train;
pub mod util;
