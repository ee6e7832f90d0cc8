//! SROS2 DDS security, over real DDS between processes: `playfusion serve` in Enforce mode with a
//! keystore from `playfusion security`, and peers that are RustDDS participants with their own
//! enclaves (the PyPI rclpy wheels' Fast DDS is built without security, README "Running securely").
//!
//! - an authorised operator instructs the node, the authorised robot receives its commands, and an
//!   unauthenticated participant on the same domain receives nothing and instructs nothing;
//! - a monitor, whose permissions lack the instruction topic, cannot publish it, and neither can a
//!   participant with the monitor's identity and permissions forged under another CA, or one whose
//!   identity is from another CA;
//! - a tampered permissions document, or an enclave that is missing, stops start-up.

use playfusion::msgs::messages::{Float64MultiArray, Header, Image, JointState, PolicyStatus, StringMsg};
use playfusion::ros::config::Robot;
use playfusion::ros::enclave_grants::{grant, Role};
use playfusion::ros::ros_args::RosArgs;
use playfusion::ros::topics::NodeTopics;
use playfusion::security::Keystore;
use ros2_client::builtin_interfaces::Time;
use ros2_client::{Context, ContextOptions, MessageTypeName, Node, NodeName, NodeOptions, Publisher, QosProfile, Subscription};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_playfusion");
const PRESET: &str = "config/node/kitchen_sim.yaml";
const CHECKPOINT: &str = "config/policies/kitchen.safetensors";
const HOME: [f64; 7] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
const WAITING_FOR_INSTRUCTION: u8 = 1;
const RUNNING: u8 = 2;

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// A domain per test, away from the Python harness's and other runs' (it picks 1-230 from its pid).
fn domain(k: u16) -> u16 {
    200 + (std::process::id() as u16 % 8) * 4 + k
}

fn topics() -> NodeTopics {
    NodeTopics::resolve(&RosArgs::default(), Robot::Panda, &["front".into()])
}

/// A keystore with the four roles' enclaves, made by the CLI as a user makes them.
fn keystore(dir: &Path) {
    let run = |args: &[&str]| {
        let out = Command::new(BIN).args(args).current_dir(root()).output().expect("playfusion runs");
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    };
    run(&["security", "create-keystore", dir.to_str().unwrap()]);
    for (enclave, role) in [("/playfusion", "node"), ("/operator", "operator"), ("/monitor", "monitor"), ("/robot", "robot")] {
        run(&["security", "create-enclave", dir.to_str().unwrap(), enclave, "--role", role, "--config", PRESET, "--camera", "front"]);
    }
}

/// The node, secured with `keystore`'s enclave /playfusion (Enforce), for `run_for_s`.
fn start_node(domain: u16, keystore: &Path, run_for_s: f64, stats: &Path, log: &Path) -> Child {
    Command::new(BIN)
        .args(["serve", "--config", PRESET, "--checkpoint", CHECKPOINT, "--run-for-s", &run_for_s.to_string()])
        .args(["--stats-json", stats.to_str().unwrap(), "--ros-args", "--enclave", "/playfusion"])
        .args(["-p", "use_sim_time:=false", "-p", "min_instruction_similarity:=-1", "-p", "realtime_priority:=0"])
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env("ROS_SECURITY_ENABLE", "true")
        .env("ROS_SECURITY_STRATEGY", "Enforce")
        .env("ROS_SECURITY_KEYSTORE", keystore)
        .env("RUST_LOG", "info,rustdds=off,ros2_client=warn")
        .env_remove("LD_LIBRARY_PATH")
        .current_dir(root())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).unwrap())
        .spawn()
        .expect("the node starts")
}

fn finish(mut node: Child, log: &Path, stats: &Path) -> serde_json::Value {
    let status = node.wait().unwrap();
    let text = std::fs::read_to_string(log).unwrap_or_default();
    assert!(status.success(), "the node failed ({status}):\n{text}");
    serde_json::from_str(&std::fs::read_to_string(stats).unwrap()).unwrap()
}

/// A participant: secured with `enclave_dir`'s files, or unauthenticated.
fn participant(domain: u16, enclave_dir: Option<&Path>, name: &str) -> Result<Node, String> {
    let mut options = ContextOptions::new().domain_id(domain);
    if let Some(dir) = enclave_dir {
        options = options.enable_security(dir, String::new());
    }
    let context = Context::with_options(options).map_err(|e| format!("{e:?}"))?;
    context.new_node(NodeName::new("/", name).unwrap(), NodeOptions::new().enable_rosout(false)).map_err(|e| format!("{e:?}"))
}

