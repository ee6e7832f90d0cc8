//! `playfusion security`: SROS2 keystores without a ROS install. `create-keystore DIR` makes the CA and
//! the signed governance; `create-enclave DIR /NAME --role R` makes one participant's identity and its
//! permissions, for the node's topics as `serve` resolves them from the same preset and `--ros-args`;
//! `check DIR /NAME` checks an enclave offline, as a participant will.

use crate::ros::enclave_grants::{self, Role};
use crate::ros::parameters::node_config;
use crate::ros::ros_args::RosArgs;
use crate::ros::topics::NodeTopics;
use crate::security::{check_enclave, enclave_dir, Keystore};
use std::path::PathBuf;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Make a keystore: a CA (public/ca.cert.pem, private/ca.key.pem) and the domain's governance
    /// (enclaves/governance.p7s: authenticated participants only, everything encrypted and access-controlled).
    CreateKeystore {
        /// The keystore directory (ROS_SECURITY_KEYSTORE). It must not hold a keystore yet.
        dir: PathBuf,
    },
    /// Make (or remake) an enclave: an identity certificate and key, and permissions for exactly the
    /// topics of its role, signed by the keystore's CA.
    CreateEnclave(EnclaveArgs),
    /// Check an enclave as a participant will at start-up (certificate, key, signatures, subject, dates)
    /// and print what it may publish and subscribe; exits non-zero naming each problem.
    Check {
        /// The keystore directory (ROS_SECURITY_KEYSTORE).
        keystore: PathBuf,
        /// The enclave, e.g. /playfusion.
        enclave: String,
    },
}

#[derive(clap::Args)]
pub struct EnclaveArgs {
    /// The keystore directory (from create-keystore).
    keystore: PathBuf,
    /// The enclave's name, e.g. /playfusion; the node takes it with `--ros-args --enclave /playfusion`.
    enclave: String,
    /// What the participant may do: node (`playfusion serve`), operator (sends instructions), monitor
    /// (reads only) or robot (the arm's driver: joint states, images; reads commands).
    #[arg(long, value_enum)]
    role: Role,
    /// The node's preset (a ROS 2 params file), as `serve --config`: it names the robot's trajectory topic.
    #[arg(long)]
    config: Option<PathBuf>,
    /// The policy's camera names, in order (`playfusion inspect-checkpoint` lists them); one camera's
    /// topic is `camera/image_raw`.
    #[arg(long = "camera", default_value = "image")]
    cameras: Vec<String>,
    /// The node's ROS arguments (namespace, name, remaps), as `serve` takes them after --ros-args.
    #[arg(trailing_var_arg = true, allow_hyphen_values = true, hide = true)]
    ros_args: Vec<String>,
}

pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::CreateKeystore { dir } => {
            Keystore::create(&dir)?;
            println!("keystore {}: CA public/ca.cert.pem, governance enclaves/governance.p7s", dir.display());
            println!("keep {} off the robot once its enclaves are made", dir.join("private").display());
        }
        Command::CreateEnclave(a) => {
            let ros_args = RosArgs::parse(&a.ros_args)?;
            let files: Vec<PathBuf> = a.config.into_iter().collect();
            let robot = node_config(&files, &ros_args)?.robot;
            let topics = NodeTopics::resolve(&ros_args, robot, &a.cameras);
            let grant = enclave_grants::grant(a.role, &topics);
            let dir = Keystore::open(&a.keystore)?.create_enclave(&a.enclave, &grant)?;
            println!("enclave {} ({:?} of node {}): {}", a.enclave, a.role, topics.node, dir.display());
            for (what, list) in [("publish", &grant.publish), ("subscribe", &grant.subscribe)] {
                println!("  may {what}: {}", list.join(", "));
            }
        }
        Command::Check { keystore, enclave } => {
            let dir = enclave_dir(&keystore, &enclave);
            let report = check_enclave(&dir);
            if !report.subject.is_empty() {
                println!("enclave {enclave} ({}): {}, valid until {}", dir.display(), report.subject, report.not_after);
                for (what, list) in [("publish", &report.publish), ("subscribe", &report.subscribe)] {
                    println!("  may {what}: {}", list.join(", "));
                }
            }
            if !report.problems.is_empty() {
                anyhow::bail!("enclave {enclave} would be refused:\n  - {}", report.problems.join("\n  - "));
            }
            println!("  ok: a participant accepts this enclave");
        }
    }
    Ok(())
}
