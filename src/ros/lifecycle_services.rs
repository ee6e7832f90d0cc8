//! `serve --lifecycle`: the node as a managed node. The five lifecycle_msgs services under the node's
//! name (`~/change_state`, `~/get_state`, `~/get_available_states`, `~/get_available_transitions`,
//! `~/get_transition_graph`) and `~/transition_event`, as rclcpp_lifecycle names them, on a thread of
//! their own. What each transition does to the node is `Managed` (node.rs): configure loads and checks
//! the checkpoint, the preset and the language model and starts inference; activate lets instructions
//! in and the arm move; deactivate brakes the arm to a hold and refuses instructions; cleanup stops
//! inference and unloads the policy; shutdown ends the node (braking first). A failed transition says
//! why in the log and in the status's `last_error`, and lands where the standard says (lifecycle.rs).

use super::lifecycle::{self, State, Step, Work, STATES};
use super::reports::NodeState;
use super::service_server;
use super::shared_state::Shared;
use crate::msgs::messages::*;
use ros2_client::qos::{Durability, History, Reliability, WhenFull};
use ros2_client::{Message, MessageTypeName, Name, Node, Publisher, QosProfile, Server};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// The node's side of the transitions that need more than a flag.
pub trait Managed: Send {
    /// Loads and checks what the node serves and starts inference; Err: why it cannot.
    fn configure(&mut self) -> anyhow::Result<()>;
    /// Stops inference and unloads the policy.
    fn cleanup(&mut self);
    /// Some(why) once inference has died while configured.
    fn failed(&mut self) -> Option<String>;
}

pub struct LifecycleServices {
    change: Server<ChangeStateRequest, ChangeStateResponse>,
    get_state: Server<EmptyRequest, GetStateResponse>,
    states: Server<EmptyRequest, GetAvailableStatesResponse>,
    transitions: Server<EmptyRequest, GetAvailableTransitionsResponse>,
    graph: Server<EmptyRequest, GetAvailableTransitionsResponse>,
    events: Publisher<TransitionEvent>,
    state: State,
}

const POLL: Duration = Duration::from_millis(10);
/// How long deactivate waits for the control loop to have taken the arm to a hold.
const SETTLE: Duration = Duration::from_secs(2);
/// How long the node stays up after answering a shutdown, for the reply to arrive.
const REPLY_LINGER: Duration = Duration::from_millis(500);

fn server<Req: Message + Clone + 'static, Resp: Message + 'static>(
    node: &mut Node,
    service: &str,
    ty: &str,
) -> anyhow::Result<Server<Req, Resp>> {
    service_server::create(node, service, ("lifecycle_msgs", ty))
}

impl LifecycleServices {
    pub fn create(node: &mut Node) -> anyhow::Result<Self> {
        let qos = QosProfile::publisher_default()
            .reliability(Reliability::Reliable { when_full: WhenFull::Fail })
            .durability(Durability::Volatile)
            .history(History::KeepLast { depth: 10 });
        let topic = Name::new(&node.fully_qualified_name(), "transition_event").map_err(|e| anyhow::anyhow!("transition_event: {e:?}"))?;
        let topic = node.create_topic(&topic, MessageTypeName::new("lifecycle_msgs", "TransitionEvent"), &qos)?;
        Ok(Self {
            change: server(node, "change_state", "ChangeState")?,
            get_state: server(node, "get_state", "GetState")?,
            states: server(node, "get_available_states", "GetAvailableStates")?,
            transitions: server(node, "get_available_transitions", "GetAvailableTransitions")?,
            graph: server(node, "get_transition_graph", "GetAvailableTransitions")?,
            events: node.create_publisher(&topic, Some(qos))?,
            state: State::Unconfigured,
        })
    }

