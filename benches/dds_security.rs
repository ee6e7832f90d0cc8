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

use playfusion::msgs::messages::{Float64MultiArray, PolicyStatus, StringMsg};
use playfusion::util::stats::median;
use secure_peers::*;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

const ROUNDS: usize = 3;
const MEASURE_S: f64 = 12.0;

fn percentile(xs: &mut [f64], q: f64) -> f64 {
    xs.sort_by(f64::total_cmp);
    xs.get(((xs.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(f64::NAN)
}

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
    let tmp = tempfile::tempdir().unwrap();
    let ks = tmp.path().join("keystore");
    keystore(&ks);
    let enclave = |e: &str| secured.then(|| ks.join("enclaves").join(e));
    let (t, d) = (topics(), domain(k));
    let (stats, log) = (tmp.path().join("stats.json"), tmp.path().join("node.log"));
    let node = start_node(d, secured.then_some(ks.as_path()), 60.0, &stats, &log, &["control_rate_hz:=500", "output:=stream"]);
    let mut robot_node = participant(d, enclave("robot").as_deref(), "robot").unwrap();
    let mut robot = Arm::new(&mut robot_node, &t);
    let mut operator_node = participant(d, enclave("operator").as_deref(), "operator").unwrap();
    let operator = publisher::<StringMsg>(&mut operator_node, &t.instruction, ("std_msgs", "String"), reliable()).unwrap();
    let status = subscription::<PolicyStatus>(&mut operator_node, &t.status, ("playfusion_msgs", "PolicyStatus"), reliable());
    let (on, stop) = (Arc::new(AtomicBool::new(false)), Arc::new(AtomicBool::new(false)));
    let listen = listener(d, enclave("robot"), on.clone(), stop.clone());
    let mut running = false;
    run_for(40.0, Some(&mut robot), |_, _| {
        let _ = operator.publish(instruction("open the microwave"));
        running |= drain(&status).iter().any(|s| s.state == RUNNING);
        running
    });
    assert!(running, "the node never ran:\n{}", std::fs::read_to_string(&log).unwrap());
    on.store(true, Ordering::Relaxed);
    run_for(MEASURE_S, Some(&mut robot), |_, _| false);
    on.store(false, Ordering::Relaxed);
    stop.store(true, Ordering::Relaxed);
    let arrivals = listen.join().unwrap();
    sigint(&node);
    let summary = finish(node, &log, &stats);
    let mut intervals: Vec<f64> = arrivals.windows(2).map(|w| w[1] - w[0]).collect();
    let f = |k: &str| summary[k].as_f64().unwrap_or(f64::NAN);
    Round {
        node_p99_ms: f("interval_ms_p99"),
        received_p99_ms: percentile(&mut intervals, 0.99),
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
