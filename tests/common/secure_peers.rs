//! Shared by tests/security.rs and benches/dds_security.rs: a keystore made with the CLI on a domain
//! of its own (`SecuredDomain`), the node started secured (or not), and peers that are RustDDS
//! participants: the arm's side (`Arm`), an operator (`Operator`), plain publishers and subscriptions.
#![allow(dead_code)]

use playfusion::msgs::messages::{Float64MultiArray, Header, Image, JointState, PolicyStatus, StringMsg};
use playfusion::ros::config::Robot;
use playfusion::ros::ros_args::RosArgs;
use playfusion::ros::topics::NodeTopics;
use ros2_client::builtin_interfaces::Time;
use ros2_client::{Context, ContextOptions, MessageTypeName, Node, NodeName, NodeOptions, Publisher, QosProfile, Subscription};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub const BIN: &str = env!("CARGO_BIN_EXE_playfusion");
pub const PRESET: &str = "config/node/kitchen_sim.yaml";
pub const CHECKPOINT: &str = "config/policies/kitchen.safetensors";
pub const HOME: [f64; 7] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];
pub const WAITING_FOR_INSTRUCTION: u8 = 1;
pub const RUNNING: u8 = 2;

pub fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// A domain per test, away from the Python harness's and other runs' (it picks 1-230 from its pid).
pub fn domain(k: u16) -> u16 {
    200 + (std::process::id() as u16 % 8) * 4 + k
}

pub fn topics() -> NodeTopics {
    NodeTopics::resolve(&RosArgs::default(), Robot::Panda, &["front".into()])
}

/// A keystore with the four roles' enclaves, made by the CLI as a user makes them.
pub fn keystore(dir: &Path) {
    let run = |args: &[&str]| {
        let out = Command::new(BIN).args(args).current_dir(root()).output().expect("playfusion runs");
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    };
    run(&["security", "create-keystore", dir.to_str().unwrap()]);
    for (enclave, role) in [("/playfusion", "node"), ("/operator", "operator"), ("/monitor", "monitor"), ("/robot", "robot")] {
        run(&["security", "create-enclave", dir.to_str().unwrap(), enclave, "--role", role, "--config", PRESET, "--camera", "front"]);
    }
}

/// The node for `run_for_s`, secured with `keystore`'s enclave /playfusion (Enforce) or, without one,
/// not; `params` are more `-p NAME:=VALUE`.
pub fn start_node(domain: u16, keystore: Option<&Path>, run_for_s: f64, stats: &Path, log: &Path, params: &[&str]) -> Child {
    let mut cmd = Command::new(BIN);
    cmd.args(["serve", "--config", PRESET, "--checkpoint", CHECKPOINT, "--run-for-s", &run_for_s.to_string()])
        .args(["--stats-json", stats.to_str().unwrap(), "--ros-args", "--enclave", "/playfusion"])
        .args(["-p", "use_sim_time:=false", "-p", "min_instruction_similarity:=-1", "-p", "realtime_priority:=0"])
        .args(params.iter().flat_map(|p| ["-p", p]))
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env("RUST_LOG", "info,rustdds=warn,ros2_client=warn") // the node's default
        .env_remove("LD_LIBRARY_PATH")
        .current_dir(root())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(log).unwrap());
    if let Some(keystore) = keystore {
        cmd.env("ROS_SECURITY_ENABLE", "true").env("ROS_SECURITY_STRATEGY", "Enforce").env("ROS_SECURITY_KEYSTORE", keystore);
    } else {
        cmd.env_remove("ROS_SECURITY_ENABLE");
    }
    cmd.spawn().expect("the node starts")
}

pub fn finish(mut node: Child, log: &Path, stats: &Path) -> serde_json::Value {
    let status = node.wait().unwrap();
    let text = std::fs::read_to_string(log).unwrap_or_default();
    assert!(status.success(), "the node failed ({status}):\n{text}");
    serde_json::from_str(&std::fs::read_to_string(stats).unwrap()).unwrap()
}

