//! Small tools the other layers share, with no dependency on any of them: summary statistics
//! (`stats`), process memory (`memory`, and libtorch's cache of large blocks: `large_block_cache`),
//! threads (`threads`), a limit on repeated log lines (`log_limiter`), PNG plots (`plot`) and files
//! written all-or-nothing (`durable`).

pub mod durable;
pub mod large_block_cache;
pub mod log_limiter;
pub mod memory;
pub mod plot;
pub mod stats;
pub mod threads;
