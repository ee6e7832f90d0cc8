//! SROS2 DDS security, over real DDS between processes: `playfusion serve` in Enforce mode with a
//! keystore from `playfusion security`, and peers that are RustDDS participants with their own
//! enclaves (the PyPI rclpy wheels' Fast DDS is built without security, docs/security.md "Running securely").
//!
//! - an authorised operator instructs the node, the authorised robot receives its commands, and an
//!   unauthenticated participant on the same domain receives nothing and instructs nothing;
//! - a monitor, whose permissions lack the instruction topic, cannot publish it, and neither can a
//!   participant with the monitor's identity and permissions forged under another CA, or one whose
//!   identity is from another CA;
//! - a tampered permissions document, or an enclave that is missing, stops start-up.

#[path = "common/secure_peers.rs"]
mod secure_peers;

use playfusion::msgs::messages::{Float64MultiArray, PolicyStatus, StringMsg};
use playfusion::ros::enclave_grants::{grant, Role};
use playfusion::security::Keystore;
use secure_peers::*;
use std::time::Duration;

/// How far the commands are from the pose the arm reports (rad).
fn distance_from_home(commands: &[Float64MultiArray]) -> f64 {
    commands.iter().flat_map(|c| c.data.iter().zip(HOME).map(|(a, b)| (a - b).abs())).fold(0.0, f64::max)
}

#[test]
fn an_authorised_operator_instructs_a_secured_node_and_an_unauthenticated_participant_gets_nothing_through() {
    let sd = SecuredDomain::new(0);
    let t = &sd.topics;
    let (node, stats, log) = sd.node("node", true, 40.0, &[]);
    let mut robot_node = sd.participant(Some("robot"), "robot");
    let mut robot = Arm::new(&mut robot_node, t);
    let mut operator = Operator::new(sd.participant(Some("operator"), "operator"), t);
    let mut intruder_node = sd.participant(None, "intruder");
    let intruder = publisher::<StringMsg>(&mut intruder_node, &t.instruction, ("std_msgs", "String"), reliable()).unwrap();
    let intruder_commands =
        subscription::<Float64MultiArray>(&mut intruder_node, &t.joint_command, ("std_msgs", "Float64MultiArray"), reliable());
    let intruder_status = subscription::<PolicyStatus>(&mut intruder_node, &t.status, ("playfusion_msgs", "PolicyStatus"), reliable());

    // 1. The node is up and heard by the operator, waiting for an instruction; meanwhile the intruder
    //    keeps instructing it (3 s more once it waits), and the arm is not moved.
    let (mut moved, mut waiting_since) = (0.0f64, None);
    run_for(33.0, Some(&mut robot), |now, cmds| {
        let _ = intruder.publish(instruction("open the microwave"));
        moved = moved.max(distance_from_home(&cmds));
        if operator.poll().is_some_and(|s| s.state == WAITING_FOR_INSTRUCTION) {
            waiting_since.get_or_insert(now);
        }
        waiting_since.is_some_and(|w| now > w + 3.0)
    });
    let log_text = || std::fs::read_to_string(&log).unwrap();
    let before = operator.last.clone().unwrap_or_else(|| panic!("no status reached the operator:\n{}", log_text()));
    assert!(waiting_since.is_some(), "the node never waited for an instruction: {before:?}\n{}", log_text());
    assert_eq!(
        (before.state, before.instruction.as_str()),
        (WAITING_FOR_INSTRUCTION, ""),
        "the intruder's instruction got through: {before:?}"
    );
    assert!(moved < 1e-6, "the arm was commanded {moved} rad from its pose before any authorised instruction");

    // 2. The operator's instruction is taken, and the command stream reaches the authorised robot.
    let mut commands = 0;
    run_for(20.0, Some(&mut robot), |_, cmds| {
        operator.send("open the microwave");
        commands += cmds.len();
        commands > 25 && operator.poll().is_some_and(|s| s.state == RUNNING)
    });
    let running = operator.last.clone().unwrap();
    assert_eq!((running.state, running.instruction.as_str()), (RUNNING, "open the microwave"), "{running:?}");
    assert!(commands > 25, "the robot received {commands} commands in 20 s of RUNNING");

    // 3. The intruder still cannot change the task; it never saw a command or a status.
    run_for(2.0, Some(&mut robot), |_, _| {
        let _ = intruder.publish(instruction("slide the cabinet door"));
        operator.poll();
        false
    });
    assert_eq!(operator.last.as_ref().unwrap().instruction, "open the microwave");
    let (leaked_commands, leaked_statuses) = (drain(&intruder_commands).len(), drain(&intruder_status).len());
    assert_eq!((leaked_commands, leaked_statuses), (0, 0), "an unauthenticated participant received the node's traffic");

    sigint(&node);
    let summary = finish(node, &log, &stats);
    assert_eq!(summary["dds_security"], true);
    assert_eq!(summary["instructions_accepted"], 1, "only the operator's instruction counts: {summary}");
    // The intruder's packets are refused by DDS security, one log line per kind and 5 s, the rest counted.
    let text = log_text();
    let unprotected = text.lines().filter(|l| l.contains("unprotected message")).count();
    let suppressed = summary["dds_log_lines_suppressed"].as_u64().unwrap();
    assert!(suppressed > 100, "the refused packets were not counted ({suppressed} suppressed)");
    assert!(unprotected <= 200, "{unprotected} log lines for the intruder's packets in ~40 s: not rate-limited");
    println!("intruder: {unprotected} log lines, {suppressed} suppressed");
}