fn reliable() -> QosProfile {
    QosProfile::publisher_default()
}

fn sensor() -> QosProfile {
    QosProfile::subscription_default()
}

fn name(full: &str) -> ros2_client::Name {
    playfusion::ros::topics::name(full).unwrap()
}

fn publisher<M: serde::Serialize>(node: &mut Node, topic: &str, ty: (&str, &str), qos: QosProfile) -> Result<Publisher<M>, String> {
    let t = node.create_topic(&name(topic), MessageTypeName::new(ty.0, ty.1), &qos).map_err(|e| format!("{e:?}"))?;
    node.create_publisher(&t, Some(qos)).map_err(|e| format!("{e:?}"))
}

fn subscription<M: 'static + serde::de::DeserializeOwned>(
    node: &mut Node,
    topic: &str,
    ty: (&str, &str),
    qos: QosProfile,
) -> Subscription<M> {
    let t = node.create_topic(&name(topic), MessageTypeName::new(ty.0, ty.1), &qos).unwrap();
    node.create_subscription(&t, Some(qos)).unwrap()
}

fn drain<M: 'static + serde::de::DeserializeOwned>(sub: &Subscription<M>) -> Vec<M> {
    std::iter::from_fn(|| sub.take().ok().flatten().map(|(m, _)| m)).collect()
}

/// The arm's side: joint states at 50 Hz and camera frames at 10 Hz; it records the commands.
struct Arm {
    joints: Publisher<JointState>,
    camera: Publisher<Image>,
    commands: Subscription<Float64MultiArray>,
    ticks: u64,
}

impl Arm {
    fn new(node: &mut Node, t: &NodeTopics) -> Self {
        Self {
            joints: publisher(node, &t.joint_states, ("sensor_msgs", "JointState"), reliable()).unwrap(),
            camera: publisher(node, &t.cameras[0], ("sensor_msgs", "Image"), reliable()).unwrap(),
            commands: subscription(node, &t.joint_command, ("std_msgs", "Float64MultiArray"), reliable()),
            ticks: 0,
        }
    }

    /// One 20 ms tick; returns the commands received since the last one.
    fn tick(&mut self) -> Vec<Float64MultiArray> {
        let header = Header::at(Time::now());
        let mut name: Vec<String> = (1..=7).map(|j| format!("panda_joint{j}")).collect();
        name.extend(["panda_finger_joint1".into(), "panda_finger_joint2".into()]);
        let mut position = HOME.to_vec();
        position.extend([0.02, 0.02]);
        let state = JointState { header: header.clone(), name, velocity: vec![0.0; 9], effort: vec![], position };
        let _ = self.joints.publish(state);
        if self.ticks % 5 == 0 {
            let data = (0..32 * 32 * 3).map(|i| (i * 7 % 251) as u8).collect();
            let image = Image { header, height: 32, width: 32, encoding: "rgb8".into(), is_bigendian: 0, step: 96, data };
            let _ = self.camera.publish(image);
        }
        self.ticks += 1;
        drain(&self.commands)
    }
}

