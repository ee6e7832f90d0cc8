//! Training on several processes with libtorch's own distributed engine, c10d. `world` reads the
//! launcher's environment (`torchrun`, SLURM or Kubernetes set-ups that export `RANK`, `WORLD_SIZE`,
//! `MASTER_ADDR`, `MASTER_PORT`) and `process_group` is the thin binding to c10d's Gloo process group
//! (`c10d_shim.cpp`, compiled by build.rs against the torch wheel tch links). What the trainer does with
//! them is `train/data_parallel.rs`. This module knows nothing of models or ROS.

pub mod process_group;
pub mod world;

pub use process_group::{DistributedError, ProcessGroup};
pub use world::World;
