//! Repeats of one log message from a noisy dependency pass once per interval; the rest are counted.
//! RustDDS logs one line per rejected packet: an unauthenticated participant on a secured domain sends
//! several a second, and a secured participant's own loopback one per sample. Without a limit, anyone on
//! the network could fill the node's log.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Mutex;
use std::time::{Duration, Instant};
use tracing::field::{Field, Visit};
use tracing::{Event, Level, Metadata};
use tracing_log::NormalizeEvent;
use tracing_subscriber::layer::{Context, Filter};

static SUPPRESSED: AtomicU64 = AtomicU64::new(0);

/// Log events held back so far, in this process.
pub fn suppressed() -> u64 {
    SUPPRESSED.load(Ordering::Relaxed)
}

/// Messages are told apart by their target and first 48 characters, digits dropped (GUIDs and counts
/// come later in RustDDS's lines); at most this many are remembered.
const HEAD_CHARS: usize = 48;
const MAX_KEYS: usize = 1024;

pub struct RepeatLimiter {
    target_prefix: &'static str,
    interval: Duration,
    last_passed: Mutex<HashMap<(String, String), Instant>>,
}

impl RepeatLimiter {
    /// Limits WARN and ERROR events whose target starts with `target_prefix` to one per message per `interval`.
    pub fn new(target_prefix: &'static str, interval: Duration) -> Self {
        Self { target_prefix, interval, last_passed: Mutex::new(HashMap::new()) }
    }

    /// Whether an event with this target and message goes out now.
    fn pass(&self, target: &str, message: &str, now: Instant) -> bool {
        let head: String = message.chars().filter(|c| !c.is_ascii_digit()).take(HEAD_CHARS).collect();
        let mut last = self.last_passed.lock().expect("log limiter lock");
        if last.len() >= MAX_KEYS {
            last.clear();
        }
        let key = (target.to_string(), head);
        match last.get(&key) {
            Some(&t) if now.duration_since(t) < self.interval => {
                SUPPRESSED.fetch_add(1, Ordering::Relaxed);
                false
            }
            _ => {
                last.insert(key, now);
                true
            }
        }
    }
}

struct Message(String);

impl Visit for Message {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            self.0 = format!("{value:?}");
        }
    }
}

impl<S> Filter<S> for RepeatLimiter {
    fn enabled(&self, _: &Metadata<'_>, _: &Context<'_, S>) -> bool {
        true
    }

    fn event_enabled(&self, event: &Event<'_>, _: &Context<'_, S>) -> bool {
        // RustDDS logs through the `log` crate: the record's own target is in the normalized metadata.
        let normalized = event.normalized_metadata();
        let meta = normalized.as_ref().unwrap_or_else(|| event.metadata());
        if !meta.target().starts_with(self.target_prefix) || *meta.level() > Level::WARN {
            return true;
        }
        let mut message = Message(String::new());
        event.record(&mut message);
        self.pass(meta.target(), &message.0, Instant::now())
    }
}

#[cfg(test)]
#[test]
fn a_repeated_message_passes_once_per_interval_and_the_rest_are_counted() {
    let limiter = RepeatLimiter::new("rustdds", Duration::from_secs(5));
    let t0 = Instant::now();
    let before = suppressed();
    let line = |guid: u32| format!("Received an unprotected message from {guid:08}");
    assert!(limiter.pass("rustdds::rtps", &line(1), t0));
    assert!(!limiter.pass("rustdds::rtps", &line(2), t0 + Duration::from_secs(1)), "the same message with other digits");
    assert!(limiter.pass("rustdds::rtps", "Could not find a remote EndpointCryptoHandle", t0), "another message");
    assert!(limiter.pass("rustdds::discovery", &line(3), t0), "another target");
    assert!(limiter.pass("rustdds::rtps", &line(4), t0 + Duration::from_secs(6)), "the next interval");
    assert!(suppressed() > before);
}