/// Runs `robot` (if any) every 20 ms for `seconds` while `each` sees the time.
fn run_for(seconds: f64, mut robot: Option<&mut Arm>, mut each: impl FnMut(f64, Vec<Float64MultiArray>) -> bool) {
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds {
        let commands = robot.as_mut().map_or(vec![], |r| r.tick());
        if each(start.elapsed().as_secs_f64(), commands) {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn instruction(text: &str) -> StringMsg {
    StringMsg { data: text.into() }
}

#[test]
fn an_authorised_operator_instructs_a_secured_node_and_an_unauthenticated_participant_gets_nothing_through() {
    let tmp = tempfile::tempdir().unwrap();
    let ks = tmp.path().join("keystore");
    keystore(&ks);
    let (t, d) = (topics(), domain(0));
    let (stats, log) = (tmp.path().join("stats.json"), tmp.path().join("node.log"));
    let node = start_node(d, &ks, 40.0, &stats, &log);
    let enclave = |e: &str| ks.join("enclaves").join(e);

    let mut robot_node = participant(d, Some(&enclave("robot")), "robot").unwrap();
    let mut robot = Arm::new(&mut robot_node, &t);
    let mut operator_node = participant(d, Some(&enclave("operator")), "operator").unwrap();
    let operator = publisher::<StringMsg>(&mut operator_node, &t.instruction, ("std_msgs", "String"), reliable()).unwrap();
    let status = subscription::<PolicyStatus>(&mut operator_node, &t.status, ("playfusion_msgs", "PolicyStatus"), reliable());
    let mut intruder_node = participant(d, None, "intruder").unwrap();
    let intruder = publisher::<StringMsg>(&mut intruder_node, &t.instruction, ("std_msgs", "String"), reliable()).unwrap();
    let intruder_commands =
        subscription::<Float64MultiArray>(&mut intruder_node, &t.joint_command, ("std_msgs", "Float64MultiArray"), reliable());
    let intruder_status = subscription::<PolicyStatus>(&mut intruder_node, &t.status, ("playfusion_msgs", "PolicyStatus"), reliable());
    let mut last: Option<PolicyStatus> = None;

    // 1. The node is up and heard by the operator, waiting for an instruction; meanwhile the intruder
    //    keeps instructing it, and the arm is not moved.
    let mut moved = 0.0f64;
    run_for(30.0, Some(&mut robot), |_, cmds| {
        let _ = intruder.publish(instruction("open the microwave"));
        moved = cmds.iter().flat_map(|c| c.data.iter().zip(HOME).map(|(a, b)| (a - b).abs())).fold(moved, f64::max);
        last = drain(&status).pop().or(last.take());
        last.as_ref().is_some_and(|s| s.state == WAITING_FOR_INSTRUCTION)
    });
    let waiting =
        last.clone().unwrap_or_else(|| panic!("no status reached the operator in 30 s:\n{}", std::fs::read_to_string(&log).unwrap()));
    assert_eq!(waiting.state, WAITING_FOR_INSTRUCTION, "{waiting:?}\n{}", std::fs::read_to_string(&log).unwrap());
    run_for(3.0, Some(&mut robot), |_, cmds| {
        let _ = intruder.publish(instruction("open the microwave"));
        moved = cmds.iter().flat_map(|c| c.data.iter().zip(HOME).map(|(a, b)| (a - b).abs())).fold(moved, f64::max);
        last = drain(&status).pop().or(last.take());
        false
    });
    let before = last.clone().unwrap();
    assert_eq!(
        (before.state, before.instruction.as_str()),
        (WAITING_FOR_INSTRUCTION, ""),
        "the intruder's instruction got through: {before:?}"
    );
    assert!(moved < 1e-6, "the arm was commanded {moved} rad from its pose before any authorised instruction");

    // 2. The operator's instruction is taken, and the command stream reaches the authorised robot.
    let mut commands = 0;
    run_for(20.0, Some(&mut robot), |_, cmds| {
        let _ = operator.publish(instruction("open the microwave"));
        commands += cmds.len();
        last = drain(&status).pop().or(last.take());
        commands > 25 && last.as_ref().is_some_and(|s| s.state == RUNNING)
    });
    let running = last.clone().unwrap();
    assert_eq!((running.state, running.instruction.as_str()), (RUNNING, "open the microwave"), "{running:?}");
    assert!(commands > 25, "the robot received {commands} commands in 20 s of RUNNING");

    // 3. The intruder still cannot change the task; it never saw a command or a status.
    run_for(2.0, Some(&mut robot), |_, _| {
        let _ = intruder.publish(instruction("slide the cabinet door"));
        last = drain(&status).pop().or(last.take());
        false
    });
    assert_eq!(last.unwrap().instruction, "open the microwave");
    let (leaked_commands, leaked_statuses) = (drain(&intruder_commands).len(), drain(&intruder_status).len());
    assert_eq!((leaked_commands, leaked_statuses), (0, 0), "an unauthenticated participant received the node's traffic");

    sigint(&node);
    let summary = finish(node, &log, &stats);
    assert_eq!(summary["dds_security"], true);
    assert_eq!(summary["instructions_accepted"], 1, "only the operator's instruction counts: {summary}");
}

#[test]
fn a_peer_without_the_instruction_topic_in_its_permissions_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let ks = tmp.path().join("keystore");
    keystore(&ks);
    let (t, d) = (topics(), domain(1));
    let (stats, log) = (tmp.path().join("stats.json"), tmp.path().join("node.log"));
    let node = start_node(d, &ks, 40.0, &stats, &log);
    let enclave = |e: &str| ks.join("enclaves").join(e);

    // The monitor's own participant refuses to create the writer its permissions do not grant.
    let mut monitor = participant(d, Some(&enclave("monitor")), "monitor").unwrap();
    let refused = publisher::<StringMsg>(&mut monitor, &t.instruction, ("std_msgs", "String"), reliable());
    let err = refused.err().expect("a monitor created an instruction writer");
    assert!(err.to_lowercase().contains("security"), "{err}");
    let status = subscription::<PolicyStatus>(&mut monitor, &t.status, ("playfusion_msgs", "PolicyStatus"), reliable());

    // A participant with the monitor's identity but permissions granting the instruction topic, signed
    // (with the governance) by another CA: its own participant accepts them, the node must not.
    let rogue = Keystore::create(&tmp.path().join("rogue")).unwrap();
    let rogue_monitor = rogue.create_enclave("/monitor", &grant(Role::Operator, &t)).unwrap();
    let forged = tmp.path().join("forged");
    std::fs::create_dir_all(&forged).unwrap();
    for (file, from) in [
        ("cert.pem", enclave("monitor")),
        ("key.pem", enclave("monitor")),
        ("identity_ca.cert.pem", enclave("monitor")),
        ("permissions.p7s", rogue_monitor.clone()),
        ("permissions_ca.cert.pem", rogue_monitor.clone()),
        ("governance.p7s", rogue_monitor.clone()),
    ] {
        std::fs::copy(from.join(file), forged.join(file)).unwrap();
    }
    let mut forger = participant(d, Some(&forged), "forger").unwrap();
    let forger_pub = publisher::<StringMsg>(&mut forger, &t.instruction, ("std_msgs", "String"), reliable()).unwrap();
    // A participant whose identity itself comes from another CA.
    let mut stranger = participant(d, Some(&rogue_monitor), "stranger").unwrap();
    let stranger_pub = publisher::<StringMsg>(&mut stranger, &t.instruction, ("std_msgs", "String"), reliable()).unwrap();

    let mut last: Option<PolicyStatus> = None;
    let mut seen = 0;
    run_for(30.0, None, |_, _| {
        let _ = forger_pub.publish(instruction("open the microwave"));
        let _ = stranger_pub.publish(instruction("open the microwave"));
        let got = drain(&status);
        seen += got.len();
        last = got.into_iter().last().or(last.take());
        seen >= 40
    });
    let last = last.unwrap_or_else(|| panic!("no status reached the monitor in 30 s:\n{}", std::fs::read_to_string(&log).unwrap()));
    assert!(seen >= 40, "only {seen} statuses in 30 s");
    assert_eq!(last.instruction, "", "a forged or foreign participant's instruction was taken: {last:?}");

    // The node was listening all along: the operator's instruction is taken at once.
    let mut operator_node = participant(d, Some(&enclave("operator")), "operator").unwrap();
    let operator = publisher::<StringMsg>(&mut operator_node, &t.instruction, ("std_msgs", "String"), reliable()).unwrap();
    let mut last = Some(last);
    run_for(20.0, None, |_, _| {
        let _ = operator.publish(instruction("slide the cabinet door"));
        last = drain(&status).pop().or(last.take());
        last.as_ref().is_some_and(|s| s.instruction == "slide the cabinet door")
    });
    assert_eq!(last.unwrap().instruction, "slide the cabinet door", "the operator was not heard either");
    sigint(&node);
    let summary = finish(node, &log, &stats);
    assert_eq!(summary["instructions_accepted"], 1, "{summary}");
}

#[test]
fn a_tampered_permissions_document_or_a_missing_enclave_stops_start_up() {
    let tmp = tempfile::tempdir().unwrap();
    let ks = tmp.path().join("keystore");
    keystore(&ks);
    let refusal = |keystore: &Path, tag: &str| -> String {
        let (stats, log) = (tmp.path().join(format!("{tag}.json")), tmp.path().join(format!("{tag}.log")));
        let status = start_node(domain(2), keystore, 5.0, &stats, &log).wait().unwrap();
        let text = std::fs::read_to_string(&log).unwrap();
        assert!(!status.success(), "{tag}: the node started:\n{text}");
        assert!(!stats.exists(), "{tag}: the node ran");
        text
    };
    // One topic renamed inside the signed text: the signature no longer holds.
    let p7s = ks.join("enclaves/playfusion/permissions.p7s");
    let signed = std::fs::read_to_string(&p7s).unwrap();
    assert!(signed.contains("<topic>rt/playfusion/instruction</topic>"));
    std::fs::write(&p7s, signed.replace("<topic>rt/playfusion/instruction</topic>", "<topic>rt/playfusion/instructiom</topic>")).unwrap();
    let text = refusal(&ks, "tampered");
    assert!(text.contains("DDS security refused enclave /playfusion"), "{text}");
    let missing = tmp.path().join("empty");
    std::fs::create_dir_all(&missing).unwrap();
    let text = refusal(&missing, "missing");
    assert!(text.contains("enclave /playfusion") && text.contains("lacks identity_ca.cert.pem, cert.pem, key.pem"), "{text}");
}

/// Ctrl-C: the node brakes, writes its statistics and exits 0.
fn sigint(child: &Child) {
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
}
