//! The control loop: once per control period on the node's clock it takes the plans that arrived,
//! decides the node's state from the inputs, the instruction and the tracking monitor, asks for a new
//! plan when one is due, ticks the chunk scheduler and publishes its command. It never waits on
//! inference. A stream starts from the latest measured pose (and not at all from one outside the
//! limits); a stop word, stale inputs or a refused instruction hold; a tracking error brakes and stops
//! the stream; an unrecoverable fault (the inference thread died, DDS stopped delivering) and every
//! exit (SIGINT/SIGTERM, --run-for-s) brake the stream to rest, within `exit_brake_timeout_s`.

use super::config::NodeConfig;
use super::hold_trajectory::HoldTrajectory;
use super::inference::{Outcome, Plan, Request, RequestSlot, StepProgress};
use super::live_parameters::LiveParameters;
use super::loop_stats::LoopStats;
use super::node_clock::{NodeClock, Pacer, Tick};
use super::outputs::Outputs;
use super::reports::{NodeState, Reporter, SharedReport};
use super::shared_state::{Shared, WarningKind};
use crate::control::limits::ArmLimits;
use crate::control::scheduler::{ChunkScheduler, SchedulerConfig};
use crate::control::stop_words::StopWords;
use crate::control::tracking_monitor::TrackingMonitor;
use crate::control::trajectory::ChunkError;
use crate::control::workspace_guard::WorkspaceGuard;
use crate::model::config::ModelConfig;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Mutex};
use std::time::{Duration, Instant};

/// Sim time going back by more than this is a restart of the simulation.
const CLOCK_BACK_S: f64 = 0.1;

/// What the loop reads and writes besides its own state.
pub struct LoopIo<'a> {
    pub out: &'a Outputs,
    pub shared: &'a Mutex<Shared>,
    pub clock: &'a NodeClock,
    pub slot: &'a RequestSlot,
    pub plans: &'a mpsc::Receiver<anyhow::Result<Outcome>>,
    pub stop: &'a AtomicBool,
    /// The parameters `ros2 param set` may change while running.
    pub live: &'a Mutex<LiveParameters>,
}

/// RustDDS's threads, by the names /proc shows (15 bytes), and what they are.
const DDS_THREADS: [(&str, &str); 2] = [("RustDDS Partici", "participant event loop"), ("RustDDS discove", "discovery")];

pub struct ControlLoop<'a> {
    cfg: &'a NodeConfig,
    model: &'a ModelConfig,
    io: LoopIo<'a>,
    lim: ArmLimits,
    /// This loop's copy of the live parameters (synced when their version changes).
    live: LiveParameters,
    stop_words: StopWords,
    reporter: Reporter,
    pub stats: LoopStats,
    pacer: Pacer,
    /// The command stream; None while nothing is streamed (before the first task, after a tracking
    /// error or a sim reset): the next one starts from the measured pose.
    scheduler: Option<ChunkScheduler>,
    monitor: TrackingMonitor,
    planned_version: u64,
    /// t_obs of the last planning request (fresh frames are those newer than it).
    planned_t_obs: f64,
    in_flight: bool,
    latency_s: f64,
    submitted_at: f64,
    last_inference_ms: f64,
    state: NodeState,
    last_gripper: f64,
    last_now: Option<f64>,
    window_failing_since: Option<f64>,
    /// The current hold's braking trajectory (output: trajectory | both), written until one goes out.
    hold_trajectory: HoldTrajectory,
    /// The instruction version during which the tracking monitor stopped the arm.
    tracking_fault_version: Option<u64>,
    fault: Option<String>,
    /// What the watchdog last wrote to `last_error`: its own reason may be refreshed, any other
    /// writer's newer one is kept.
    watchdog_said: String,
    /// The participant is secured: its own status cannot come back (RustDDS 0.15 does not deliver
    /// between a secured participant's own writer and reader), so liveness watches RustDDS's threads.
    pub secured_dds: bool,
    /// statuses_without_loopback when RustDDS's threads were last looked for.
    thread_checked_at: u64,
    /// The workspace every new stream is held to (node config `workspace`); None: off.
    pub workspace: Option<WorkspaceGuard>,
    /// The current stream's refused steps already counted.
    workspace_stops_seen: u64,
    /// Plans received and not yet released (inference_delay_ms), with their release time.
    delayed: std::collections::VecDeque<(f64, anyhow::Result<Outcome>)>,
}

