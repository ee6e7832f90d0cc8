//! `~/execute_instruction`: the playfusion_msgs/action/ExecuteInstruction server. A goal is an
//! instruction given the way the topic gives one (Shared::instruct), with feedback at 5 Hz and a result
//! that says how it ended: SUCCEEDED when the completion detector confirms the last step; ABORTED with
//! the reason (refused, preempted, time budget, tracking fault, stale inputs, limits, deactivated);
//! CANCELED after a cancel has braked the arm to a hold, as a stop word does. The rules are `judge`, a
//! pure function; the DDS side runs on a thread of its own (a tokio current-thread runtime), so a client
//! that never asks for its result holds up nothing.

use super::node_clock::NodeClock;
use super::reports::NodeState;
use super::shared_state::Shared;
use crate::msgs::convert::clean_instruction;
use crate::msgs::messages::{ExecuteInstructionFeedback as Feedback, ExecuteInstructionGoal as Goal, ExecuteInstructionResult as Outcome};
use ros2_client::action::{ActionServer, ActionServerQosPolicies, AsyncActionServer, ExecutingGoalHandle, GoalEndStatus};
use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::{ActionTypeName, Name, Node, QosProfile, ServiceMapping};
use std::cell::RefCell;
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

pub type Server = ActionServer<Goal, Outcome, Feedback>;

/// How long stale inputs may last before a goal is aborted (the watchdog already holds the arm).
const STALE_GRACE_S: f64 = 1.0;
/// The rules are checked at 20 Hz; every fourth check publishes feedback (5 Hz).
const CHECK: Duration = Duration::from_millis(50);
const FEEDBACK_EVERY: u32 = 4;
/// A cancelled goal's result waits at most this long for the arm to be holding.
const CANCEL_SETTLE: Duration = Duration::from_secs(3);

/// The action server under the node's name, with the QoS rclcpp's action servers use (status
/// transient local, so a client that joins late learns the goals' states).
pub fn create(node: &mut Node) -> anyhow::Result<Server> {
    let service = QosProfile::publisher_default()
        .reliability(Reliability::Reliable { when_full: WhenFull::Fail })
        .history(History::KeepLast { depth: 10 });
    let status = service.clone().durability(Durability::TransientLocal).history(History::KeepLast { depth: 1 });
    let qos = ActionServerQosPolicies {
        goal_service: service.clone(),
        result_service: service.clone(),
        cancel_service: service.clone(),
        feedback_publisher: service,
        status_publisher: status,
    };
    let name = Name::new(&node.fully_qualified_name(), "execute_instruction").map_err(|e| anyhow::anyhow!("action name: {e:?}"))?;
    let ty = ActionTypeName::new("playfusion_msgs", "ExecuteInstruction");
    node.create_action_server(ServiceMapping::Enhanced, &name, &ty, qos).map_err(|e| {
        anyhow::anyhow!(
            "creating the action {name}: {e:?}. Under DDS security the node's enclave must grant the action's topics: \
             an enclave made before the action existed does not; make it again with `playfusion security create-enclave KEYSTORE ENCLAVE --role node`"
        )
    })
}

/// What a goal needs to know about the node, copied out of Shared under its lock.
#[derive(Debug, Clone)]
pub struct View {
    pub state: NodeState,
    pub version: u64,
    pub refused: bool,
    pub last_error: String,
    pub step: u32,
    pub steps: u32,
    pub step_instruction: String,
    pub done_probability: f64,
    pub done: bool,
    pub chunks: u64,
    /// Tasks completed that no step asked for (inference.rs StepProgress::unasked_tasks).
    pub unasked_tasks: Vec<String>,
    /// The node takes instructions (not a managed node that is inactive).
    pub active: bool,
}

impl View {
    fn of(s: &Shared) -> Self {
        let p = s.progress.as_ref();
        Self {
            state: s.state,
            version: s.instruction_version,
            refused: s.refused_version == Some(s.instruction_version),
            last_error: s.last_error.clone(),
            step: p.map_or(0, |p| p.step as u32),
            steps: p.map_or(0, |p| p.steps as u32),
            step_instruction: p.map_or_else(String::new, |p| p.step_instruction.clone()),
            done_probability: p.map_or(f64::NAN, |p| p.done_probability),
            done: p.is_some_and(|p| p.done),
            chunks: s.counters.chunks_planned,
            unasked_tasks: p.map_or_else(Vec::new, |p| p.unasked_tasks.clone()),
            active: s.active(),
        }
    }
}

