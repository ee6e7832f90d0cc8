//! `playfusion serve`: wires ROS 2 topics to the observation buffer, the inference thread and the
//! chunk scheduler. Threads: the ros2-client spinner; two input threads (input.rs: camera frames, and
//! everything else); the inference thread (inference.rs); and the control loop (control_loop.rs), which
//! ticks on the node's clock, never waits on inference, and publishes commands, chunks, status and
//! diagnostics. Everything that can fail at start-up (config, checkpoint and its fit to the preset,
//! language model) fails before any ROS entity exists.

use super::control_loop::{ControlLoop, LoopIo};
use super::inference::{self, Planner, RequestSlot};
use super::input::{self, Subscriptions, TopicNames};
use super::live_parameters::LiveParameters;
use crate::msgs::messages::*;
use super::node_clock::NodeClock;
use super::config::NodeConfig;
use super::outputs::Outputs;
use super::parameter_services::{self, ParameterServices};
use super::reports::Counters;
use super::robot_description_topic;
use super::ros_args::RosArgs;
use super::topics;
use super::shared_state::Shared;
use crate::checkpoint::{self, Served};
use crate::control::scheduler::Blend;
use crate::control::observation::ObservationBuffer;
use crate::model::embedding_cache::EmbeddingCache;
use crate::model::instruction_index::InstructionIndex;
use crate::model::sentence_encoder::SentenceEncoder;
use ros2_client::{Context, ContextOptions, MessageTypeName, Node, NodeName, NodeOptions, ParameterValue, QosProfile};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

pub struct ServeOptions {
    pub config: NodeConfig,
    /// Where the config came from (params files, `-p`), for messages.
    pub config_origin: String,
    pub checkpoint: PathBuf,
    /// A completion detector (`playfusion train-completion`) to run compound instructions step by step.
    pub completion_detector: Option<PathBuf>,
    pub ros_args: RosArgs,
    /// Stop after this long (tests and benchmarks); None runs until SIGINT / SIGTERM.
    pub run_for_s: Option<f64>,
    /// Write loop timing statistics (loop_stats.rs) here on exit.
    pub stats_json: Option<PathBuf>,
}