impl<'a> ControlLoop<'a> {
    /// `names`: the checkpoint's path and the node's fully qualified name, for status and diagnostics.
    pub fn new(cfg: &'a NodeConfig, model: &'a ModelConfig, io: LoopIo<'a>, limits: ArmLimits, names: (&str, &str)) -> Self {
        let live = io.live.lock().expect("parameter lock").clone();
        Self {
            live,
            cfg,
            model,
            io,
            lim: limits,
            stop_words: StopWords::new(&cfg.stop_words),
            reporter: Reporter::new(cfg, model, names.0, names.1),
            stats: LoopStats::default(),
            pacer: Pacer::new(Duration::from_secs_f64(1.0 / cfg.control_rate_hz)),
            scheduler: None,
            monitor: TrackingMonitor::new(cfg.tracking.clone()),
            planned_version: 0,
            planned_t_obs: f64::NEG_INFINITY,
            in_flight: false,
            latency_s: 0.2,
            submitted_at: 0.0,
            last_inference_ms: 0.0,
            state: NodeState::WaitingForObservations,
            last_gripper: f64::NAN,
            last_now: None,
            window_failing_since: None,
            hold_trajectory: HoldTrajectory::default(),
            tracking_fault_version: None,
            fault: None,
            watchdog_said: String::new(),
            secured_dds: false,
            thread_checked_at: 0,
            delayed: std::collections::VecDeque::new(),
            workspace: None,
            workspace_stops_seen: 0,
        }
    }

    /// Runs until a signal, `run_for_s` or a fault, then brakes to rest. Err: the fault.
    pub fn run(&mut self, run_for_s: Option<f64>) -> anyhow::Result<()> {
        let started = Instant::now();
        while !self.io.stop.load(Ordering::Relaxed) && run_for_s.is_none_or(|d| started.elapsed().as_secs_f64() < d) && self.fault.is_none()
        {
            let tick = self.pacer.wait(self.io.clock, self.io.stop, &mut self.stats);
            self.iterate(tick == Tick::Control);
        }
        self.brake_to_rest();
        match &self.fault {
            Some(f) => Err(anyhow::anyhow!("{f}")),
            None => Ok(()),
        }
    }

    fn iterate(&mut self, control_tick: bool) {
        let woke = Instant::now();
        self.sync_live();
        let now = self.io.clock.now_s();
        let shared = self.io.shared;
        let mut guard = shared.lock().expect("state lock");
        let s = &mut *guard;
        self.stats.lock_ms_max = self.stats.lock_ms_max.max(woke.elapsed().as_secs_f64() * 1e3);
        if self.io.clock.started() {
            self.follow_clock(s, now);
            self.receive_plans(s, now);
            self.check_liveness(s);
            self.state = self.decide(s, now);
        } else {
            self.state = NodeState::WaitingForClock;
        }
        s.state = self.state;
        let report = self.reporter.due().then(|| SharedReport::of(s));
        drop(guard);
        if control_tick && self.io.clock.started() {
            self.command(now);
        }
        if let Some(report) = report {
            let snap = report.snapshot(now, self.state, self.last_inference_ms);
            if self.reporter.publish_due(&self.io.out.status, &self.io.out.diagnostics, &snap) {
                shared.lock().expect("state lock").statuses_without_loopback += 1;
            }
        }
        self.stats.iteration_ms_max = self.stats.iteration_ms_max.max(woke.elapsed().as_secs_f64() * 1e3);
    }

