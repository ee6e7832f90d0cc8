//! LeRobotDataset in and out: the format most open robot data is in (Hugging Face's LeRobot).
//! `info.rs` (meta/info.json, versions v3.0 and v2.1), `episodes.rs` (where each episode's rows and
//! frames are, and the tasks), `table.rs` (parquet through arrow-rs), `video.rs` (MP4 through FFmpeg's
//! libraries), `mapping.rs` (features to the model's state, action and cameras), `import.rs` (into the
//! training cache), `export.rs` (rosbag2 play as v3.0) and `stats.rs` (meta/stats.json).

pub mod episodes;
pub mod export;
mod export_tables;
pub mod import;
pub mod info;
pub mod mapping;
pub mod stats;
pub mod table;
pub mod video;
