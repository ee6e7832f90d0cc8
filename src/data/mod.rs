//! Play data in: rosbag2 recordings (MCAP and sqlite3) read with real libraries and decoded from CDR.
//! So far: reading and inspecting bags (`playfusion dataset inspect`) and the hindsight annotations
//! with their checks; alignment, resampling, windows and the training cache are the next steps (issue 4).

pub mod annotations;
pub mod bag;
pub mod cdr;
pub mod inspect;