    /// Sim time that goes back (a sim reset) clears plans and observations: the stream restarts from
    /// the new measured pose once fresh observations arrive.
    fn follow_clock(&mut self, s: &mut Shared, now: f64) {
        if let Some(last) = self.last_now {
            if self.cfg.use_sim_time && now < last - CLOCK_BACK_S {
                let msg = format!("/clock went back from {last:.3} s to {now:.3} s (a simulation reset): plans and observations cleared, the stream restarts from the measured pose");
                tracing::warn!("{msg}");
                s.buffer.clear();
                s.last_error = msg;
                self.scheduler = None;
                self.in_flight = false;
                self.delayed.clear();
                self.planned_version = 0;
                self.planned_t_obs = f64::NEG_INFINITY;
                self.tracking_fault_version = None;
                self.window_failing_since = None;
            }
        }
        self.last_now = Some(now);
    }

    fn receive_plans(&mut self, s: &mut Shared, now: f64) {
        loop {
            match self.io.plans.try_recv() {
                Ok(result) => self.delayed.push_back((now + self.cfg.inference_delay_ms / 1e3, result)),
                Err(mpsc::TryRecvError::Empty) => break,
                Err(mpsc::TryRecvError::Disconnected) => {
                    let msg = "the inference thread stopped (see its error above): the stream brakes to rest and the node exits non-zero; restart it".to_string();
                    s.last_error = msg.clone();
                    self.fault = Some(msg);
                    break;
                }
            }
        }
        while self.delayed.front().is_some_and(|(release, _)| *release <= now) {
            let (_, result) = self.delayed.pop_front().expect("checked");
            self.in_flight = false;
            self.take_plan(s, now, result);
        }
    }

    fn take_plan(&mut self, s: &mut Shared, now: f64, result: anyhow::Result<Outcome>) {
        match result {
            Ok(Outcome::Refused(r)) if s.instruction.as_deref() == Some(r.instruction.as_str()) => {
                let msg = r.to_string();
                s.refused_version = Some(s.instruction_version);
                s.nearest = r.nearest();
                s.counters.refused_instructions += 1;
                s.warn.warn(WarningKind::RefusedInstruction, &msg);
                s.last_error = msg;
            }
            Ok(Outcome::Planned(plan)) if s.instruction.as_deref() == Some(plan.instruction.as_str()) => {
                s.nearest = plan.nearest.clone();
                count_unasked(s, &plan.progress);
                s.counters.step_retries += u64::from(plan.progress.retries.saturating_sub(s.progress.as_ref().map_or(0, |p| p.retries)));
                s.progress = Some(plan.progress.clone());
                // On the node's clock (sim time under use_sim_time), which is what re-planning is timed on.
                self.latency_s = 0.8 * self.latency_s + 0.2 * (now - self.submitted_at).max(plan.inference_ms / 1e3);
                self.last_inference_ms = plan.inference_ms;
                self.accept_plan(s, now, &plan);
            }
            Ok(_) => {} // planned for an instruction that has since changed
            Err(e) => {
                s.counters.plan_errors += 1;
                let msg = format!("inference failed: {e}");
                s.warn.warn(WarningKind::Inference, &msg);
                s.last_error = msg;
            }
        }
    }