/// A participant: secured with `enclave_dir`'s files, or unauthenticated.
pub fn participant(domain: u16, enclave_dir: Option<&Path>, name: &str) -> Result<Node, String> {
    let mut options = ContextOptions::new().domain_id(domain);
    if let Some(dir) = enclave_dir {
        options = options.enable_security(dir, String::new());
    }
    let context = Context::with_options(options).map_err(|e| format!("{e:?}"))?;
    context.new_node(NodeName::new("/", name).unwrap(), NodeOptions::new().enable_rosout(false)).map_err(|e| format!("{e:?}"))
}

pub fn reliable() -> QosProfile {
    QosProfile::publisher_default()
}

pub fn sensor() -> QosProfile {
    QosProfile::subscription_default()
}

pub fn name(full: &str) -> ros2_client::Name {
    playfusion::ros::topics::name(full).unwrap()
}

pub fn publisher<M: serde::Serialize>(node: &mut Node, topic: &str, ty: (&str, &str), qos: QosProfile) -> Result<Publisher<M>, String> {
    let t = node.create_topic(&name(topic), MessageTypeName::new(ty.0, ty.1), &qos).map_err(|e| format!("{e:?}"))?;
    node.create_publisher(&t, Some(qos)).map_err(|e| format!("{e:?}"))
}

pub fn subscription<M: 'static + serde::de::DeserializeOwned>(
    node: &mut Node,
    topic: &str,
    ty: (&str, &str),
    qos: QosProfile,
) -> Subscription<M> {
    let t = node.create_topic(&name(topic), MessageTypeName::new(ty.0, ty.1), &qos).unwrap();
    node.create_subscription(&t, Some(qos)).unwrap()
}

pub fn drain<M: 'static + serde::de::DeserializeOwned>(sub: &Subscription<M>) -> Vec<M> {
    std::iter::from_fn(|| sub.take().ok().flatten().map(|(m, _)| m)).collect()
}

/// The arm's side: joint states at 50 Hz and camera frames at 10 Hz; it records the commands.
pub struct Arm {
    joints: Publisher<JointState>,
    camera: Publisher<Image>,
    commands: Subscription<Float64MultiArray>,
    ticks: u64,
}

impl Arm {
    pub fn new(node: &mut Node, t: &NodeTopics) -> Self {
        Self {
            joints: publisher(node, &t.joint_states, ("sensor_msgs", "JointState"), reliable()).unwrap(),
            camera: publisher(node, &t.cameras[0], ("sensor_msgs", "Image"), reliable()).unwrap(),
            commands: subscription(node, &t.joint_command, ("std_msgs", "Float64MultiArray"), reliable()),
            ticks: 0,
        }
    }

    /// One 20 ms tick; returns the commands received since the last one.
    pub fn tick(&mut self) -> Vec<Float64MultiArray> {
        let header = Header::at(Time::now());
        let mut name: Vec<String> = (1..=7).map(|j| format!("panda_joint{j}")).collect();
        name.extend(["panda_finger_joint1".into(), "panda_finger_joint2".into()]);
        let mut position = HOME.to_vec();
        position.extend([0.02, 0.02]);
        let state = JointState { header: header.clone(), name, velocity: vec![0.0; 9], effort: vec![], position };
        let _ = self.joints.publish(state);
        if self.ticks.is_multiple_of(5) {
            let data = (0..32 * 32 * 3).map(|i| (i * 7 % 251) as u8).collect();
            let image = Image { header, height: 32, width: 32, encoding: "rgb8".into(), is_bigendian: 0, step: 96, data };
            let _ = self.camera.publish(image);
        }
        self.ticks += 1;
        drain(&self.commands)
    }
}

