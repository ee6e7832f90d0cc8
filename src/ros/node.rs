//! `playfusion serve`: wires ROS 2 topics to the observation buffer, the inference thread and the
//! chunk scheduler. Threads: the ros2-client spinner; two input threads (input.rs: camera frames, and
//! everything else); the inference thread (inference.rs); and the control loop (control_loop.rs), which
//! ticks on the node's clock, never waits on inference, and publishes commands, chunks, status and
//! diagnostics. Everything that can fail at start-up (config, checkpoint and its fit to the preset,
//! language model) fails before any ROS entity exists.

use super::config::NodeConfig;
use super::control_loop::{ControlLoop, LoopIo};
use super::dds_security::{self, Security};
use super::endpoints::{self, Endpoints};
use super::execute_instruction;
use super::inference::{self, RequestSlot};
use super::input;
use super::lifecycle_services::LifecycleServices;
use super::live_parameters::LiveParameters;
use super::node_clock::NodeClock;
use super::parameter_services::{self, ParameterServices};
use super::reports::Counters;
use super::robot_description_topic;
use super::ros_args::RosArgs;
use super::served_policy::{self, ManagedPolicy, Source};
use super::shared_state::Shared;
use super::topics;
use crate::checkpoint;
use crate::control::observation::ObservationBuffer;
use crate::control::scheduler::Blend;
use ros2_client::{Context, Node, NodeName, NodeOptions, ParameterValue};
use std::path::PathBuf;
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
    /// A managed node (lifecycle_services.rs): the policy is loaded at configure, instructions run
    /// only while active.
    pub lifecycle: bool,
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
                V::Array(a) if a.iter().all(|x| x.is_string()) => {
                    ParameterValue::StringArray(a.iter().filter_map(|x| x.as_str().map(String::from)).collect())
                }
                V::Array(a) => ParameterValue::DoubleArray(a.iter().filter_map(|x| x.as_f64()).collect()),
                V::Null => return options,
                V::Object(_) => unreachable!(),
            };
            options.declare_parameter(prefix, p)
        }
    }
}