    fn accept_plan(&mut self, s: &mut Shared, now: f64, plan: &Plan) {
        let Some(sch) = self.scheduler.as_mut() else { return };
        // A chunk observed after "now" was planned before a clock reset.
        let from_the_future = plan.chunk.t_obs_s > now + self.cfg.max_future_stamp_ms / 1e3;
        let seam = sch.seam(&plan.chunk, now);
        let streaming = !sch.is_holding(); // a first chunk meets a hold, not another chunk
        let accepted = if from_the_future {
            Err(ChunkError::Expired { t_obs_s: plan.chunk.t_obs_s, end_s: plan.chunk.end_s(), now_s: now })
        } else {
            sch.accept(plan.chunk.clone(), now)
        };
        match accepted {
            Ok(()) => {
                s.counters.chunks_planned += 1;
                self.stats.chunk((now - plan.chunk.t_obs_s) * 1e3, plan.inference_ms);
                if streaming {
                    self.stats.seam(seam, plan.frozen_steps);
                }
                let t_pub = Instant::now();
                self.io.out.publish_chunk(self.cfg, self.model, plan, seam);
                if self.cfg.output.trajectory() {
                    let preview = sch.preview(now, plan.chunk.end_s() - now, plan.chunk.dt_s);
                    // A refused write leaves the controller on the last plan's trajectory, which the
                    // next chunk's replaces; a hold's is sent again until it goes out (`command`).
                    let _ = self.io.out.publish_trajectory(self.cfg, &preview, now);
                }
                self.stats.chunk_publish_ms_max = self.stats.chunk_publish_ms_max.max(t_pub.elapsed().as_secs_f64() * 1e3);
            }
            Err(e @ ChunkError::Expired { .. }) => {
                s.counters.stale_chunks += 1;
                let msg = format!("{e}");
                s.warn.warn(WarningKind::StaleChunk, &msg);
                s.last_error = msg;
            }
            Err(e) => {
                s.counters.plan_errors += 1;
                s.last_error = format!("policy produced an unusable chunk: {e}");
            }
        }
    }

    /// A participant whose DDS event loop died publishes into the void and hears nothing: the node's
    /// own status stops coming back.
    fn check_liveness(&mut self, s: &mut Shared) {
        if self.secured_dds {
            return self.check_dds_threads(s);
        }
        let allowed = (self.cfg.dds_liveness_timeout_s * self.cfg.status_rate_hz).ceil() as u64;
        if self.cfg.dds_liveness_timeout_s > 0.0 && s.statuses_without_loopback > allowed.max(3) {
            let msg = format!(
                "DDS stopped delivering: {} statuses published without receiving one back (dds_liveness_timeout_s {}); the middleware's event loop has died (RustDDS's error above says why): braking and exiting non-zero so a supervisor restarts the node",
                s.statuses_without_loopback, self.cfg.dds_liveness_timeout_s
            );
            s.last_error = msg.clone();
            self.fault = Some(msg);
        }
    }

    /// RustDDS's event loop and discovery end their threads when a poll fails (anything but EINTR,
    /// which vendor/rustdds retries), so a missing one is the dead middleware; looked for once per
    /// published status, not per tick.
    fn check_dds_threads(&mut self, s: &mut Shared) {
        if self.cfg.dds_liveness_timeout_s <= 0.0 || s.statuses_without_loopback == self.thread_checked_at {
            return;
        }
        self.thread_checked_at = s.statuses_without_loopback;
        if let Some(gone) = DDS_THREADS.iter().find(|(name, _)| crate::util::threads::count_named(name) == 0) {
            let msg = format!("DDS stopped delivering: the RustDDS {} thread has ended (RustDDS's error above says why): braking and exiting non-zero so a supervisor restarts the node", gone.1);
            s.last_error = msg.clone();
            self.fault = Some(msg);
        }
    }

    fn hold(&mut self) {
        if let Some(sch) = self.scheduler.as_mut() {
            sch.hold();
        }
    }

    /// Takes up parameters set while running: the watchdog age at once, a new blend from the next chunk.
    fn sync_live(&mut self) {
        let live = self.io.live.lock().expect("parameter lock");
        if live.version == self.live.version {
            return;
        }
        if live.blend() != self.live.blend() {
            if let Some(sch) = self.scheduler.as_mut() {
                sch.set_blend(live.blend());
            }
        }
        self.live = live.clone();
    }

