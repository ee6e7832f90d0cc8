//! `playfusion serve`: wires ROS 2 topics to the observation buffer, the inference thread and the
//! chunk scheduler. Threads: the ros2-client spinner; one input thread receiving every subscription;
//! the inference thread (inference.rs); and the control loop (this file's `run`), which ticks on
//! absolute deadlines, never waits on inference, and publishes commands, chunks, status, diagnostics.
//! Everything that can fail at start-up (config, checkpoint, language model) fails before any ROS
//! entity exists.

use super::convert::{clean_instruction, image_to_rgb, joint_state_to_state};
use super::inference::{self, Outcome, Plan, Planner, Request, RequestSlot};
use super::loop_stats::LoopStats;
use super::messages::*;
use super::node_clock::{stamp_s, NodeClock, Pacer, Tick};
use super::node_config::NodeConfig;
use super::reports::{to_time, Counters, Reporter, Snapshot, HOLDING, REFUSED_INSTRUCTION, RUNNING, STALE_INPUT, WAITING_FOR_INSTRUCTION, WAITING_FOR_OBSERVATIONS};
use crate::checkpoint;
use crate::control::limits::ArmLimits;
use crate::control::observation::{Frame, JointSample, ObservationBuffer};
use crate::control::scheduler::ChunkScheduler;
use crate::model::embedding_cache::EmbeddingCache;
use crate::model::instruction_index::{InstructionIndex, Nearest};
use crate::model::sentence_encoder::SentenceEncoder;
use futures::StreamExt;
use ros2_client::builtin_interfaces::Duration as RosDuration;
use ros2_client::{Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, ParameterValue, Publisher, QosProfile};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

/// Command-line remapping, as `--ros-args -r __node:=x -r __ns:=/y -r /from:=/to -p use_sim_time:=true`.
#[derive(Debug, Default, Clone)]
pub struct RosArgs {
    pub node_name: Option<String>,
    pub namespace: Option<String>,
    pub remaps: Vec<(String, String)>,
    pub use_sim_time: Option<bool>,
}

impl RosArgs {
    pub fn parse(args: &[String]) -> anyhow::Result<Self> {
        let mut out = Self::default();
        let mut it = args.iter().skip_while(|a| a.as_str() != "--ros-args").skip(1);
        while let Some(flag) = it.next() {
            let value = it.next().ok_or_else(|| anyhow::anyhow!("--ros-args: {flag} needs a value"))?;
            let (k, v) = value.split_once(":=").ok_or_else(|| anyhow::anyhow!("--ros-args {flag} {value}: expected NAME:=VALUE"))?;
            match (flag.as_str(), k) {
                ("-r" | "--remap", "__node" | "__name") => out.node_name = Some(v.into()),
                ("-r" | "--remap", "__ns") => out.namespace = Some(v.into()),
                ("-r" | "--remap", _) => out.remaps.push((k.into(), v.into())),
                ("-p" | "--param", "use_sim_time") => out.use_sim_time = Some(matches!(v, "true" | "True" | "1")),
                _ => anyhow::bail!("--ros-args {flag} {value}: supported are -r __node:=, -r __ns:=, -r FROM:=TO and -p use_sim_time:="),
            }
        }
        Ok(out)
    }
}

pub struct ServeOptions {
    pub config: NodeConfig,
    pub config_path: PathBuf,
    pub checkpoint: PathBuf,
    pub ros_args: RosArgs,
    /// Stop after this long (tests and benchmarks); None runs until SIGINT / SIGTERM.
    pub run_for_s: Option<f64>,
    /// Write loop timing statistics (loop_stats.rs) here on exit.
    pub stats_json: Option<PathBuf>,
}

/// Warnings of one kind at most once per interval, with the count of those suppressed.
struct WarnLimiter {
    interval_s: f64,
    last: std::collections::HashMap<&'static str, (Instant, u64)>,
}