/// Declares every config field as a ROS 2 parameter (nested fields joined with '.'), except the
/// dynamic ones, which live_parameters.rs declares.
fn declare_parameters(mut options: NodeOptions, prefix: &str, value: &serde_json::Value) -> NodeOptions {
    use serde_json::Value as V;
    let name = |k: &str| if prefix.is_empty() { k.to_string() } else { format!("{prefix}.{k}") };
    match value {
        V::Object(map) => {
            for (k, v) in map {
                let n = name(k);
                if !(LiveParameters::is_dynamic(&n) || n == "scheduler.blend") {
                    options = declare_parameters(options, &n, v);
                }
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

/// Loads a completion detector and checks that it reads the policy's observations.
fn load_completion(path: &Path, model: &crate::model::config::ModelConfig, rule: crate::model::completion::CompletionRule) -> anyhow::Result<inference::Completion> {
    let (detector, report) = checkpoint::load_completion(path, tch::Device::Cpu)?;
    let d = &detector.config;
    if d.cameras != model.cameras || d.obs_horizon != model.obs_horizon || d.state_dim != model.state_dim || d.language.embedding_dim != model.language.embedding_dim {
        anyhow::bail!("completion detector {} reads other observations than the policy (cameras, T_o, state or embedding size differ): train it beside this checkpoint with `playfusion train-completion --checkpoint ...`", path.display());
    }
    let segments = &report["held_out_segments"];
    tracing::info!("completion detector {} (threshold {}, {} confirmations); held-out segments at training: {} on time, {} early, {} missed", path.display(), rule.threshold, rule.confirmations, segments["on_time"], segments["early"], segments["missed"]);
    Ok(inference::Completion { detector, rule })
}

pub fn serve(opts: ServeOptions) -> anyhow::Result<()> {
    let mut cfg = opts.config.clone();
    // The limits fail here if a description given as a parameter or file is bad; from the topic, below.
    let (mut limits, mut disagreements) = cfg.limits()?;
    // Everything that can fail before ROS: the checkpoint, its fit to this config, the language model.
    let mut policy = checkpoint::load_served(&opts.checkpoint, tch::Device::Cpu)?;
    let model = policy.config().clone();
    // Plans on consecutive frames share T_o - 1 of them: encode each frame once.
    policy.cache_frames(2 * model.obs_horizon as usize);
    if model.action_dim as usize != cfg.arm_joint_names.len() + 1 {
        anyhow::bail!("{}: the checkpoint drives {} arm joints, arm_joint_names lists {}", opts.config_origin, model.action_dim - 1, cfg.arm_joint_names.len());
    }
    if model.state_dim as usize != cfg.arm_joint_names.len() + 1 {
        anyhow::bail!("{}: the checkpoint expects a state of {} values, the node builds {} (arm_joint_names plus the gripper width)", opts.config_origin, model.state_dim, cfg.arm_joint_names.len() + 1);
    }
    if !model.joint_names.is_empty() && model.joint_names != cfg.arm_joint_names {
        anyhow::bail!(
            "{}: the checkpoint was trained on joints {:?}, arm_joint_names lists {:?}: they must name the same joints in the same order (edit arm_joint_names)",
            opts.config_origin,
            model.joint_names,
            cfg.arm_joint_names
        );
    }
    let completion = opts.completion_detector.as_deref().map(|path| load_completion(path, &model, cfg.completion)).transpose()?;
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
    if matches!(cfg.scheduler.blend, Blend::Inpaint { .. }) && matches!(policy, Served::Gcbc(_)) {
        // A regressor has no sampler to inpaint: without a cross-fade its chunks would meet with jumps.
        cfg.scheduler.blend = Blend::Linear { window_s: 0.2 };
        tracing::warn!("scheduler.blend inpaint needs a diffusion policy; {checkpoint_name} is GCBC: blending linearly over 0.2 s instead");
    }

    // ROS entities.
    let domain_id: u16 = match std::env::var("ROS_DOMAIN_ID") {
        Ok(s) if !s.trim().is_empty() => s.trim().parse().map_err(|_| anyhow::anyhow!("ROS_DOMAIN_ID={s} is not a domain number"))?,
        _ => 0,
    };
    let context = Context::with_options(ContextOptions::new().domain_id(domain_id))?;
    let (name, namespace) = (opts.ros_args.node_name().to_string(), opts.ros_args.namespace());
    let params = serde_json::to_value(&cfg)?;
    // max_obs_age_ms and the blend change while running (live_parameters.rs); every other parameter is
    // read once, here, and `ros2 param set` is refused with the reason instead of reporting a success
    // that changes nothing. (Declarations pass through the validator too: it checks only once the node
    // exists.)
    let live = Arc::new(Mutex::new(LiveParameters::new(cfg.max_obs_age_ms, cfg.scheduler.blend, !matches!(policy, Served::Gcbc(_)))));
    let node_exists = Arc::new(AtomicBool::new(false));
    let (exists, check_live, apply_live, service_live) = (node_exists.clone(), live.clone(), live.clone(), live.clone());
    let validator = move |name: &str, value: &ParameterValue| -> Result<(), String> {
        if !exists.load(Ordering::Relaxed) {
            return Ok(());
        }
        check_live.lock().expect("parameter lock").check(name, value)
    };
    let apply = move |name: &str, value: &ParameterValue| -> Result<(), String> {
        let mut p = apply_live.lock().expect("parameter lock");
        let before = p.clone();
        p.apply(name, value);
        if (p.max_obs_age_ms, p.blend()) != (before.max_obs_age_ms, before.blend()) {
            tracing::info!("parameter {name} set: max_obs_age_ms {}, blend {:?}", p.max_obs_age_ms, p.blend());
        }
        Ok(())
    };
    let mut options = NodeOptions::new().enable_rosout(true).start_parameter_services(false).parameter_validator(Box::new(validator)).parameter_set_action(Box::new(apply));
    options = declare_parameters(options, "", &params);
    for (name, value) in live.lock().expect("parameter lock").declared() {
        options = options.declare_parameter(name, value);
    }
    let mut node: Node = context.new_node(NodeName::new(&namespace, &name).map_err(|e| anyhow::anyhow!("node name {namespace}/{name}: {e:?}"))?, options)?;
    node_exists.store(true, Ordering::Relaxed);
    let ros_args = &opts.ros_args;
    if cfg.robot_description.trim().is_empty() && cfg.robot_description_wait_s > 0.0 {
        let topic = ros_args.resolve(topics::ROBOT_DESCRIPTION);
        cfg.robot_description = robot_description_topic::receive(&mut node, &topic, cfg.robot_description_wait_s)?;
        tracing::info!("robot description received on {topic} ({} bytes)", cfg.robot_description.len());
        (limits, disagreements) = cfg.limits().map_err(|e| anyhow::anyhow!("the URDF on {topic}: {e}"))?;
    }
    for d in &disagreements {
        tracing::info!("joint limits: {d}");
    }
    let sensor_qos = QosProfile::subscription_default();
    // Reliable, but a full send window fails the write at once instead of blocking the control loop.
    let reliable = QosProfile::publisher_default().reliability(ros2_client::qos::Reliability::Reliable { when_full: ros2_client::qos::WhenFull::Fail });
    let command_qos = reliable.clone().history(ros2_client::qos::History::KeepLast { depth: 1 });
    macro_rules! topic {
        ($t:expr, $pkg:expr, $ty:expr, $qos:expr) => {
            node.create_topic(&topics::name(&ros_args.resolve($t))?, MessageTypeName::new($pkg, $ty), &$qos)?
        };
    }
    let mut camera_subs = Vec::new();
    let camera_topics: Vec<String> = model.cameras.iter().map(|c| ros_args.resolve(&topics::camera(&c.name, model.cameras.len()))).collect();
    for full in &camera_topics {
        let t = topic!(full, "sensor_msgs", "Image", sensor_qos);
        camera_subs.push(node.create_subscription::<Image>(&t, Some(sensor_qos.clone()))?);
    }
    let t = topic!(topics::JOINT_STATES, "sensor_msgs", "JointState", sensor_qos);
    let joint_sub = node.create_subscription::<JointState>(&t, Some(sensor_qos.clone()))?;
    let t = topic!(topics::INSTRUCTION, "std_msgs", "String", reliable);
    let instruction_sub = node.create_subscription::<StringMsg>(&t, Some(reliable.clone()))?;
    let clock_sub = if cfg.use_sim_time {
        let t = topic!(topics::CLOCK, "rosgraph_msgs", "Clock", sensor_qos);
        Some(node.create_subscription::<Clock>(&t, Some(sensor_qos.clone()))?)
    } else {
        None
    };
    let status_topic = topic!(topics::STATUS, "playfusion_msgs", "PolicyStatus", reliable);
    let out = Outputs {
        command: node.create_publisher(&topic!(topics::JOINT_COMMAND, "std_msgs", "Float64MultiArray", command_qos), Some(command_qos.clone()))?,
        gripper: node.create_publisher(&topic!(topics::GRIPPER_COMMAND, "std_msgs", "Float64", reliable), Some(reliable.clone()))?,
        trajectory: node.create_publisher(&topic!(topics::joint_trajectory(cfg.robot), "trajectory_msgs", "JointTrajectory", reliable), Some(reliable.clone()))?,
        chunk: node.create_publisher(&topic!(topics::ACTION_CHUNK, "playfusion_msgs", "ActionChunk", reliable), Some(reliable.clone()))?,
        status: node.create_publisher(&status_topic, Some(reliable.clone()))?,
        diagnostics: node.create_publisher(&topic!(topics::DIAGNOSTICS, "diagnostic_msgs", "DiagnosticArray", reliable), Some(reliable.clone()))?,
    };
    // The node's own status, received back: proof that its DDS participant still delivers.
    let status_loopback = node.create_subscription::<PolicyStatus>(&status_topic, Some(reliable.clone()))?;
    // The parameter services are the node's own, for descriptors (parameter_services.rs).
    let check: parameter_services::Check = Box::new(move |name, value| service_live.lock().expect("parameter lock").check(name, value));
    let services = ParameterServices::create(&mut node, check)?;
    let spinner = node.spinner()?;
    let spinner_thread = std::thread::Builder::new().name("ros-spinner".into()).spawn(move || futures::executor::block_on(spinner.spin()))?;
    let node = Arc::new(node);
    let services_stop = Arc::new(AtomicBool::new(false));
    let services_thread = services.spawn(node.clone(), services_stop.clone())?;
    tracing::info!("node {} up on ROS domain {domain_id}, checkpoint {checkpoint_name}", node.fully_qualified_name());

    let clock = NodeClock { sim_ns: clock_sub.as_ref().map(|_| Arc::new(AtomicI64::new(0))) };
    let capacity = (model.obs_horizon as usize + 2) * 8;
    let buffer = ObservationBuffer::new(model.cameras.iter().map(|c| c.name.clone()).collect(), capacity);
    let counters = Counters { images_accepted: vec![0; model.cameras.len()], ..Counters::default() };
    let shared = Arc::new(Mutex::new(Shared::new(buffer, counters, cfg.warn_interval_s)));
    let subs = Subscriptions { cameras: camera_subs, joint_states: joint_sub, instructions: instruction_sub, clock: clock_sub, status_loopback };
    let names = TopicNames { cameras: camera_topics, joint_states: ros_args.resolve(topics::JOINT_STATES), instruction: ros_args.resolve(topics::INSTRUCTION) };
    input::spawn(subs, names, shared.clone(), clock.clone(), &cfg, &model)?;

    let slot = Arc::new(RequestSlot::default());
    let (plan_tx, plan_rx) = mpsc::channel();
    let planner = Planner { policy, encoder, sampler: cfg.sampler, inference_steps: cfg.inference_steps, index, min_similarity: cfg.min_instruction_similarity, grounding: cfg.instruction_grounding, completion, step_plan: None };
    let worker = inference::spawn(planner, slot.clone(), plan_tx);

    if cfg.realtime_priority > 0 {
        raise_priority(cfg.realtime_priority);
    }
    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, stop.clone())?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, stop.clone())?;
    let io = LoopIo { out: &out, shared: &shared, clock: &clock, slot: &slot, plans: &plan_rx, stop: &stop, live: &live };
    let node_fqn = node.fully_qualified_name();
    let mut control = ControlLoop::new(&cfg, &model, io, limits, (&checkpoint_name, &node_fqn));
    let result = control.run(opts.run_for_s);
    slot.close();
    if let Some(path) = &opts.stats_json {
        std::fs::write(path, serde_json::to_string_pretty(&control.stats.summary(cfg.control_rate_hz))?)?;
    }
    let worker_result = worker.join();
    // Tear down in dependency order: dropping the node stops its spinner, whose parameter services
    // must be gone before the context (the DDS participant) is, or RustDDS logs an error per entity.
    drop(control);
    drop(out);
    services_stop.store(true, Ordering::Relaxed);
    if services_thread.join().is_err() {
        tracing::warn!("the parameter services thread panicked (see its message above)");
    }
    drop(node);
    let deadline = Instant::now() + Duration::from_secs(1);
    while !spinner_thread.is_finished() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    if !spinner_thread.is_finished() {
        tracing::warn!("the ROS spinner did not stop within 1 s of the node's end; exiting without waiting for it");
    }
    drop(context);
    tracing::info!("node stopped");
    result?;
    worker_result.map_err(|_| anyhow::anyhow!("the inference thread panicked (see its message above)"))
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