    fn decide(&mut self, s: &mut Shared, now: f64) -> NodeState {
        if let Some(fault) = s.fault.take() {
            s.last_error = fault.clone();
            self.fault = Some(fault);
        }
        if self.fault.is_some() {
            self.hold();
            return NodeState::Fault;
        }
        if let Err(e) = s.buffer.check(now, self.live.max_obs_age_ms / 1e3) {
            if let Some(sch) = self.scheduler.as_mut() {
                if !sch.is_holding() {
                    s.counters.watchdog_holds += 1;
                    s.warn.warn(WarningKind::Watchdog, &format!("watchdog: {e}; holding"));
                }
                sch.hold();
            }
            // Says why on entering the wait and refreshes its own reason, but never buries a newer one
            // (a failed configure, say) under it.
            let waiting = matches!(self.state, NodeState::StaleInput | NodeState::WaitingForObservations);
            if !waiting || s.last_error.is_empty() || s.last_error == self.watchdog_said {
                self.watchdog_said = format!("watchdog: {e}");
                s.last_error.clone_from(&self.watchdog_said);
            }
            return if self.scheduler.is_some() { NodeState::StaleInput } else { NodeState::WaitingForObservations };
        }
        if let Some(state) = self.track(s) {
            return state;
        }
        if !s.active() {
            // A managed node that is not active: brake to a hold; the next instruction after
            // activation starts a fresh plan.
            self.hold();
            self.in_flight = false;
            return NodeState::Inactive;
        }
        let Some(text) = s.instruction.clone() else { return NodeState::WaitingForInstruction };
        if s.refused_version == Some(s.instruction_version) {
            self.hold();
            return NodeState::RefusedInstruction;
        }
        if self.stop_words.is_stop(&text) || s.hold_version == Some(s.instruction_version) {
            self.hold();
            return NodeState::Holding;
        }
        if self.scheduler.is_none() {
            if let Err(state) = self.start_stream(s) {
                return state;
            }
        }
        let state = self.plan(s, now, text);
        self.workspace_limited(s, now).unwrap_or(state)
    }

    /// The tracking monitor; Some(state) while a tracking error stops the arm.
    fn track(&mut self, s: &mut Shared) -> Option<NodeState> {
        if let Some(version) = self.tracking_fault_version {
            if self.scheduler.is_some() || version == s.instruction_version {
                return Some(NodeState::TrackingError);
            }
            self.tracking_fault_version = None; // a new instruction: start again from the measured pose
        }
        let (Some(sch), Some(j)) = (self.scheduler.as_mut(), s.buffer.latest_state()) else { return None };
        if let Err(fault) = self.monitor.measured(j.stamp_s, &j.state[..j.state.len() - 1]) {
            s.counters.tracking_errors += 1;
            let msg = fault.to_string();
            s.warn.warn(WarningKind::Tracking, &msg);
            s.last_error = msg;
            sch.hold();
            self.tracking_fault_version = Some(s.instruction_version);
            return Some(NodeState::TrackingError);
        }
        None
    }

    /// A new stream, at rest at the latest measured pose; refused outside the limits.
    fn start_stream(&mut self, s: &mut Shared) -> Result<(), NodeState> {
        let j = s.buffer.latest_state().expect("fresh inputs include a joint state");
        let (arm, grip) = j.state.split_at(j.state.len() - 1);
        let started = ChunkScheduler::new(
            self.lim.clone(),
            SchedulerConfig { blend: self.live.blend(), ..self.cfg.scheduler.clone() },
            self.cfg.control_rate_hz,
            arm,
            grip[0],
            self.cfg.start_pose_tolerance_rad,
        )
        .map_err(|e| (e.to_string(), NodeState::OutOfLimits))
        .and_then(|sch| match self.workspace.clone() {
            Some(guard) => sch.with_workspace(guard).map_err(|e| (e.to_string(), NodeState::WorkspaceLimit)),
            None => Ok(sch),
        });
        match started {
            Ok(sch) => {
                tracing::info!("command stream starts from the measured pose {arm:.3?}");
                self.scheduler = Some(sch);
                self.workspace_stops_seen = 0;
                self.monitor.reset();
                Ok(())
            }
            Err((e, state)) => {
                if self.state != state {
                    tracing::warn!("{e}");
                }
                s.last_error = e;
                Err(state)
            }
        }
    }