    /// Serves until `stop` (a signal, or shutdown, which sets it), then cleans up.
    pub fn spawn(
        mut self,
        mut managed: Box<dyn Managed>,
        shared: Arc<Mutex<Shared>>,
        stop: Arc<AtomicBool>,
    ) -> std::io::Result<std::thread::JoinHandle<()>> {
        shared.lock().expect("state lock").managed = Some(State::Unconfigured);
        std::thread::Builder::new().name("ros-lifecycle".into()).spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                if !self.answer_one_round(managed.as_mut(), &shared, &stop) {
                    std::thread::sleep(POLL);
                }
                if matches!(self.state, State::Inactive | State::Active) {
                    if let Some(why) = managed.failed() {
                        shared.lock().expect("state lock").fault = Some(why);
                    }
                }
            }
            if matches!(self.state, State::Inactive | State::Active) {
                managed.cleanup();
            }
        })
    }

    fn answer_one_round(&mut self, managed: &mut dyn Managed, shared: &Mutex<Shared>, stop: &AtomicBool) -> bool {
        let state = self.state;
        let mut busy = answer(&self.get_state, |_| GetStateResponse { current_state: state.msg() });
        busy |= answer(&self.states, |_| GetAvailableStatesResponse { available_states: STATES.iter().map(|s| s.msg()).collect() });
        busy |= answer(&self.transitions, |_| GetAvailableTransitionsResponse {
            available_transitions: lifecycle::available(state)
                .map(|s| TransitionDescription { transition: s.msg(), start_state: s.from.msg(), goal_state: s.via.msg() })
                .collect(),
        });
        busy |= answer(&self.graph, |_| GetAvailableTransitionsResponse { available_transitions: lifecycle::graph() });
        match self.change.receive_request() {
            Ok(Some((id, request))) => {
                let success = self.change_state(&request.transition, managed, shared);
                if let Err(e) = self.change.send_response(id, ChangeStateResponse { success }) {
                    tracing::warn!("lifecycle: the change_state reply was not sent: {e:?}");
                }
                if self.state == State::Finalized {
                    // The reply must reach the client (and be repaired if lost) before the node goes.
                    std::thread::sleep(REPLY_LINGER);
                    stop.store(true, Ordering::Relaxed);
                }
                true
            }
            Ok(None) => busy,
            Err(e) => {
                tracing::warn!("lifecycle: unreadable change_state request ({e:?}); ignored");
                true
            }
        }
    }

    fn change_state(&mut self, request: &LifecycleTransition, managed: &mut dyn Managed, shared: &Mutex<Shared>) -> bool {
        let step = match lifecycle::resolve(self.state, request) {
            Ok(step) => step,
            Err(why) => {
                tracing::warn!("lifecycle: {why}");
                shared.lock().expect("state lock").last_error = format!("lifecycle: {why}");
                return false;
            }
        };
        self.publish(&step.msg(), step.from, step.via);
        set_managed(shared, step.via);
        let outcome = self.work(&step, managed, shared);
        let land = if outcome.is_ok() { step.on_success } else { step.on_failure };
        if let Err(why) = &outcome {
            let msg = format!("lifecycle: {} failed, the node is {}: {why:#}", step.label, land.label());
            tracing::warn!("{msg}");
            shared.lock().expect("state lock").last_error = msg;
        } else {
            tracing::info!("lifecycle: {} -> {}", step.label, land.label());
        }
        self.publish(&step.result(outcome.is_ok()), step.via, land);
        self.state = land;
        set_managed(shared, land);
        outcome.is_ok()
    }

    fn work(&self, step: &Step, managed: &mut dyn Managed, shared: &Mutex<Shared>) -> anyhow::Result<()> {
        match step.work {
            Work::Configure => managed.configure(),
            Work::Activate => Ok(()),
            Work::Deactivate => {
                shared.lock().expect("state lock").hold_current();
                let t0 = Instant::now();
                while t0.elapsed() < SETTLE && shared.lock().expect("state lock").state != NodeState::Inactive {
                    std::thread::sleep(POLL);
                }
                Ok(())
            }
            Work::Cleanup => {
                managed.cleanup();
                Ok(())
            }
            Work::Shutdown => {
                if step.from != State::Unconfigured {
                    managed.cleanup();
                }
                Ok(())
            }
        }
    }

    fn publish(&self, transition: &LifecycleTransition, start: State, goal: State) {
        let timestamp = SystemTime::now().duration_since(UNIX_EPOCH).map_or(0, |d| d.as_nanos() as u64);
        let event = TransitionEvent { timestamp, transition: transition.clone(), start_state: start.msg(), goal_state: goal.msg() };
        if let Err(e) = self.events.publish(event) {
            tracing::warn!("lifecycle: a transition event was not sent: {e:?}");
        }
    }
}

fn set_managed(shared: &Mutex<Shared>, state: State) {
    shared.lock().expect("state lock").managed = Some(state);
}

fn answer<Req: Message + Clone + 'static, Resp: Message + 'static>(server: &Server<Req, Resp>, respond: impl FnOnce(&Req) -> Resp) -> bool {
    service_server::answer(server, "lifecycle", respond)
}