/// A goal being executed: the instruction version it set, when (the node's clock, so sim time under
/// use_sim_time, as the budget is), and its budget.
#[derive(Debug, Clone)]
pub struct Goalkeeping {
    pub version: u64,
    pub started_s: f64,
    pub budget_s: f64,
    pub chunks_at_start: u64,
    pub stale_since: Option<Instant>,
}

/// How a goal ends, and whether the arm should hold afterwards (not when another instruction took over).
#[derive(Debug, Clone, PartialEq)]
pub struct Ending {
    pub status: GoalEndStatus,
    pub reason: String,
    pub hold: bool,
}

fn aborted(reason: String, hold: bool) -> Option<Ending> {
    Some(Ending { status: GoalEndStatus::Aborted, reason, hold })
}

/// Whether the goal has ended, and how; None while it runs. `now_s`: the node's clock; `wall`: for the
/// stale-input grace (a stopped /clock must not stop it). A managed node that is deactivated aborts
/// its goal.
pub fn judge(g: &mut Goalkeeping, v: &View, now_s: f64, wall: Instant) -> Option<Ending> {
    if v.version != g.version {
        return aborted("preempted: a newer goal or an instruction on the topic replaced it".into(), false);
    }
    if !v.active {
        return aborted("the node was deactivated".into(), true);
    }
    if v.refused {
        // The planner's message already says "instruction ... refused: why".
        let reason = if v.last_error.contains("refused") { v.last_error.clone() } else { format!("refused: {}", v.last_error) };
        return aborted(reason, true);
    }
    if v.done {
        return Some(Ending { status: GoalEndStatus::Succeeded, reason: String::new(), hold: true });
    }
    match v.state {
        NodeState::TrackingError | NodeState::OutOfLimits | NodeState::WorkspaceLimit | NodeState::Fault => {
            return aborted(format!("{}: {}", v.state.name(), v.last_error), true);
        }
        NodeState::StaleInput | NodeState::WaitingForObservations | NodeState::WaitingForClock => {
            let since = *g.stale_since.get_or_insert(wall);
            if wall.duration_since(since).as_secs_f64() > STALE_GRACE_S {
                return aborted(format!("inputs stale for over {STALE_GRACE_S} s ({}): {}", v.state.name(), v.last_error), true);
            }
        }
        _ => g.stale_since = None,
    }
    if g.budget_s > 0.0 && now_s - g.started_s > g.budget_s {
        return aborted(format!("time budget of {} s ran out at step {} of {}", g.budget_s, v.step + 1, v.steps.max(1)), true);
    }
    None
}

fn outcome(g: &Goalkeeping, v: &View, now_s: f64, reason: String) -> Outcome {
    Outcome {
        reason,
        state: v.state as u8,
        state_name: v.state.name().to_string(),
        steps_completed: if v.done { v.steps } else { v.step },
        steps: v.steps,
        elapsed_s: now_s - g.started_s,
        chunks_executed: v.chunks.saturating_sub(g.chunks_at_start),
        unasked_tasks: v.unasked_tasks.clone(),
    }
}

fn feedback(g: &Goalkeeping, v: &View, now_s: f64) -> Feedback {
    Feedback {
        state: v.state as u8,
        state_name: v.state.name().to_string(),
        step: v.step,
        steps: v.steps,
        step_instruction: v.step_instruction.clone(),
        done_probability: v.done_probability,
        elapsed_s: now_s - g.started_s,
        chunks_executed: v.chunks.saturating_sub(g.chunks_at_start),
    }
}

/// Everything the server's tasks share on their one thread.
struct Context {
    server: AsyncActionServer<Goal, Outcome, Feedback>,
    shared: Arc<Mutex<Shared>>,
    clock: NodeClock,
    max_instruction_bytes: usize,
    current: RefCell<Option<(ExecutingGoalHandle<Goal>, Goalkeeping)>>,
}

impl Context {
    fn view(&self) -> View {
        View::of(&self.shared.lock().expect("state lock"))
    }

    /// Sends the result on a task of its own (it waits for the client's result request).
    fn finish(self: &Rc<Self>, handle: ExecutingGoalHandle<Goal>, status: GoalEndStatus, result: Outcome) {
        let cx = self.clone();
        tokio::task::spawn_local(async move {
            match status {
                GoalEndStatus::Succeeded => tracing::info!("goal succeeded after {:.1} s", result.elapsed_s),
                _ => tracing::info!("goal {status:?}: {}", result.reason),
            }
            if let Err(e) = cx.server.send_result_response(handle, status, result).await {
                tracing::warn!("execute_instruction: sending a result failed: {e:?}");
            }
        });
    }

