//! What DDS security costs the command stream (issue 18's target): the node at 500 Hz (`output:
//! stream`, the bundled kitchen policy) with and without SROS2 security, in alternating rounds on the
//! same machine. Each round: the arm's side publishes joint states (50 Hz) and camera frames (10 Hz),
//! an operator instructs, and a listener on the robot's side times every joint command it receives
//! for `MEASURE_S` of RUNNING. Prints, per mode, the medians over rounds of: the node's command
//! interval p99 (its own clock), the received interval p99 and rate at the listener, and the node's
//! CPU use; and writes them to .cache/bench/dds_security.json.
//!
//! `cargo bench --bench dds_security` (launch_scripts/bench.sh runs it).

#[path = "../tests/common/secure_peers.rs"]
mod secure_peers;

use playfusion::msgs::messages::Float64MultiArray;
use playfusion::util::stats::{median, percentile};
use secure_peers::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const ROUNDS: usize = 3;
const MEASURE_S: f64 = 12.0;

/// Times every command received while `on` holds (its own participant and thread, polling at 5 kHz).
fn listener(
    domain: u16,
    enclave: Option<std::path::PathBuf>,
    on: Arc<AtomicBool>,
    stop: Arc<AtomicBool>,
) -> std::thread::JoinHandle<Vec<f64>> {
    std::thread::spawn(move || {
        let mut node = participant(domain, enclave.as_deref(), "listener").unwrap();
        let sub = subscription::<Float64MultiArray>(&mut node, &topics().joint_command, ("std_msgs", "Float64MultiArray"), reliable());
        let (start, mut arrivals) = (Instant::now(), Vec::new());
        while !stop.load(Ordering::Relaxed) {
            for _ in drain(&sub) {
                if on.load(Ordering::Relaxed) {
                    arrivals.push(start.elapsed().as_secs_f64() * 1e3);
                }
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        arrivals
    })
}

struct Round {
    node_p99_ms: f64,
    received_p99_ms: f64,
    received_hz: f64,
    cpu_percent: f64,
}

fn round(secured: bool, k: u16) -> Round {
    let sd = SecuredDomain::new(k);
    let enclave = |e: &'static str| secured.then_some(e);
    let (node, stats, log) = sd.node("node", secured, 60.0, &["control_rate_hz:=500", "output:=stream"]);
    let mut robot_node = sd.participant(enclave("robot"), "robot");
    let mut robot = Arm::new(&mut robot_node, &sd.topics);
    let mut operator = Operator::new(sd.participant(enclave("operator"), "operator"), &sd.topics);
    let (on, stop) = (Arc::new(AtomicBool::new(false)), Arc::new(AtomicBool::new(false)));
    let listen = listener(sd.domain, secured.then(|| sd.enclave("robot")), on.clone(), stop.clone());
    let running = operator.instruct_until_running("open the microwave", Some(&mut robot), 40.0);
    assert!(running, "the node never ran:\n{}", std::fs::read_to_string(&log).unwrap());
    on.store(true, Ordering::Relaxed);
    run_for(MEASURE_S, Some(&mut robot), |_, _| false);
    on.store(false, Ordering::Relaxed);
    stop.store(true, Ordering::Relaxed);
    let arrivals = listen.join().unwrap();
    sigint(&node);
    let summary = finish(node, &log, &stats);
    let intervals: Vec<f64> = arrivals.windows(2).map(|w| w[1] - w[0]).collect();
    let f = |k: &str| summary[k].as_f64().unwrap_or(f64::NAN);
    Round {
        node_p99_ms: f("interval_ms_p99"),
        received_p99_ms: percentile(&intervals, 0.99),
        received_hz: arrivals.len() as f64 / MEASURE_S,
        cpu_percent: 100.0 * f("cpu_seconds") / f("streaming_seconds"),
    }
}

fn main() {
    let mut rounds: [Vec<Round>; 2] = [vec![], vec![]];
    for r in 0..ROUNDS {
        for (m, secured) in [false, true].into_iter().enumerate() {
            let x = round(secured, (r * 2 + m) as u16 % 4);
            eprintln!(
                "round {r} {}: node p99 {:.2} ms, received p99 {:.2} ms at {:.0} Hz, CPU {:.0}%",
                if secured { "secured" } else { "open" },
                x.node_p99_ms,
                x.received_p99_ms,
                x.received_hz,
                x.cpu_percent
            );
            rounds[m].push(x);
        }
    }
    let med = |m: usize, f: fn(&Round) -> f64| median(&rounds[m].iter().map(f).collect::<Vec<_>>());
    let mut out = serde_json::Map::new();
    println!("| DDS security | node interval p99 (ms) | received interval p99 (ms) | received rate (Hz) | node CPU (%) |");
    println!("|---|---|---|---|---|");
    for (m, label) in [(0, "off"), (1, "SROS2 enclave (Enforce)")] {
        let row = [med(m, |r| r.node_p99_ms), med(m, |r| r.received_p99_ms), med(m, |r| r.received_hz), med(m, |r| r.cpu_percent)];
        println!("| {label} | {:.2} | {:.2} | {:.0} | {:.0} |", row[0], row[1], row[2], row[3]);
        out.insert(
            label.into(),
            serde_json::json!({"node_interval_ms_p99": row[0], "received_interval_ms_p99": row[1], "received_hz": row[2], "node_cpu_percent": row[3], "rounds": ROUNDS}),
        );
    }
    let dir = root().join(".cache/bench");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("dds_security.json"), serde_json::to_string_pretty(&out).unwrap()).unwrap();
}