impl WarnLimiter {
    fn warn(&mut self, kind: &'static str, msg: &str) {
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

struct Shared {
    buffer: ObservationBuffer,
    /// The current instruction and how many instructions were accepted so far.
    instruction: Option<String>,
    instruction_version: u64,
    /// The instruction version the planner refused (too far from every training instruction).
    refused_version: Option<u64>,
    /// The current instruction's nearest training instruction, once the planner has seen it.
    nearest: Option<Nearest>,
    counters: Counters,
    last_error: String,
    warn: WarnLimiter,
}

impl Shared {
    fn reject(&mut self, kind: &'static str, msg: String) {
        match kind {
            "image" => self.counters.rejected_images += 1,
            "joint_state" => self.counters.rejected_joint_states += 1,
            _ => self.counters.rejected_instructions += 1,
        }
        self.warn.warn(kind, &msg);
        self.last_error = msg;
    }
}

/// Resolves a topic against the namespace and remaps, then splits it for ros2-client.
fn topic_name(topic: &str, namespace: &str, remaps: &[(String, String)]) -> anyhow::Result<Name> {
    let topic = remaps.iter().find(|(from, _)| from == topic).map_or(topic, |(_, to)| to.as_str());
    let full = if topic.starts_with('/') { topic.to_string() } else { format!("{}/{}", namespace.trim_end_matches('/'), topic) };
    let (ns, base) = full.rsplit_once('/').unwrap_or(("", &full));
    let ns = if ns.is_empty() { "/" } else { ns };
    Name::new(ns, base).map_err(|e| anyhow::anyhow!("topic {full}: {e:?}"))
}

/// Declares every config field as a ROS 2 parameter (nested fields joined with '.').
fn declare_parameters(mut options: NodeOptions, prefix: &str, value: &serde_json::Value) -> NodeOptions {
    use serde_json::Value as V;
    let name = |k: &str| if prefix.is_empty() { k.to_string() } else { format!("{prefix}.{k}") };
    match value {
        V::Object(map) => {
            for (k, v) in map {
                options = declare_parameters(options, &name(k), v);
            }
            options
        }
        leaf => {
            let p = match leaf {
                V::Bool(b) => ParameterValue::Boolean(*b),
                V::Number(n) if n.is_i64() => ParameterValue::Integer(n.as_i64().unwrap_or(0)),
                V::Number(n) => ParameterValue::Double(n.as_f64().unwrap_or(0.0)),
                V::String(s) => ParameterValue::String(s.clone()),
                V::Array(a) if a.iter().all(|x| x.is_string()) => ParameterValue::StringArray(a.iter().filter_map(|x| x.as_str().map(String::from)).collect()),
                V::Array(a) => ParameterValue::DoubleArray(a.iter().filter_map(|x| x.as_f64()).collect()),
                V::Null => return options,
                V::Object(_) => unreachable!(),
            };
            options.declare_parameter(prefix, p)
        }
    }
}

struct Outputs {
    command: Publisher<Float64MultiArray>,
    gripper: Publisher<Float64>,
    trajectory: Publisher<JointTrajectory>,
    chunk: Publisher<ActionChunk>,
    status: Publisher<PolicyStatus>,
    diagnostics: Publisher<DiagnosticArray>,
}

pub fn serve(opts: ServeOptions) -> anyhow::Result<()> {
    let mut cfg = opts.config.clone();
    if let Some(b) = opts.ros_args.use_sim_time {
        cfg.use_sim_time = b;
    }
    // Everything that can fail before ROS: the checkpoint, its fit to this config, the language model.
    let policy = checkpoint::load_served(&opts.checkpoint, tch::Device::Cpu)?;
    let model = policy.config().clone();
    for cam in &model.cameras {
        if !cfg.topics.cameras.contains_key(&cam.name) {
            anyhow::bail!("{}: topics.cameras has no topic for the checkpoint's camera '{}' (it has {:?})", opts.config_path.display(), cam.name, cfg.topics.cameras.keys().collect::<Vec<_>>());
        }
    }
    if model.action_dim as usize != cfg.arm_joint_names.len() + 1 {
        anyhow::bail!("{}: the checkpoint drives {} arm joints, arm_joint_names lists {}", opts.config_path.display(), model.action_dim - 1, cfg.arm_joint_names.len());
    }
    let encoder = SentenceEncoder::load(cfg.language_model_dir.as_deref(), tch::Device::Cpu)?;
    // Before any tensor work: more libtorch threads than free cores makes OpenMP spin against the
    // other processes (the start-up embedding below took 6.2 s with 2 threads beside a trainer and the
    // kitchen sim on 2 cores).
    tch::set_num_threads(cfg.inference_threads);
    let t_index = Instant::now();
    let index = InstructionIndex::build(&encoder, &mut EmbeddingCache::new(policy.training_instructions().len().max(1)), policy.training_instructions())?;
    tracing::info!("{} training instructions embedded in {:.0} ms (min_instruction_similarity {})", index.len(), t_index.elapsed().as_secs_f64() * 1e3, cfg.min_instruction_similarity);
    if index.is_empty() && cfg.min_instruction_similarity > -1.0 {
        tracing::warn!("the checkpoint lists no training instructions: min_instruction_similarity cannot be applied and no nearest instruction is reported");
    }
    let checkpoint_name = opts.checkpoint.display().to_string();

    // ROS entities.
    let domain_id: u16 = match std::env::var("ROS_DOMAIN_ID") {
        Ok(s) if !s.trim().is_empty() => s.trim().parse().map_err(|_| anyhow::anyhow!("ROS_DOMAIN_ID={s} is not a domain number"))?,
        _ => 0,
    };
    let context = Context::with_options(ContextOptions::new().domain_id(domain_id))?;
    let name = opts.ros_args.node_name.clone().unwrap_or(cfg.node_name.clone());
    let namespace = opts.ros_args.namespace.clone().unwrap_or(cfg.namespace.clone());
    let params = serde_json::to_value(&cfg)?;
    let options = declare_parameters(NodeOptions::new().enable_rosout(true).start_parameter_services(true), "", &params);
    let mut node: Node = context.new_node(NodeName::new(&namespace, &name).map_err(|e| anyhow::anyhow!("node name {namespace}/{name}: {e:?}"))?, options)?;
    let remaps = &opts.ros_args.remaps;
    let sensor_qos = QosProfile::subscription_default();
    // Reliable, but a full send window fails the write at once instead of blocking the control loop.
    let reliable = QosProfile::publisher_default().reliability(ros2_client::qos::Reliability::Reliable { when_full: ros2_client::qos::WhenFull::Fail });
    let command_qos = reliable.clone().history(ros2_client::qos::History::KeepLast { depth: 1 });
    macro_rules! topic {
        ($t:expr, $pkg:expr, $ty:expr, $qos:expr) => {
            node.create_topic(&topic_name($t, &namespace, remaps)?, MessageTypeName::new($pkg, $ty), &$qos)?
        };
    }
    let mut camera_subs = Vec::new();
    for cam in &model.cameras {
        let t = topic!(&cfg.topics.cameras[&cam.name], "sensor_msgs", "Image", sensor_qos);
        camera_subs.push(node.create_subscription::<Image>(&t, Some(sensor_qos.clone()))?);
    }
    let t = topic!(&cfg.topics.joint_states, "sensor_msgs", "JointState", sensor_qos);
    let joint_sub = node.create_subscription::<JointState>(&t, Some(sensor_qos.clone()))?;
    let t = topic!(&cfg.topics.instruction, "std_msgs", "String", reliable);
    let instruction_sub = node.create_subscription::<StringMsg>(&t, Some(reliable.clone()))?;
    let clock_sub = if cfg.use_sim_time {
        let t = topic!("/clock", "rosgraph_msgs", "Clock", sensor_qos);
        Some(node.create_subscription::<Clock>(&t, Some(sensor_qos.clone()))?)
    } else {
        None
    };
    let out = Outputs {
        command: node.create_publisher(&topic!(&cfg.topics.joint_command, "std_msgs", "Float64MultiArray", command_qos), Some(command_qos.clone()))?,
        gripper: node.create_publisher(&topic!(&cfg.topics.gripper_command, "std_msgs", "Float64", reliable), Some(reliable.clone()))?,
        trajectory: node.create_publisher(&topic!(&cfg.topics.joint_trajectory, "trajectory_msgs", "JointTrajectory", reliable), Some(reliable.clone()))?,
        chunk: node.create_publisher(&topic!(&cfg.topics.action_chunk, "playfusion_msgs", "ActionChunk", reliable), Some(reliable.clone()))?,
        status: node.create_publisher(&topic!(&cfg.topics.status, "playfusion_msgs", "PolicyStatus", reliable), Some(reliable.clone()))?,
        diagnostics: node.create_publisher(&topic!(&cfg.topics.diagnostics, "diagnostic_msgs", "DiagnosticArray", reliable), Some(reliable.clone()))?,
    };
    let spinner = node.spinner()?;
    std::thread::Builder::new().name("ros-spinner".into()).spawn(move || futures::executor::block_on(spinner.spin()))?;
    tracing::info!("node {} up on ROS domain {domain_id}, checkpoint {checkpoint_name}", node.fully_qualified_name());

    let clock = NodeClock { sim_ns: clock_sub.as_ref().map(|_| Arc::new(AtomicI64::new(0))) };
    let capacity = (model.obs_horizon as usize + 2) * 8;
    let shared = Arc::new(Mutex::new(Shared {
        buffer: ObservationBuffer::new(model.cameras.iter().map(|c| c.name.clone()).collect(), capacity),
        instruction: None,
        instruction_version: 0,
        refused_version: None,
        nearest: None,
        counters: Counters { images_accepted: vec![0; model.cameras.len()], ..Counters::default() },
        last_error: String::new(),
        warn: WarnLimiter { interval_s: cfg.warn_interval_s, last: Default::default() },
    }));

    // Input thread: every subscription, converted to plain data at once.
    {
        let (shared, clock, cfg, model) = (shared.clone(), clock.clone(), cfg.clone(), model.clone());
        std::thread::Builder::new().name("ros-input".into()).spawn(move || {
            let cameras = async {
                let streams = camera_subs.iter().enumerate().map(|(i, sub)| {
                    let (shared, clock, cam) = (shared.clone(), clock.clone(), model.cameras[i].clone());
                    sub.async_stream().for_each(move |r| {
                        if let Ok((msg, _)) = r {
                            let converted = image_to_rgb(&msg, cam.width as u32, cam.height as u32);
                            let mut s = shared.lock().expect("state lock");
                            match converted {
                                Ok(rgb) => {
                                    s.buffer.push_frame(i, Frame { stamp_s: stamp_s(&msg.header.stamp, &clock), rgb });
                                    s.counters.images_accepted[i] += 1;
                                }
                                Err(e) => s.reject("image", format!("camera '{}': {e}; image dropped", cam.name)),
                            }
                        }
                        futures::future::ready(())
                    })
                });
                futures::future::join_all(streams).await;
            };
            let joints = joint_sub.async_stream().for_each(|r| {
                if let Ok((msg, _)) = r {
                    let converted = joint_state_to_state(&msg, &cfg.arm_joint_names, &cfg.gripper_joint_names);
                    let mut s = shared.lock().expect("state lock");
                    match converted {
                        Ok(state) => {
                            s.buffer.push_joints(JointSample { stamp_s: stamp_s(&msg.header.stamp, &clock), state });
                            s.counters.joint_states_accepted += 1;
                        }
                        Err(e) => s.reject("joint_state", format!("{}: {e}; joint state dropped", cfg.topics.joint_states)),
                    }
                }
                futures::future::ready(())
            });
            let instructions = instruction_sub.async_stream().for_each(|r| {
                if let Ok((msg, _)) = r {
                    let mut s = shared.lock().expect("state lock");
                    match clean_instruction(&msg.data, cfg.max_instruction_bytes) {
                        Ok(text) if s.instruction.as_deref() == Some(text.as_str()) => {}
                        Ok(text) => {
                            tracing::info!("instruction: {text:?}");
                            s.instruction = Some(text);
                            s.instruction_version += 1;
                            s.nearest = None;
                        }
                        Err(e) => s.reject("instruction", format!("{}: {e}; instruction dropped", cfg.topics.instruction)),
                    }
                }
                futures::future::ready(())
            });
            let sim_clock = async {
                if let (Some(sub), Some(ns)) = (&clock_sub, &clock.sim_ns) {
                    sub.async_stream().for_each(|r| {
                        if let Ok((c, _)) = r {
                            ns.store(c.clock.to_nanos(), Ordering::Relaxed);
                        }
                        futures::future::ready(())
                    }).await;
                }
            };
            futures::executor::block_on(async { futures::join!(cameras, joints, instructions, sim_clock) });
        })?;
    }

    // Inference thread.
    let slot = Arc::new(RequestSlot::default());
    let (plan_tx, plan_rx) = mpsc::channel();
    let planner = Planner { policy, encoder, sampler: cfg.sampler, inference_steps: cfg.inference_steps, index, min_similarity: cfg.min_instruction_similarity };
    let worker = inference::spawn(planner, slot.clone(), plan_tx);

    if cfg.realtime_priority > 0 {
        raise_priority(cfg.realtime_priority);
    }
    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, stop.clone())?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, stop.clone())?;
    let mut stats = LoopStats::default();
    let result = control_loop(&cfg, &model, &out, &shared, &clock, &slot, &plan_rx, &stop, opts.run_for_s, &checkpoint_name, &mut stats);
    slot.close();
    if let Some(path) = &opts.stats_json {
        std::fs::write(path, serde_json::to_string_pretty(&stats.summary(cfg.control_rate_hz))?)?;
    }
    let _ = worker.join();
    tracing::info!("node stopped");
    result
}