    fn end_current(self: &Rc<Self>, ending: Ending, v: &View) {
        let Some((handle, g)) = self.current.borrow_mut().take() else { return };
        if ending.hold {
            let mut s = self.shared.lock().expect("state lock");
            if s.instruction_version == g.version {
                s.hold_current();
            }
        }
        self.finish(handle, ending.status, outcome(&g, v, self.clock.now_s(), ending.reason));
    }
}

/// Serves goals on a thread of its own until `stop`.
pub fn spawn(
    server: Server,
    shared: Arc<Mutex<Shared>>,
    clock: NodeClock,
    stop: Arc<AtomicBool>,
    max_instruction_bytes: usize,
) -> std::io::Result<std::thread::JoinHandle<()>> {
    std::thread::Builder::new().name("ros-action".into()).spawn(move || {
        let rt = match tokio::runtime::Builder::new_current_thread().enable_time().build() {
            Ok(rt) => rt,
            Err(e) => return tracing::error!("execute_instruction: no runtime ({e}); the action is not served"),
        };
        let cx =
            Rc::new(Context { server: AsyncActionServer::new(server), shared, clock, max_instruction_bytes, current: RefCell::new(None) });
        tokio::task::LocalSet::new().block_on(&rt, serve(cx, stop));
    })
}

async fn serve(cx: Rc<Context>, stop: Arc<AtomicBool>) {
    tokio::task::spawn_local(goals(cx.clone()));
    tokio::task::spawn_local(cancels(cx.clone()));
    let mut ticks = tokio::time::interval(CHECK);
    let mut n = 0u32;
    while !stop.load(Ordering::Relaxed) {
        ticks.tick().await;
        n = n.wrapping_add(1);
        let v = cx.view();
        let now_s = cx.clock.now_s();
        let ending = cx.current.borrow_mut().as_mut().and_then(|(_, g)| judge(g, &v, now_s, Instant::now()));
        if let Some(ending) = ending {
            cx.end_current(ending, &v);
        } else if n.is_multiple_of(FEEDBACK_EVERY) {
            let running = cx.current.borrow().as_ref().map(|(h, g)| (h.clone(), feedback(g, &v, now_s)));
            if let Some((handle, fb)) = running {
                if let Err(e) = cx.server.publish_feedback(handle, fb).await {
                    tracing::debug!("execute_instruction: feedback not sent: {e:?}");
                }
            }
        }
    }
}

/// Accepts every goal: one the node cannot take (not active, an instruction the input rules refuse)
/// ends ABORTED at once with the reason, which a client sees; a new goal preempts the running one.
async fn goals(cx: Rc<Context>) {
    loop {
        let new = match cx.server.receive_new_goal().await {
            Ok(h) => h,
            Err(e) => {
                tracing::warn!("execute_instruction: unreadable goal request ({e:?}); ignored");
                continue;
            }
        };
        let Some(goal) = cx.server.get_new_goal(new.clone()) else { continue };
        let executing = match cx.server.accept_goal(new).await {
            Ok(accepted) => cx.server.start_executing_goal(accepted).await,
            Err(e) => Err(e),
        };
        let Ok(handle) = executing else {
            tracing::warn!("execute_instruction: a goal could not be started");
            continue;
        };
        let v = cx.view();
        cx.end_current(Ending { status: GoalEndStatus::Aborted, reason: "preempted: a newer goal replaced it".into(), hold: false }, &v);
        let mut keeping = Goalkeeping {
            version: v.version,
            started_s: cx.clock.now_s(),
            budget_s: goal.time_budget_s.max(0.0),
            chunks_at_start: v.chunks,
            stale_since: None,
        };
        let refusal = if !v.active {
            Some("the node is not active (a managed node: `ros2 lifecycle set NODE activate`)".to_string())
        } else {
            match clean_instruction(&goal.instruction, cx.max_instruction_bytes) {
                Err(e) => Some(format!("refused: {e}")),
                Ok(text) if text.is_empty() => Some("refused: the instruction is empty".to_string()),
                Ok(text) => {
                    keeping.version = cx.shared.lock().expect("state lock").instruct(text);
                    None
                }
            }
        };
        match refusal {
            Some(reason) => cx.finish(handle, GoalEndStatus::Aborted, outcome(&keeping, &v, cx.clock.now_s(), reason)),
            None => *cx.current.borrow_mut() = Some((handle, keeping)),
        }
    }
}

