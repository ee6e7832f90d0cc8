//! Small tools the other layers share, with no dependency on any of them: summary statistics
//! (`stats`), process memory (`memory`) and threads (`threads`), PNG plots (`plot`) and files written all-or-nothing (`durable`).

pub mod durable;
pub mod memory;
pub mod plot;
pub mod stats;
pub mod threads;