/// Puts the calling (control) thread on SCHED_FIFO at `priority`, or says why it could not.
fn raise_priority(priority: i32) {
    let param = libc::sched_param { sched_priority: priority };
    // SAFETY: plain libc call on the current thread with a valid sched_param.
    let rc = unsafe { libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_FIFO, &param) };
    if rc == 0 {
        tracing::info!("control loop runs at SCHED_FIFO priority {priority}");
    } else {
        tracing::warn!("cannot raise the control loop to SCHED_FIFO {priority} (error {rc}: needs CAP_SYS_NICE or an rtprio limit); running at normal priority, expect more jitter under load");
    }
}

#[allow(clippy::too_many_arguments)]
fn control_loop(
    cfg: &NodeConfig,
    model: &crate::config::ModelConfig,
    out: &Outputs,
    shared: &Mutex<Shared>,
    clock: &NodeClock,
    slot: &RequestSlot,
    plans: &mpsc::Receiver<anyhow::Result<Outcome>>,
    stop: &AtomicBool,
    run_for_s: Option<f64>,
    checkpoint_name: &str,
    stats: &mut LoopStats,
) -> anyhow::Result<()> {
    let mut pacer = Pacer::new(Duration::from_secs_f64(1.0 / cfg.control_rate_hz));
    let started_at = Instant::now();
    let mut scheduler: Option<ChunkScheduler> = None;
    let mut streaming = false;
    let (mut planned_version, mut in_flight, mut latency_s, mut submitted_at) = (0u64, false, 0.2f64, 0.0f64);
    let (mut last_inference_ms, mut state, mut last_gripper) = (0.0, WAITING_FOR_OBSERVATIONS, f64::NAN);
    let mut reporter = Reporter::new(cfg, model, checkpoint_name);
    let max_age = cfg.max_obs_age_ms / 1e3;
    let lim = cfg.limits();
    while !stop.load(Ordering::Relaxed) && run_for_s.is_none_or(|d| started_at.elapsed().as_secs_f64() < d) {
        let control_tick = pacer.wait(clock, stop, stats) == Tick::Control;
        let woke = Instant::now();
        let now = clock.now_s();
        let mut s = shared.lock().expect("state lock");
        stats.lock_ms_max = stats.lock_ms_max.max(woke.elapsed().as_secs_f64() * 1e3);
        if scheduler.is_none() {
            if let Some(j) = s.buffer.latest_state() {
                let (arm, grip) = j.state.split_at(j.state.len() - 1);
                scheduler = Some(ChunkScheduler::new(lim.clone(), cfg.scheduler.clone(), cfg.control_rate_hz, arm, grip[0]));
            }
        }
        // Plans that arrived.
        while let Ok(result) = plans.try_recv() {
            in_flight = false;
            match result {
                Ok(Outcome::Refused(r)) if s.instruction.as_deref() == Some(r.instruction.as_str()) => {
                    let msg = r.to_string();
                    s.refused_version = Some(s.instruction_version);
                    s.nearest = Some(r.nearest);
                    s.counters.refused_instructions += 1;
                    s.warn.warn("refused", &msg);
                    s.last_error = msg;
                }
                Ok(Outcome::Planned(plan)) if s.instruction.as_deref() == Some(plan.instruction.as_str()) => {
                    s.nearest = plan.nearest.clone();
                    // On the node's clock (sim time under use_sim_time), which is what re-planning is timed on.
                    latency_s = 0.8 * latency_s + 0.2 * (now - submitted_at).max(plan.inference_ms / 1e3);
                    last_inference_ms = plan.inference_ms;
                    if let Some(sch) = scheduler.as_mut() {
                        match sch.accept(plan.chunk.clone(), now) {
                            Ok(()) => {
                                s.counters.chunks_planned += 1;
                                stats.chunk((now - plan.chunk.t_obs_s) * 1e3, plan.inference_ms);
                                let t_pub = Instant::now();
                                publish_chunk(out, cfg, &lim, model, &plan, now);
                                stats.chunk_publish_ms_max = stats.chunk_publish_ms_max.max(t_pub.elapsed().as_secs_f64() * 1e3);
                            }
                            Err(e) => {
                                s.counters.plan_errors += 1;
                                s.last_error = format!("policy produced an unusable chunk: {e}");
                            }
                        }
                    }
                }
                Ok(_) => {} // planned for an instruction that has since changed
                Err(e) => {
                    s.counters.plan_errors += 1;
                    let msg = format!("inference failed: {e}");
                    s.warn.warn("inference", &msg);
                    s.last_error = msg;
                }
            }
        }
        let Some(sch) = scheduler.as_mut() else {
            // No joint state yet: nothing to command, but users still see the node waiting.
            let report = reporter.due().then(|| (s.counters.clone(), s.last_error.clone(), s.instruction.clone(), s.nearest.clone()));
            drop(s);
            if let Some((counters, last_error, instruction, nearest)) = report {
                reporter.publish_due(&out.status, &out.diagnostics, &Snapshot { now, state, instruction: instruction.as_deref(), nearest: nearest.as_ref(), counters: &counters, last_error: &last_error, last_inference_ms });
            }
            continue;
        };
        let fresh = s.buffer.check(now, max_age);
        let instruction = s.instruction.clone();
        state = match (&fresh, instruction.as_deref()) {
            (Err(e), _) => {
                if !sch.is_holding() {
                    s.counters.watchdog_holds += 1;
                    s.warn.warn("watchdog", &format!("watchdog: {e}; holding"));
                }
                if state != STALE_INPUT {
                    s.last_error = format!("watchdog: {e}");
                }
                sch.hold();
                if streaming { STALE_INPUT } else { WAITING_FOR_OBSERVATIONS }
            }
            (Ok(()), None) => WAITING_FOR_INSTRUCTION,
            (Ok(()), Some(_)) if s.refused_version == Some(s.instruction_version) => {
                sch.hold();
                streaming = true;
                REFUSED_INSTRUCTION
            }
            (Ok(()), Some(text)) if text.is_empty() || text.eq_ignore_ascii_case("stop") => {
                sch.hold();
                streaming = true;
                HOLDING
            }
            (Ok(()), Some(text)) => {
                streaming = true;
                let new_instruction = s.instruction_version != planned_version;
                let lead = latency_s + cfg.replan_margin_ms / 1e3;
                let due = cfg.continuous_replanning || sch.is_holding() || sch.replan_due(now, model.action_horizon as usize, lead);
                if new_instruction || (!in_flight && due) {
                    match s.buffer.window(model.obs_horizon as usize, model.dt_s, now, max_age, cfg.max_camera_joint_skew_ms / 1e3) {
                        Ok(window) => {
                            if slot.submit(Request { window, instruction: text.to_string() }) {
                                s.counters.superseded_instructions += 1;
                            }
                            planned_version = s.instruction_version;
                            in_flight = true;
                            submitted_at = now;
                        }
                        Err(e) => s.warn.warn("window", &format!("cannot assemble observations: {e}")),
                    }
                }
                if sch.is_holding() && sch.active().is_none() { WAITING_FOR_INSTRUCTION } else { RUNNING }
            }
        };
        // Copied out under the lock only when a report is due (status runs at 10 Hz, this loop up to 1 kHz).
        let report = reporter.due().then(|| (s.counters.clone(), s.last_error.clone(), s.nearest.clone()));
        drop(s);
        if streaming && control_tick {
            let t_tick = Instant::now();
            let cmd = sch.tick(now);
            stats.tick(t_tick.elapsed().as_secs_f64() * 1e3);
            let t_pub = Instant::now();
            let _ = out.command.publish(Float64MultiArray {
                layout: MultiArrayLayout { dim: vec![MultiArrayDimension { label: "joints".into(), size: cmd.joints.len() as u32, stride: cmd.joints.len() as u32 }], data_offset: 0 },
                data: cmd.joints,
            });
            stats.publish_ms_max = stats.publish_ms_max.max(t_pub.elapsed().as_secs_f64() * 1e3);
            stats.published();
            if (cmd.gripper_m - last_gripper).abs() > 1e-4 || last_gripper.is_nan() {
                let _ = out.gripper.publish(Float64 { data: cmd.gripper_m });
                last_gripper = cmd.gripper_m;
            }
        }
        if let Some((counters, last_error, nearest)) = report {
            reporter.publish_due(&out.status, &out.diagnostics, &Snapshot { now, state, instruction: instruction.as_deref(), nearest: nearest.as_ref(), counters: &counters, last_error: &last_error, last_inference_ms });
        }
        stats.iteration_ms_max = stats.iteration_ms_max.max(woke.elapsed().as_secs_f64() * 1e3);
    }
    Ok(())
}

