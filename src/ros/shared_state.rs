//! What the input threads and the control loop share under one lock: the observation buffer, the
//! current instruction, counters and the last error, plus rate-limited warnings (one line per kind per
//! interval, with the count of those suppressed, so a flood of bad messages never floods the log).

use super::inference::StepProgress;
use super::lifecycle::State as LifecycleState;
use super::reports::{Counters, NodeState};
use crate::control::observation::ObservationBuffer;
use crate::model::instruction_index::Nearest;
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// What a rate-limited warning is about: each kind has its own interval.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum WarningKind {
    /// A message refused at the input (bad shape, values, size or stamp).
    Rejected(Input),
    /// A sample the middleware could not deserialise.
    Undecodable,
    /// The planner refused the instruction (too far from every training instruction).
    RefusedInstruction,
    /// Inference failed for one chunk.
    Inference,
    /// A chunk arrived too late to use.
    StaleChunk,
    /// The observation watchdog holds the arm.
    Watchdog,
    /// Commanded and measured joints drifted apart.
    Tracking,
    /// The workspace refused a step: the arm braked before a boundary.
    Workspace,
    /// The completion detector saw a task done that no step asked for.
    UnaskedTask,
    /// The observation window could not be assembled.
    Window,
}

/// Warnings of one kind at most once per interval, with the count of those suppressed.
pub struct WarnLimiter {
    interval_s: f64,
    last: HashMap<WarningKind, (Instant, u64)>,
}

impl WarnLimiter {
    pub fn new(interval_s: f64) -> Self {
        Self { interval_s, last: HashMap::new() }
    }

    pub fn warn(&mut self, kind: WarningKind, msg: &str) {
        let now = Instant::now();
        let e = self.last.entry(kind).or_insert((now - Duration::from_secs(3600), 0));
        if now.duration_since(e.0).as_secs_f64() >= self.interval_s {
            tracing::warn!("{msg} ({} similar suppressed)", e.1);
            *e = (now, 0);
        } else {
            e.1 += 1;
        }
    }
}

/// Which input a rejected message came in on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Input {
    Image,
    JointState,
    Instruction,
}

impl Input {
    fn name(self) -> &'static str {
        match self {
            Input::Image => "image",
            Input::JointState => "joint state",
            Input::Instruction => "instruction",
        }
    }
}

pub struct Shared {
    pub buffer: ObservationBuffer,
    /// The current instruction and how many instructions were accepted so far.
    pub instruction: Option<String>,
    pub instruction_version: u64,
    /// The instruction version the planner refused (too far from every training instruction).
    pub refused_version: Option<u64>,
    /// The current instruction's nearest training instruction, once the planner has seen it.
    pub nearest: Option<Nearest>,
    /// The step of the instruction the latest chunk executes (inference.rs).
    pub progress: Option<StepProgress>,
    pub counters: Counters,
    pub last_error: String,
    pub warn: WarnLimiter,
    /// Statuses published since the node last received one of its own back (the DDS liveness check).
    pub statuses_without_loopback: u64,
    /// The node's state as the control loop last decided it (the action server reports it).
    pub state: NodeState,
    /// The arm holds while this is the instruction version (a goal cancelled, done or out of time)
    /// until a new instruction arrives, as after a stop word.
    pub hold_version: Option<u64>,
    /// A managed node's lifecycle state (serve --lifecycle); None when the node is not managed.
    pub managed: Option<LifecycleState>,
    /// An unrecoverable fault found outside the control loop (a managed node's inference died).
    pub fault: Option<String>,
}

impl Shared {
    pub fn new(buffer: ObservationBuffer, counters: Counters, warn_interval_s: f64) -> Self {
        Self {
            buffer,
            instruction: None,
            instruction_version: 0,
            refused_version: None,
            nearest: None,
            progress: None,
            counters,
            last_error: String::new(),
            warn: WarnLimiter::new(warn_interval_s),
            statuses_without_loopback: 0,
            state: NodeState::WaitingForObservations,
            hold_version: None,
            managed: None,
            fault: None,
        }
    }

    /// Whether instructions may run: always, unless the node is managed and not active.
    pub fn active(&self) -> bool {
        self.managed.is_none_or(|m| m == LifecycleState::Active)
    }

    /// Makes `text` (already cleaned) the current instruction, from the topic or a goal; returns its version.
    pub fn instruct(&mut self, text: String) -> u64 {
        tracing::info!("instruction: {text:?}");
        self.instruction = Some(text);
        self.instruction_version += 1;
        self.counters.instructions_accepted += 1;
        self.nearest = None;
        self.progress = None;
        self.instruction_version
    }

    /// Holds the arm on the current instruction until a new one arrives.
    pub fn hold_current(&mut self) {
        self.hold_version = Some(self.instruction_version);
    }

    /// Counts a rejected message, warns (rate-limited) and makes it the last error.
    pub fn reject(&mut self, input: Input, msg: String) {
        match input {
            Input::Image => self.counters.rejected_images += 1,
            Input::JointState => self.counters.rejected_joint_states += 1,
            Input::Instruction => self.counters.rejected_instructions += 1,
        }
        self.warn.warn(WarningKind::Rejected(input), &msg);
        self.last_error = msg;
    }

    /// Counts a message stamped `ahead_ms` ahead of the node's clock, beyond `max_ms`, as rejected.
    pub fn reject_future_stamp(&mut self, input: Input, source: &str, ahead_ms: f64, max_ms: f64) {
        self.counters.future_stamps += 1;
        self.reject(
            input,
            format!(
                "{source}: stamped {ahead_ms:.0} ms ahead of the node's clock (max_future_stamp_ms {max_ms}); {} dropped",
                input.name()
            ),
        );
    }

    /// Counts a sample the middleware could not deserialise.
    pub fn undecodable(&mut self, topic: &str, error: &str) {
        self.counters.undecodable_messages += 1;
        let msg = format!("{topic}: a message could not be decoded ({error}); dropped");
        self.warn.warn(WarningKind::Undecodable, &msg);
        self.last_error = msg;
    }
}