    /// WORKSPACE_LIMIT while the workspace refused a step within the last half second, with why.
    fn workspace_limited(&mut self, s: &mut Shared, now: f64) -> Option<NodeState> {
        let sch = self.scheduler.as_ref()?;
        s.counters.workspace_stops += sch.workspace_stops - self.workspace_stops_seen;
        self.workspace_stops_seen = sch.workspace_stops;
        let (t, why) = sch.workspace_stop()?;
        let msg = format!("workspace: {why}; the arm braked before it");
        if now - t > 0.5 {
            return None;
        }
        s.warn.warn(WarningKind::Workspace, &msg);
        s.last_error = msg;
        Some(NodeState::WorkspaceLimit)
    }

    fn plan(&mut self, s: &mut Shared, now: f64, text: String) -> NodeState {
        let sch = self.scheduler.as_mut().expect("started");
        let new_instruction = s.instruction_version != self.planned_version;
        let lead = self.latency_s + self.cfg.replan_margin_ms / 1e3;
        let (ta, lookahead) = (self.model.action_horizon as usize, self.cfg.fresh_frame_lookahead_ms / 1e3);
        let fresh = s.buffer.newest_stamp().is_some_and(|t| t > self.planned_t_obs);
        let due = if self.cfg.continuous_replanning && lookahead > 0.0 {
            fresh
        } else {
            self.cfg.continuous_replanning
                || sch.is_holding()
                || sch.replan_due(now, ta, lead)
                || (fresh && lookahead > 0.0 && sch.replan_due(now, ta, lead + lookahead))
        };
        if new_instruction || (!self.in_flight && due) {
            let max_age = self.live.max_obs_age_ms / 1e3;
            match s.buffer.window(self.model.obs_horizon as usize, self.model.dt_s, now, max_age, self.cfg.max_camera_joint_skew_ms / 1e3) {
                Ok(window) => {
                    self.window_failing_since = None;
                    self.planned_t_obs = window.t_obs_s;
                    let takes_over = now + self.latency_s + self.cfg.replan_margin_ms / 1e3;
                    let prefix = sch.prefix_for(window.t_obs_s, self.model.horizon as usize, self.model.dt_s, takes_over);
                    if self.io.slot.submit(Request { window, instruction: text, instruction_version: s.instruction_version, prefix }) {
                        s.counters.superseded_instructions += 1;
                    }
                    self.planned_version = s.instruction_version;
                    self.in_flight = true;
                    self.submitted_at = now;
                }
                Err(e) => {
                    s.warn.warn(WarningKind::Window, &format!("cannot assemble observations: {e}"));
                    let since = *self.window_failing_since.get_or_insert(now);
                    if (now - since) * 1e3 > self.cfg.window_grace_ms {
                        s.last_error = format!(
                            "no observation window for {:.0} ms (window_grace_ms {}): {e}; holding",
                            (now - since) * 1e3,
                            self.cfg.window_grace_ms
                        );
                        sch.hold();
                        return NodeState::StaleInput;
                    }
                }
            }
        }
        if sch.is_holding() && sch.active().is_none() {
            NodeState::WaitingForInstruction
        } else {
            NodeState::Running
        }
    }

