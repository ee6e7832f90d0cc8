//! Play data in: rosbag2 recordings (MCAP and sqlite3) read with real libraries and decoded from CDR.
//! Built: reading and inspecting bags (`dataset inspect`), hindsight annotations with their checks,
//! import (alignment, resampling, image decoding and resizing) into a memory-mapped cache (`dataset
//! import`), and window indexing. Next (issue 4): image augmentation, the train/validation split and the
//! trainer that reads windows from the cache.

pub mod annotations;
pub mod bag;
pub mod cache;
pub mod cdr;
pub mod import;
pub mod inspect;
pub mod windows;