/// Runs `robot` (if any) every 20 ms for `seconds` while `each` sees the time.
pub fn run_for(seconds: f64, mut robot: Option<&mut Arm>, mut each: impl FnMut(f64, Vec<Float64MultiArray>) -> bool) {
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds {
        let commands = robot.as_mut().map_or(vec![], |r| r.tick());
        if each(start.elapsed().as_secs_f64(), commands) {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

pub fn instruction(text: &str) -> StringMsg {
    StringMsg { data: text.into() }
}

/// Ctrl-C: the node brakes, writes its statistics and exits 0.
pub fn sigint(child: &Child) {
    signal(child, libc::SIGINT);
}

/// Kills a process's middleware the way a broken one dies: gdb closes every epoll descriptor it has
/// (RustDDS's event loop and discovery each poll one), so their next `epoll_wait` fails with EBADF and
/// both loops end. Panics, saying what to install, when gdb is missing.
pub fn close_event_polls(pid: u32) {
    let fds: Vec<String> = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| std::fs::read_link(e.path()).is_ok_and(|l| l.to_string_lossy() == "anon_inode:[eventpoll]"))
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert!(!fds.is_empty(), "process {pid} has no epoll descriptor");
    let mut gdb = Command::new("gdb");
    gdb.args(["-p", &pid.to_string(), "-batch", "-nx"]);
    for fd in &fds {
        gdb.args(["-ex", &format!("call (int)close({fd})")]);
    }
    let out = gdb.output().expect("gdb (launch_scripts/bootstrap.sh installs it)");
    assert!(out.status.success(), "gdb: {}", String::from_utf8_lossy(&out.stderr));
}

pub fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as i32, sig) };
}

/// A keystore with every role's enclave, in a temporary directory, for one ROS domain.
pub struct SecuredDomain {
    pub dir: tempfile::TempDir,
    pub keystore: PathBuf,
    pub topics: NodeTopics,
    pub domain: u16,
}

impl SecuredDomain {
    pub fn new(k: u16) -> Self {
        let dir = tempfile::tempdir().unwrap();
        let keystore_dir = dir.path().join("keystore");
        keystore(&keystore_dir);
        Self { dir, keystore: keystore_dir, topics: topics(), domain: domain(k) }
    }

    pub fn enclave(&self, name: &str) -> PathBuf {
        self.keystore.join("enclaves").join(name)
    }

    pub fn path(&self, file: &str) -> PathBuf {
        self.dir.path().join(file)
    }

    /// A participant of enclave `enclave` (None: unauthenticated).
    pub fn participant(&self, enclave: Option<&str>, name: &str) -> Node {
        participant(self.domain, enclave.map(|e| self.enclave(e)).as_deref(), name).unwrap()
    }

    /// The node, secured (or not) for `run_for_s`; returns it with its stats and log files.
    pub fn node(&self, tag: &str, secured: bool, run_for_s: f64, params: &[&str]) -> (Child, PathBuf, PathBuf) {
        let (stats, log) = (self.path(&format!("{tag}.json")), self.path(&format!("{tag}.log")));
        let node = start_node(self.domain, secured.then_some(self.keystore.as_path()), run_for_s, &stats, &log, params);
        (node, stats, log)
    }
}

/// Sends instructions and keeps the newest status it has received.
pub struct Operator {
    _node: Node,
    instructions: Publisher<StringMsg>,
    status: Subscription<PolicyStatus>,
    pub last: Option<PolicyStatus>,
    pub statuses: usize,
}

impl Operator {
    pub fn new(mut node: Node, t: &NodeTopics) -> Self {
        let instructions = publisher(&mut node, &t.instruction, ("std_msgs", "String"), reliable()).unwrap();
        let status = subscription(&mut node, &t.status, ("playfusion_msgs", "PolicyStatus"), reliable());
        Self { _node: node, instructions, status, last: None, statuses: 0 }
    }

    pub fn send(&self, text: &str) {
        let _ = self.instructions.publish(instruction(text));
    }

    /// Takes what has arrived; the newest status so far.
    pub fn poll(&mut self) -> Option<&PolicyStatus> {
        let got = drain(&self.status);
        self.statuses += got.len();
        if let Some(newest) = got.into_iter().last() {
            self.last = Some(newest);
        }
        self.last.as_ref()
    }

    /// Sends `text` until the node reports RUNNING (the arm's side kept alive meanwhile).
    pub fn instruct_until_running(&mut self, text: &str, robot: Option<&mut Arm>, timeout_s: f64) -> bool {
        let mut running = false;
        run_for(timeout_s, robot, |_, _| {
            self.send(text);
            running = self.poll().is_some_and(|s| s.state == RUNNING);
            running
        });
        running
    }
}
