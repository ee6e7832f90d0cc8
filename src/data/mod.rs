//! Play data in: rosbag2 recordings (MCAP and sqlite3) read with real libraries and decoded from CDR.
//! Built: reading and inspecting bags (`dataset inspect`), hindsight annotations with their checks,
//! import (alignment, resampling, image decoding and resizing) into a memory-mapped cache (`dataset
//! import`), window indexing, the split into training and held-out recordings (play_set.rs) and batch
//! assembly with image augmentation (batch.rs), which the trainer (src/train/) reads.

pub mod annotations;
pub mod bag;
pub mod batch;
pub mod cache;
pub mod config;
pub mod import;
pub mod inspect;
pub mod lerobot;
pub mod play_set;
pub mod synthetic;
pub mod windows;
