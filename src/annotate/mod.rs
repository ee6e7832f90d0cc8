//! `playfusion annotate`: hindsight language annotation of play in a local web page. `recording.rs`
//! (frames and joint signals of a bag), `proposals.rs` (boundaries from gripper events and pauses),
//! `completion.rs` (ends where a completion detector says a task became done),
//! `session.rs` (the annotations file: checks, atomic saves), `suggest.rs` (nearest instructions by
//! MiniLM), `server.rs` (axum), and `page/` (the page: plain HTML, CSS and JavaScript, no build step).

pub mod completion;
pub mod proposals;
pub mod recording;
pub mod server;
pub mod session;
pub mod suggest;
