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

#[path = "common/secure_peers.rs"]
mod secure_peers;

use playfusion::msgs::messages::{Float64MultiArray, PolicyStatus, StringMsg};
use playfusion::ros::enclave_grants::{grant, Role};
use playfusion::security::Keystore;
use secure_peers::*;
use std::path::Path;
use std::process::Child;
use std::time::Duration;

#[test]
fn an_authorised_operator_instructs_a_secured_node_and_an_unauthenticated_participant_gets_nothing_through() {
    let tmp = tempfile::tempdir().unwrap();
    let ks = tmp.path().join("keystore");
    keystore(&ks);
    let (t, d) = (topics(), domain(0));
    let (stats, log) = (tmp.path().join("stats.json"), tmp.path().join("node.log"));
    let node = start_node(d, Some(&ks), 40.0, &stats, &log, &[]);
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
    let node = start_node(d, Some(&ks), 40.0, &stats, &log, &[]);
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
        let status = start_node(domain(2), Some(keystore), 5.0, &stats, &log, &[]).wait().unwrap();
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

#[test]
fn a_secured_node_stopped_and_continued_streams_again_or_exits_non_zero() {
    // Secured, the node cannot hear its own status (RustDDS 0.15), so liveness watches RustDDS's
    // threads: after SIGSTOP/SIGCONT (Ctrl-Z, fg) it must never stay up deaf.
    let tmp = tempfile::tempdir().unwrap();
    let ks = tmp.path().join("keystore");
    keystore(&ks);
    let (t, d) = (topics(), domain(3));
    let enclave = |e: &str| ks.join("enclaves").join(e);
    let mut robot_node = participant(d, Some(&enclave("robot")), "robot").unwrap();
    let mut robot = Arm::new(&mut robot_node, &t);
    let mut operator_node = participant(d, Some(&enclave("operator")), "operator").unwrap();
    let operator = publisher::<StringMsg>(&mut operator_node, &t.instruction, ("std_msgs", "String"), reliable()).unwrap();
    let status = subscription::<PolicyStatus>(&mut operator_node, &t.status, ("playfusion_msgs", "PolicyStatus"), reliable());
    let mut outcomes = Vec::new();
    let (mut node, mut node_log): (Option<Child>, std::path::PathBuf) = (None, Default::default());
    for (i, pause_s) in [0.06, 0.3, 1.0, 2.0].into_iter().enumerate() {
        let (stats, log) = (tmp.path().join(format!("stats{i}.json")), tmp.path().join(format!("node{i}.log")));
        if node.as_mut().is_none_or(|n| n.try_wait().unwrap().is_some()) {
            node = Some(start_node(d, Some(&ks), 120.0, &stats, &log, &[]));
            node_log = log.clone();
            let mut running = false;
            run_for(40.0, Some(&mut robot), |_, _| {
                let _ = operator.publish(instruction(["open the microwave", "move the kettle"][i % 2]));
                running |= drain(&status).iter().any(|s| s.state == RUNNING);
                running
            });
            assert!(running, "the node never ran:\n{}", std::fs::read_to_string(&log).unwrap());
        }
        let n = node.as_mut().unwrap();
        signal(n, libc::SIGSTOP);
        std::thread::sleep(Duration::from_secs_f64(pause_s));
        signal(n, libc::SIGCONT);
        drain(&status);
        let (mut fresh, mut exited) = (0, None);
        run_for(15.0, Some(&mut robot), |elapsed, _| {
            if let Some(code) = n.try_wait().unwrap() {
                exited = Some(code);
                return true;
            }
            fresh += drain(&status).iter().filter(|s| s.state == RUNNING && elapsed > 0.5).count();
            fresh >= 3
        });
        let outcome = match exited {
            Some(code) => {
                assert!(!code.success(), "a node that stops working exits non-zero");
                let text = std::fs::read_to_string(&node_log).unwrap();
                assert!(text.contains("DDS stopped delivering"), "{text}");
                "exited"
            }
            None => {
                assert!(fresh >= 3, "after a {pause_s} s stop the node is up but its status no longer arrives (deaf)");
                "running"
            }
        };
        outcomes.push((pause_s, outcome));
    }
    println!("secured SIGSTOP/SIGCONT outcomes: {outcomes:?}");
    if let Some(mut n) = node {
        sigint(&n);
        n.wait().unwrap();
    }
}