pub fn serve(opts: ServeOptions) -> anyhow::Result<()> {
    // Before anything slow: a node that must not start unsecured says so at once.
    let security = dds_security::decide(&opts.ros_args, |k| std::env::var(k).ok())?;
    let mut cfg = opts.config.clone();
    // The limits fail here if a description given as a parameter or file is bad; from the topic, below.
    let (mut limits, mut disagreements) = cfg.limits()?;
    let source = Source {
        checkpoint: opts.checkpoint.clone(),
        completion_detector: opts.completion_detector.clone(),
        config_origin: opts.config_origin.clone(),
    };
    // A managed node loads the policy at configure; its topics need only the checkpoint's config now.
    let loaded = if opts.lifecycle { None } else { Some(served_policy::load_policy(&source, &cfg)?) };
    let (model, diffusion, method) = match &loaded {
        Some(l) => (l.model.clone(), l.policy.is_diffusion(), l.policy.name()),
        None => (
            checkpoint::read_config(&opts.checkpoint).map_err(|e| {
                anyhow::anyhow!("{e}: serve --lifecycle serves PlayFusion checkpoints (a baseline: serve it without --lifecycle)")
            })?,
            true,
            "PlayFusion",
        ),
    };
    let checkpoint_name = opts.checkpoint.display().to_string();
    if matches!(cfg.scheduler.blend, Blend::Inpaint { .. }) && !diffusion {
        // A baseline has no sampler to inpaint: without a cross-fade its chunks would meet with jumps.
        cfg.scheduler.blend = Blend::Linear { window_s: 0.2 };
        tracing::warn!(
            "scheduler.blend inpaint needs a diffusion policy; {checkpoint_name} is {method}: blending linearly over 0.2 s instead"
        );
    }

    // ROS entities.
    let domain_id = domain_id()?;
    let context = Context::with_options(dds_security::context_options(&security, domain_id)).map_err(|e| match &security {
        Security::Enclave { enclave, dir } => anyhow::anyhow!(
            "DDS security refused enclave {enclave} ({}): {e:?}. A file was changed after signing, or signed by another CA, \
             or the certificate has expired (`playfusion security check KEYSTORE {enclave}` says which): make the enclave again with \
             `playfusion security create-enclave`",
            dir.display()
        ),
        Security::Off => anyhow::anyhow!("creating the DDS participant on domain {domain_id}: {e:?}"),
    })?;
    let live = Arc::new(Mutex::new(LiveParameters::new(cfg.max_obs_age_ms, cfg.scheduler.blend, diffusion)));
    let mut node = create_node(&context, &opts.ros_args, &cfg, &live)?;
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
    let workspace = cfg.workspace_guard()?;
    if workspace.is_some() {
        tracing::info!(
            "workspace on: box {:?} to {:?} m for {:?}, {} keep-out planes",
            cfg.workspace.box_min_m,
            cfg.workspace.box_max_m,
            cfg.workspace.box_links,
            cfg.workspace.keep_out_planes.len() / 4
        );
    }
    let Endpoints { out, subs, names } = endpoints::create(&mut node, ros_args, &cfg, &model)?;
    // The parameter services are the node's own, for descriptors (parameter_services.rs).
    let service_live = live.clone();
    let check: parameter_services::Check = Box::new(move |name, value| service_live.lock().expect("parameter lock").check(name, value));
    let services = ParameterServices::create(&mut node, check)?;
    let action = execute_instruction::create(&mut node)?;
    let lifecycle = if opts.lifecycle { Some(LifecycleServices::create(&mut node)?) } else { None };
    let spinner = node.spinner()?;
    let spinner_thread =
        std::thread::Builder::new().name("ros-spinner".into()).spawn(move || futures::executor::block_on(spinner.spin()))?;
    let node = Arc::new(node);
    let services_stop = Arc::new(AtomicBool::new(false));
    let services_thread = services.spawn(node.clone(), services_stop.clone())?;
    tracing::info!("node {} up on ROS domain {domain_id}, checkpoint {checkpoint_name}", node.fully_qualified_name());

    let clock = NodeClock { sim_ns: subs.clock.as_ref().map(|_| Arc::new(AtomicI64::new(0))) };
    let capacity = (model.obs_horizon as usize + 2) * 8;
    let buffer = ObservationBuffer::new(model.cameras.iter().map(|c| c.name.clone()).collect(), capacity);
    let counters = Counters { images_accepted: vec![0; model.cameras.len()], ..Counters::default() };
    let shared = Arc::new(Mutex::new(Shared::new(buffer, counters, cfg.warn_interval_s)));
    input::spawn(subs, names, shared.clone(), clock.clone(), &cfg, &model)?;
    let action_thread =
        execute_instruction::spawn(action, shared.clone(), clock.clone(), services_stop.clone(), cfg.max_instruction_bytes)?;

    let slot = Arc::new(RequestSlot::default());
    let (plan_tx, plan_rx) = mpsc::channel();
    let stop = Arc::new(AtomicBool::new(false));
    signal_hook::flag::register(signal_hook::consts::SIGINT, stop.clone())?;
    signal_hook::flag::register(signal_hook::consts::SIGTERM, stop.clone())?;
    // Unmanaged, inference starts now and owns the only plan sender, so a dead inference thread is a
    // closed channel to the control loop. Managed, the lifecycle thread starts it at configure and
    // reports its death (Shared::fault); the sender kept here holds the channel open in between.
    let (worker, lifecycle_thread, plans_open) = match (loaded, lifecycle) {
        (Some(l), _) => (Some(inference::spawn(served_policy::planner(l, &cfg), slot.clone(), plan_tx)), None, None),
        (None, Some(services)) => {
            let managed = ManagedPolicy { source, cfg: cfg.clone(), slot: slot.clone(), plans: plan_tx.clone(), worker: None };
            (None, Some(services.spawn(Box::new(managed), shared.clone(), stop.clone())?), Some(plan_tx))
        }
        (None, None) => unreachable!("the policy is loaded unless the node is managed"),
    };

    if cfg.realtime_priority > 0 {
        raise_priority(cfg.realtime_priority);
    }
    let io = LoopIo { out: &out, shared: &shared, clock: &clock, slot: &slot, plans: &plan_rx, stop: &stop, live: &live };
    let node_fqn = node.fully_qualified_name();
    let mut control = ControlLoop::new(&cfg, &model, io, limits, (&checkpoint_name, &node_fqn));
    control.workspace = workspace;
    let secured = matches!(security, Security::Enclave { .. });
    control.secured_dds = secured;
    let result = control.run(opts.run_for_s);
    slot.close();
    if let Some(path) = &opts.stats_json {
        let mut summary = control.stats.summary(cfg.control_rate_hz);
        let c = &shared.lock().expect("state lock").counters;
        summary["instructions_accepted"] = c.instructions_accepted.into();
        summary["rejected_instructions"] = c.rejected_instructions.into();
        summary["dds_security"] = secured.into();
        summary["dds_log_lines_suppressed"] = crate::util::log_limiter::suppressed().into();
        std::fs::write(path, serde_json::to_string_pretty(&summary)?)?;
    }
    if let Some(t) = lifecycle_thread {
        // It unloads the policy (and so ends a running inference thread) once `stop` is set.
        stop.store(true, Ordering::Relaxed);
        if t.join().is_err() {
            tracing::warn!("the lifecycle thread panicked (see its message above)");
        }
    }
    drop(plans_open);
    let worker_result = worker.map_or(Ok(()), |w| w.join());
    // Tear down in dependency order: dropping the node stops its spinner, whose parameter services
    // must be gone before the context (the DDS participant) is, or RustDDS logs an error per entity.
    drop(control);
    drop(out);
    services_stop.store(true, Ordering::Relaxed);
    if services_thread.join().is_err() {
        tracing::warn!("the parameter services thread panicked (see its message above)");
    }
    if action_thread.join().is_err() {
        tracing::warn!("the execute_instruction action thread panicked (see its message above)");
    }
    drop(node);
    wait_for_spinner(&spinner_thread);
    drop(context);
    tracing::info!("node stopped");
    result?;
    worker_result.map_err(|_| anyhow::anyhow!("the inference thread panicked (see its message above)"))
}

