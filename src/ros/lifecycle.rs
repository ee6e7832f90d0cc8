//! The managed-node state machine of ROS 2 (design.ros2.org "Managed nodes"), with the ids and labels
//! rcl_lifecycle gives its states and transitions, so `ros2 lifecycle get/set/list` and a lifecycle
//! manager see the node as they see an rclcpp_lifecycle one. Pure: lifecycle_services.rs serves it.

use crate::msgs::messages::{LifecycleState, LifecycleTransition, TransitionDescription};

/// States: the four primary ones and the six transition states.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum State {
    Unconfigured = 1,
    Inactive = 2,
    Active = 3,
    Finalized = 4,
    Configuring = 10,
    CleaningUp = 11,
    ShuttingDown = 12,
    Activating = 13,
    Deactivating = 14,
    ErrorProcessing = 15,
}

pub const STATES: [State; 10] = [
    State::Unconfigured,
    State::Inactive,
    State::Active,
    State::Finalized,
    State::Configuring,
    State::CleaningUp,
    State::ShuttingDown,
    State::Activating,
    State::Deactivating,
    State::ErrorProcessing,
];

impl State {
    pub fn label(self) -> &'static str {
        match self {
            State::Unconfigured => "unconfigured",
            State::Inactive => "inactive",
            State::Active => "active",
            State::Finalized => "finalized",
            State::Configuring => "configuring",
            State::CleaningUp => "cleaningup",
            State::ShuttingDown => "shuttingdown",
            State::Activating => "activating",
            State::Deactivating => "deactivating",
            State::ErrorProcessing => "errorprocessing",
        }
    }

    pub fn msg(self) -> LifecycleState {
        LifecycleState { id: self as u8, label: self.label().into() }
    }
}

/// The work a requested transition asks of the node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Work {
    Configure,
    Cleanup,
    Activate,
    Deactivate,
    Shutdown,
}

/// A requested transition, resolved: its id and label, the transition state it passes through, and
/// where it lands on success and on failure (the callback's result ids are `id * 10` plus 0 or 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Step {
    pub id: u8,
    pub label: &'static str,
    pub work: Work,
    pub from: State,
    pub via: State,
    pub on_success: State,
    pub on_failure: State,
}

/// The requestable transitions (rcl_lifecycle's default state machine).
pub const STEPS: [Step; 7] = [
    step(1, "configure", Work::Configure, State::Unconfigured, State::Configuring, State::Inactive, State::Unconfigured),
    step(2, "cleanup", Work::Cleanup, State::Inactive, State::CleaningUp, State::Unconfigured, State::Inactive),
    step(3, "activate", Work::Activate, State::Inactive, State::Activating, State::Active, State::Inactive),
    step(4, "deactivate", Work::Deactivate, State::Active, State::Deactivating, State::Inactive, State::Active),
    step(5, "shutdown", Work::Shutdown, State::Unconfigured, State::ShuttingDown, State::Finalized, State::Finalized),
    step(6, "shutdown", Work::Shutdown, State::Inactive, State::ShuttingDown, State::Finalized, State::Finalized),
    step(7, "shutdown", Work::Shutdown, State::Active, State::ShuttingDown, State::Finalized, State::Finalized),
];

const fn step(id: u8, label: &'static str, work: Work, from: State, via: State, on_success: State, on_failure: State) -> Step {
    Step { id, label, work, from, via, on_success, on_failure }
}

impl Step {
    pub fn msg(&self) -> LifecycleTransition {
        LifecycleTransition { id: self.id, label: self.label.into() }
    }

    /// The callback's result transition (`transition_success` id*10, `transition_failure` id*10+1;
    /// the three shutdowns share 50 and 51).
    pub fn result(&self, success: bool) -> LifecycleTransition {
        let base = if self.work == Work::Shutdown { 50 } else { self.id * 10 };
        let (id, label) = if success { (base, "transition_success") } else { (base + 1, "transition_failure") };
        LifecycleTransition { id, label: label.into() }
    }
}

/// The transition a ChangeState request names from `current`: by label when it has one (as rcl does),
/// otherwise by id. Err says what is available from here.
pub fn resolve(current: State, request: &LifecycleTransition) -> Result<Step, String> {
    let found =
        STEPS.iter().find(|s| s.from == current && if request.label.is_empty() { s.id == request.id } else { s.label == request.label });
    found.copied().ok_or_else(|| {
        let here: Vec<&str> = available(current).map(|s| s.label).collect();
        format!(
            "no transition {:?} (id {}) from {}: available {}",
            request.label,
            request.id,
            current.label(),
            if here.is_empty() { "none".to_string() } else { here.join(", ") }
        )
    })
}

/// The transitions requestable from `current`.
pub fn available(current: State) -> impl Iterator<Item = &'static Step> {
    STEPS.iter().filter(move |s| s.from == current)
}

/// Every transition of the graph, requestable ones and callback results (`~/get_transition_graph`).
pub fn graph() -> Vec<TransitionDescription> {
    let mut out = Vec::new();
    for s in &STEPS {
        out.push(TransitionDescription { transition: s.msg(), start_state: s.from.msg(), goal_state: s.via.msg() });
        if s.work != Work::Shutdown || s.id == 5 {
            out.push(TransitionDescription { transition: s.result(true), start_state: s.via.msg(), goal_state: s.on_success.msg() });
            out.push(TransitionDescription { transition: s.result(false), start_state: s.via.msg(), goal_state: s.on_failure.msg() });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn by_label(l: &str) -> LifecycleTransition {
        LifecycleTransition { id: 0, label: l.into() }
    }

    #[test]
    fn transitions_resolve_by_label_or_id_from_their_state_only() {
        assert_eq!(resolve(State::Unconfigured, &by_label("configure")).unwrap().on_success, State::Inactive);
        assert_eq!(resolve(State::Inactive, &LifecycleTransition { id: 3, label: String::new() }).unwrap().work, Work::Activate);
        assert_eq!(resolve(State::Active, &by_label("shutdown")).unwrap().id, 7);
        let e = resolve(State::Unconfigured, &by_label("activate")).unwrap_err();
        assert!(e.contains("from unconfigured: available configure, shutdown"), "{e}");
        assert!(resolve(State::Finalized, &by_label("configure")).unwrap_err().contains("available none"));
    }

    #[test]
    fn failures_land_where_the_standard_says() {
        let configure = resolve(State::Unconfigured, &by_label("configure")).unwrap();
        assert_eq!((configure.via, configure.on_failure), (State::Configuring, State::Unconfigured));
        assert_eq!(configure.result(false), LifecycleTransition { id: 11, label: "transition_failure".into() });
        let deactivate = resolve(State::Active, &by_label("deactivate")).unwrap();
        assert_eq!((deactivate.on_success, deactivate.result(true).id), (State::Inactive, 40));
    }

    #[test]
    fn the_graph_matches_rcl_lifecycle_s_requestable_and_result_transitions() {
        let g = graph();
        assert_eq!(g.len(), 7 + 5 * 2, "7 requestable, 5 result pairs (the shutdowns share one)");
        assert!(g.iter().any(|d| d.transition.id == 51 && d.goal_state.label == "finalized"));
        assert_eq!(STATES.len(), 10);
    }
}