/// A cancel of the running goal brakes the arm to a hold, then ends the goal CANCELED.
async fn cancels(cx: Rc<Context>) {
    loop {
        let request = match cx.server.receive_cancel_request().await {
            Ok(r) => r,
            Err(e) => {
                tracing::warn!("execute_instruction: unreadable cancel request ({e:?}); ignored");
                continue;
            }
        };
        let ours = cx.current.borrow().as_ref().map(|(h, _)| h.goal_id()).filter(|id| request.contains_goal(id));
        if let Err(e) = cx.server.respond_to_cancel_requests(&request, ours.into_iter()).await {
            tracing::warn!("execute_instruction: the cancel response failed: {e:?}");
        }
        if ours.is_none() {
            continue;
        }
        let Some((handle, g)) = cx.current.borrow_mut().take() else { continue };
        {
            let mut s = cx.shared.lock().expect("state lock");
            if s.instruction_version == g.version {
                s.hold_current();
            }
        }
        let settle = Instant::now();
        while settle.elapsed() < CANCEL_SETTLE && !matches!(cx.view().state, NodeState::Holding | NodeState::WaitingForInstruction) {
            tokio::time::sleep(CHECK).await;
        }
        let v = cx.view();
        cx.finish(handle, GoalEndStatus::Canceled, outcome(&g, &v, cx.clock.now_s(), "canceled: the arm holds".into()));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn view(state: NodeState) -> View {
        View {
            state,
            version: 3,
            refused: false,
            last_error: "why".into(),
            step: 0,
            steps: 2,
            step_instruction: "open the microwave".into(),
            done_probability: 0.2,
            done: false,
            chunks: 10,
            unasked_tasks: Vec::new(),
            active: true,
        }
    }

    fn keeping(budget_s: f64) -> Goalkeeping {
        Goalkeeping { version: 3, started_s: 100.0, budget_s, chunks_at_start: 4, stale_since: None }
    }

    #[test]
    fn a_goal_ends_for_the_right_reason() {
        let w = Instant::now();
        let mut g = keeping(5.0);
        assert_eq!(judge(&mut g, &view(NodeState::Running), 101.0, w), None);
        let preempted = judge(&mut g, &View { version: 4, ..view(NodeState::Running) }, 101.0, w).unwrap();
        assert!(preempted.reason.starts_with("preempted") && !preempted.hold);
        let refused = judge(&mut g, &View { refused: true, ..view(NodeState::RefusedInstruction) }, 100.1, w).unwrap();
        assert!(refused.reason == "refused: why" && refused.hold);
        let done = judge(&mut g, &View { done: true, ..view(NodeState::Running) }, 101.0, w).unwrap();
        assert_eq!(done.status, GoalEndStatus::Succeeded);
        let out = judge(&mut g, &view(NodeState::Running), 105.1, w).unwrap();
        assert!(out.reason.starts_with("time budget of 5 s"), "{}", out.reason);
        assert!(judge(&mut keeping(0.0), &view(NodeState::Running), 1e6, w).is_none(), "no budget");
        let tracking = judge(&mut g, &view(NodeState::TrackingError), 101.0, w).unwrap();
        assert!(tracking.reason.starts_with("TRACKING_ERROR: why"));
        let inactive = judge(&mut g, &View { active: false, ..view(NodeState::Running) }, 101.0, w).unwrap();
        assert!(inactive.reason.contains("deactivated"));
    }

    #[test]
    fn stale_inputs_abort_only_after_the_grace_in_wall_time() {
        let w0 = Instant::now();
        let at = |s: f64| w0 + Duration::from_secs_f64(s);
        let mut g = keeping(0.0);
        assert!(judge(&mut g, &view(NodeState::StaleInput), 100.0, at(1.0)).is_none());
        assert!(judge(&mut g, &view(NodeState::Running), 100.0, at(1.5)).is_none(), "fresh again: the grace starts over");
        assert!(judge(&mut g, &view(NodeState::StaleInput), 100.0, at(2.0)).is_none());
        let stale = judge(&mut g, &view(NodeState::StaleInput), 100.0, at(3.1)).unwrap();
        assert!(stale.reason.starts_with("inputs stale"), "{}", stale.reason);
    }

    #[test]
    fn the_result_counts_steps_and_chunks_of_this_goal() {
        let g = keeping(0.0);
        let r = outcome(&g, &View { done: true, step: 1, ..view(NodeState::Holding) }, 102.5, String::new());
        assert_eq!((r.steps_completed, r.steps, r.chunks_executed, r.state_name.as_str()), (2, 2, 6, "HOLDING"));
        assert_eq!(r.elapsed_s, 2.5);
        let r = outcome(&g, &view(NodeState::Running), 101.0, "x".into());
        assert_eq!(r.steps_completed, 0);
    }
}