/// ROS_DOMAIN_ID, 0 when unset or empty.
fn domain_id() -> anyhow::Result<u16> {
    match std::env::var("ROS_DOMAIN_ID") {
        Ok(s) if !s.trim().is_empty() => s.trim().parse().map_err(|_| anyhow::anyhow!("ROS_DOMAIN_ID={s} is not a domain number")),
        _ => Ok(0),
    }
}

/// The node with every config field declared as a parameter (`ros2 param get` shows the values in use).
fn create_node(context: &Context, ros_args: &RosArgs, cfg: &NodeConfig, live: &Arc<Mutex<LiveParameters>>) -> anyhow::Result<Node> {
    let (name, namespace) = (ros_args.node_name().to_string(), ros_args.namespace());
    let params = serde_json::to_value(cfg)?;
    // max_obs_age_ms and the blend change while running (live_parameters.rs); every other parameter is
    // read once, here, and `ros2 param set` is refused with the reason instead of reporting a success
    // that changes nothing. (Declarations pass through the validator too: it checks only once the node
    // exists.)
    let node_exists = Arc::new(AtomicBool::new(false));
    let (exists, check_live, apply_live) = (node_exists.clone(), live.clone(), live.clone());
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
    let mut options = NodeOptions::new()
        .enable_rosout(true)
        .start_parameter_services(false)
        .parameter_validator(Box::new(validator))
        .parameter_set_action(Box::new(apply));
    options = declare_parameters(options, "", &params);
    for (name, value) in live.lock().expect("parameter lock").declared() {
        options = options.declare_parameter(name, value);
    }
    let node: Node =
        context.new_node(NodeName::new(&namespace, &name).map_err(|e| anyhow::anyhow!("node name {namespace}/{name}: {e:?}"))?, options)?;
    node_exists.store(true, Ordering::Relaxed);
    Ok(node)
}

/// Waits up to 1 s for the ROS spinner to end after the node was dropped.
fn wait_for_spinner<T>(spinner_thread: &std::thread::JoinHandle<T>) {
    let deadline = Instant::now() + Duration::from_secs(1);
    while !spinner_thread.is_finished() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(5));
    }
    if !spinner_thread.is_finished() {
        tracing::warn!("the ROS spinner did not stop within 1 s of the node's end; exiting without waiting for it");
    }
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