fn publish_chunk(out: &Outputs, cfg: &NodeConfig, lim: &ArmLimits, model: &crate::config::ModelConfig, plan: &Plan, now: f64) {
    let c = &plan.chunk;
    let arm = cfg.arm_joint_names.len();
    // JointTrajectory for a joint trajectory controller: the future part of the chunk, positions
    // clamped to the joint range (the controller applies its own velocity limits).
    let points = c
        .actions
        .iter()
        .enumerate()
        .filter(|(k, _)| c.t_obs_s + *k as f64 * c.dt_s >= now)
        .map(|(k, a)| JointTrajectoryPoint {
            positions: a[..arm].iter().zip(&lim.joints).map(|(q, l)| q.clamp(l.position_min, l.position_max)).collect(),
            velocities: vec![],
            accelerations: vec![],
            effort: vec![],
            time_from_start: RosDuration::from(Duration::from_secs_f64(k as f64 * c.dt_s)),
        })
        .collect();
    let _ = out.trajectory.publish(JointTrajectory { header: Header::at(to_time(c.t_obs_s)), joint_names: cfg.arm_joint_names.clone(), points });
    let _ = out.chunk.publish(ActionChunk {
        header: Header::at(to_time(c.t_obs_s)),
        instruction: plan.instruction.clone(),
        language_code: plan.language_code,
        unet_codes: plan.unet_codes.clone(),
        joint_names: cfg.arm_joint_names.clone(),
        dt_s: c.dt_s,
        horizon: c.actions.len() as u32,
        action_horizon: model.action_horizon as u32,
        action_dim: model.action_dim as u32,
        actions: c.actions.iter().flatten().copied().collect(),
        inference_ms: plan.inference_ms,
        nearest_instruction: plan.nearest.as_ref().map_or_else(String::new, |n| n.instruction.clone()),
        instruction_similarity: plan.nearest.as_ref().map_or(f64::NAN, |n| n.cosine_similarity),
    });
}