    fn command(&mut self, now: f64) {
        let Some(sch) = self.scheduler.as_mut() else { return };
        let t_tick = Instant::now();
        let cmd = sch.tick(now);
        self.stats.tick(t_tick.elapsed().as_secs_f64() * 1e3);
        if self.cfg.output.stream() {
            let t_pub = Instant::now();
            self.io.out.publish_command(&cmd);
            self.stats.publish_ms_max = self.stats.publish_ms_max.max(t_pub.elapsed().as_secs_f64() * 1e3);
            self.stats.published();
        }
        if self.cfg.output.trajectory() {
            // Entering a hold: the braking profile to rest replaces the last plan's trajectory, tried
            // again from the next tick's braking state while a full send window refuses it.
            let (out, cfg) = (&self.io.out, self.cfg);
            let write = || out.publish_trajectory(cfg, &sch.preview(now, 5.0, self.model.dt_s), now);
            if let Some(refused) = self.hold_trajectory.tick(sch.is_holding(), write) {
                tracing::warn!("the hold's braking trajectory went out after {refused} refused writes (full send window)");
            }
        }
        self.monitor.commanded(now, &cmd.joints);
        // Sent on change only, so a refused write is sent again at the next tick.
        if ((cmd.gripper_m - self.last_gripper).abs() > 1e-4 || self.last_gripper.is_nan()) && self.io.out.publish_gripper(cmd.gripper_m) {
            self.last_gripper = cmd.gripper_m;
        }
        if self.tracking_fault_version.is_some() && sch.is_holding() && sch.at_rest() {
            tracing::warn!("tracking error: the stream braked to rest and stops; the next instruction starts again from the measured pose");
            self.scheduler = None;
        }
    }

    /// Brakes the stream to rest within the limits (bounded by exit_brake_timeout_s of wall time) and
    /// publishes a last status.
    fn brake_to_rest(&mut self) {
        let t0 = Instant::now();
        let deadline = t0 + Duration::from_secs_f64(self.cfg.exit_brake_timeout_s);
        let never = AtomicBool::new(false);
        if self.scheduler.is_some() {
            self.hold();
            let mut ticks = 0;
            while !self.scheduler.as_ref().is_some_and(ChunkScheduler::at_rest) && Instant::now() < deadline {
                if self.pacer.wait(self.io.clock, &never, &mut self.stats) == Tick::Control {
                    self.command(self.io.clock.now_s());
                    ticks += 1;
                }
            }
            match self.scheduler.as_ref().is_some_and(ChunkScheduler::at_rest) {
                true => tracing::info!("braked to rest in {ticks} ticks ({:.0} ms)", t0.elapsed().as_secs_f64() * 1e3),
                false => tracing::warn!(
                    "the stream did not reach rest within exit_brake_timeout_s {} (the clock stalled?): exiting anyway",
                    self.cfg.exit_brake_timeout_s
                ),
            }
        }
        if self.fault.is_none() && self.state != NodeState::WaitingForObservations {
            self.state = NodeState::Holding;
        }
        let report = SharedReport::of(&self.io.shared.lock().expect("state lock"));
        self.reporter.force_due();
        let snap = report.snapshot(self.io.clock.now_s(), self.state, self.last_inference_ms);
        self.reporter.publish_due(&self.io.out.status, &self.io.out.diagnostics, &snap);
    }
}

/// Counts and warns of the unasked tasks `progress` names that the instruction's last progress did
/// not (each plan lists all of its instruction's so far; a new instruction starts with no progress).
fn count_unasked(s: &mut Shared, progress: &StepProgress) {
    let before = s.progress.as_ref().map_or(0, |p| p.unasked_tasks.len());
    for task in progress.unasked_tasks.iter().skip(before) {
        s.counters.unasked_tasks_completed += 1;
        let msg = format!(
            "completed a task no step asked for: {task:?} (at step {} of {}, {:?}; {} so far)",
            progress.step + 1,
            progress.steps,
            progress.step_instruction,
            s.counters.unasked_tasks_completed
        );
        s.warn.warn(WarningKind::UnaskedTask, &msg);
    }
}