/// An enclave directory with the monitor's real identity, but permissions that grant the instruction
/// topic and a governance, both signed by another CA (whose certificate it names as permissions CA).
fn forged_monitor(sd: &SecuredDomain, rogue_monitor: &std::path::Path) -> std::path::PathBuf {
    let forged = sd.path("forged");
    std::fs::create_dir_all(&forged).unwrap();
    for file in ["cert.pem", "key.pem", "identity_ca.cert.pem"] {
        std::fs::copy(sd.enclave("monitor").join(file), forged.join(file)).unwrap();
    }
    for file in ["permissions.p7s", "permissions_ca.cert.pem", "governance.p7s"] {
        std::fs::copy(rogue_monitor.join(file), forged.join(file)).unwrap();
    }
    forged
}

#[test]
fn a_peer_without_the_instruction_topic_in_its_permissions_is_refused() {
    let sd = SecuredDomain::new(1);
    let t = &sd.topics;
    let (node, stats, log) = sd.node("node", true, 40.0, &[]);

    // The monitor's own participant refuses to create the writer its permissions do not grant.
    let mut monitor_node = sd.participant(Some("monitor"), "monitor");
    let refused = publisher::<StringMsg>(&mut monitor_node, &t.instruction, ("std_msgs", "String"), reliable());
    let err = refused.err().expect("a monitor created an instruction writer");
    assert!(err.to_lowercase().contains("security"), "{err}");
    let status = subscription::<PolicyStatus>(&mut monitor_node, &t.status, ("playfusion_msgs", "PolicyStatus"), reliable());

    // Forged permissions on the monitor's identity: its own participant accepts them, the node must
    // not. And a participant whose identity itself comes from another CA.
    let rogue = Keystore::create(&sd.path("rogue")).unwrap();
    let rogue_monitor = rogue.create_enclave("/monitor", &grant(Role::Operator, t)).unwrap();
    let mut forger = participant(sd.domain, Some(&forged_monitor(&sd, &rogue_monitor)), "forger").unwrap();
    let forger_pub = publisher::<StringMsg>(&mut forger, &t.instruction, ("std_msgs", "String"), reliable()).unwrap();
    let mut stranger = participant(sd.domain, Some(&rogue_monitor), "stranger").unwrap();
    let stranger_pub = publisher::<StringMsg>(&mut stranger, &t.instruction, ("std_msgs", "String"), reliable()).unwrap();

    let mut seen: Vec<PolicyStatus> = Vec::new();
    run_for(30.0, None, |_, _| {
        let _ = forger_pub.publish(instruction("open the microwave"));
        let _ = stranger_pub.publish(instruction("open the microwave"));
        seen.extend(drain(&status));
        seen.len() >= 40
    });
    assert!(seen.len() >= 40, "only {} statuses reached the monitor in 30 s:\n{}", seen.len(), std::fs::read_to_string(&log).unwrap());
    let taken: Vec<&str> = seen.iter().map(|s| s.instruction.as_str()).filter(|i| !i.is_empty()).collect();
    assert!(taken.is_empty(), "a forged or foreign participant's instruction was taken: {taken:?}");

    // The node was listening all along: the operator's instruction is taken at once.
    let mut operator = Operator::new(sd.participant(Some("operator"), "operator"), t);
    run_for(20.0, None, |_, _| {
        operator.send("slide the cabinet door");
        operator.poll().is_some_and(|s| s.instruction == "slide the cabinet door")
    });
    assert_eq!(operator.last.unwrap().instruction, "slide the cabinet door", "the operator was not heard either");
    sigint(&node);
    let summary = finish(node, &log, &stats);
    assert_eq!(summary["instructions_accepted"], 1, "{summary}");
}

#[test]
fn a_tampered_permissions_document_or_a_missing_enclave_stops_start_up() {
    let sd = SecuredDomain::new(2);
    let refusal = |keystore: &std::path::Path, tag: &str| -> String {
        let (stats, log) = (sd.path(&format!("{tag}.json")), sd.path(&format!("{tag}.log")));
        let status = start_node(sd.domain, Some(keystore), 5.0, &stats, &log, &[]).wait().unwrap();
        let text = std::fs::read_to_string(&log).unwrap();
        assert!(!status.success(), "{tag}: the node started:\n{text}");
        assert!(!stats.exists(), "{tag}: the node ran");
        text
    };
    // One topic renamed inside the signed text: the signature no longer holds.
    let p7s = sd.enclave("playfusion").join("permissions.p7s");
    let signed = std::fs::read_to_string(&p7s).unwrap();
    assert!(signed.contains("<topic>rt/playfusion/instruction</topic>"));
    std::fs::write(&p7s, signed.replace("<topic>rt/playfusion/instruction</topic>", "<topic>rt/playfusion/instructiom</topic>")).unwrap();
    let text = refusal(&sd.keystore, "tampered");
    assert!(text.contains("DDS security refused enclave /playfusion"), "{text}");
    // `playfusion security check` names the file, offline, and passes an untouched enclave.
    let check =
        |enclave: &str| std::process::Command::new(BIN).args(["security", "check"]).arg(&sd.keystore).arg(enclave).output().unwrap();
    let out = check("/playfusion");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("permissions.p7s") && err.contains("does not verify"), "{err}");
    let out = check("/operator");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("may publish: ")
            && String::from_utf8_lossy(&out.stdout).contains("rt/playfusion/instruction")
    );
    let missing = sd.path("empty");
    std::fs::create_dir_all(&missing).unwrap();
    let text = refusal(&missing, "missing");
    assert!(text.contains("enclave /playfusion") && text.contains("lacks identity_ca.cert.pem, cert.pem, key.pem"), "{text}");
}

/// The Panda's joint velocity limits (rad/s), which the kitchen preset's arm has.
const PANDA_VEL: [f64; 7] = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61];

/// The largest step between consecutive commands, per joint, over the velocity limit for one period.
fn worst_step_over_limit(commands: &[Float64MultiArray], period_s: f64) -> f64 {
    commands
        .windows(2)
        .flat_map(|w| (0..7).map(move |j| (w[1].data[j] - w[0].data[j]).abs() / (PANDA_VEL[j] * period_s)))
        .fold(0.0, f64::max)
}

#[test]
fn a_secured_node_stopped_and_continued_goes_on_streaming_and_a_dead_middleware_is_a_fault() {
    // Secured, the node cannot hear its own status (RustDDS 0.15), so liveness watches RustDDS's
    // threads. A stop and continue (Ctrl-Z, fg) must not end them; a dead middleware must end the node.
    let sd = SecuredDomain::new(3);
    let mut robot_node = sd.participant(Some("robot"), "robot");
    let mut robot = Arm::new(&mut robot_node, &sd.topics);
    let mut operator = Operator::new(sd.participant(Some("operator"), "operator"), &sd.topics);
    let (mut node, _, log) = sd.node("node", true, 120.0, &[]);
    let log_text = || std::fs::read_to_string(&log).unwrap();
    for (i, pause_s) in [0.01, 0.06, 0.3, 2.0].into_iter().enumerate() {
        let text = ["open the microwave", "move the kettle"][i % 2];
        assert!(operator.instruct_until_running(text, Some(&mut robot), 40.0), "never ran:\n{}", log_text());
        let mut commands = Vec::new();
        run_for(0.5, Some(&mut robot), |_, c| {
            commands.extend(c);
            false
        });
        signal(&node, libc::SIGSTOP);
        std::thread::sleep(Duration::from_secs_f64(pause_s));
        signal(&node, libc::SIGCONT);
        operator.poll();
        let statuses_before = operator.statuses;
        run_for(10.0, Some(&mut robot), |_, c| {
            commands.extend(c);
            operator.poll();
            assert!(node.try_wait().unwrap().is_none(), "the node exited after a {pause_s} s stop:\n{}", log_text());
            operator.statuses >= statuses_before + 5
        });
        assert!(operator.statuses >= statuses_before + 5, "after a {pause_s} s stop the status no longer arrives");
        // 50 Hz commands; 1.05: rounding of the braking profile.
        let worst = worst_step_over_limit(&commands, 0.02);
        assert!(worst <= 1.05, "around a {pause_s} s stop a command stepped {worst:.2}x the velocity limit");
    }
    run_for(10.0, Some(&mut robot), |_, _| false);
    assert!(node.try_wait().unwrap().is_none(), "the node still runs 10 s after the last stop");

    // The middleware really dies: both RustDDS loops end on EBADF; the node faults and exits 1.
    close_event_polls(node.id());
    let mut exited = None;
    run_for(15.0, Some(&mut robot), |_, _| {
        exited = node.try_wait().unwrap();
        exited.is_some()
    });
    let code = exited.expect("a node whose middleware died exits");
    assert_eq!(code.code(), Some(1), "{}", log_text());
    assert!(log_text().contains("DDS stopped delivering"), "{}", log_text());
}
