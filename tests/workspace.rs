//! The workspace at the command path's last step, as a property: random and adversarial chunks (far
//! outside the limits and the workspace, jumping every action), switches and holds at random ticks,
//! every blend mode, start poses just inside a keep-out plane, 1 kHz. Over 10^6 commands, no commanded
//! configuration puts a checked link past a boundary, and no joint limit is broken while stopping.

use playfusion::control::kinematics::Chain;
use playfusion::control::limits::ArmLimits;
use playfusion::control::scheduler::{Blend, ChunkScheduler, SchedulerConfig};
use playfusion::control::trajectory::TimedChunk;
use playfusion::control::workspace::{Workspace, WorkspaceConfig};
use playfusion::control::workspace_guard::WorkspaceGuard;
use proptest::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};

const RATE: f64 = 1000.0;
const TICKS: usize = 2000;
const CASES: u32 = 640;
static COMMANDS: AtomicU64 = AtomicU64::new(0);

/// The ready pose.
const READY: [f64; 7] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];

fn blend() -> impl Strategy<Value = Blend> {
    prop_oneof![
        Just(Blend::None),
        (0.0f64..0.5).prop_map(|window_s| Blend::Linear { window_s }),
        (0.0f64..1.0).prop_map(|decay| Blend::Ensemble { decay }),
        (0.0f64..0.5).prop_map(|overlap_s| Blend::Inpaint { overlap_s }),
    ]
}

/// Chunks of targets around the ready pose, up to +-2 rad per joint and jumping between actions.
fn chunks() -> impl Strategy<Value = Vec<(usize, Vec<Vec<f64>>)>> {
    prop::collection::vec((0usize..TICKS, prop::collection::vec(prop::collection::vec(-2.0f64..2.0, 8), 1..=16)), 1..8)
}

fn workspace(table_m: f64, wall_m: f64) -> WorkspaceConfig {
    WorkspaceConfig {
        enabled: true,
        // The table under the TCP, a wall in front (x <= wall_m), the box of the defaults.
        keep_out_planes: vec![0.0, 0.0, 1.0, table_m, -1.0, 0.0, 0.0, -wall_m],
        keep_out_margin_m: 0.0,
        min_flange_radius_m: 0.1,
        ..WorkspaceConfig::default()
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: CASES, ..ProptestConfig::default() })]

    fn no_commanded_configuration_leaves_the_workspace(
        start in prop::collection::vec(-0.3f64..0.3, 7),
        below in 0.0f64..0.05,
        ahead in 0.0f64..0.05,
        events in chunks(),
        holds in prop::collection::vec(0usize..TICKS, 0..3),
        blend in blend(),
        bandwidth in 0.5f64..20.0,
    ) {
        let limits = ArmLimits::panda();
        let chain = Chain::panda();
        let measured: Vec<f64> = READY.iter().zip(&start).zip(&limits.joints).map(|((q, d), l)| (q + d).clamp(l.position_min, l.position_max)).collect();
        // The start pose's TCP just above the table and just behind the wall (0-5 cm).
        let frames = chain.frames(&measured);
        let tcp = frames[chain.links().iter().position(|l| *l == "panda_hand_tcp").unwrap()].translation.vector;
        let flange = frames[chain.links().iter().position(|l| *l == "panda_link8").unwrap()].translation.vector;
        let ws = workspace(tcp.z.min(flange.z) - below, tcp.x.max(flange.x) + ahead);
        let check = Workspace::new(&ws, &chain).unwrap();
        let guard = WorkspaceGuard::new(chain.clone(), Workspace::new(&ws, &chain).unwrap());
        let config = SchedulerConfig { blend, tracking_bandwidth_hz: bandwidth, max_chunks: 8 };
        let s = ChunkScheduler::new(limits.clone(), config, RATE, &measured, 0.04, 0.0).unwrap();
        let Ok(mut s) = s.with_workspace(guard) else {
            // The start pose breaks another boundary (the box, the column): refused, as at start-up.
            prop_assert!(check.clearance(&frames).clearance_m < 0.0);
            return Ok(());
        };
        let mut events = events;
        events.sort_by_key(|e| e.0);
        let (mut out, mut next) = (Vec::with_capacity(TICKS), 0);
        for k in 0..TICKS {
            let now = k as f64 / RATE;
            while next < events.len() && events[next].0 <= k {
                let actions = events[next].1.iter().map(|a| a.iter().enumerate().map(|(j, d)| if j < 7 { READY[j] + d } else { 0.04 }).collect()).collect();
                let _ = s.accept(TimedChunk { t_obs_s: now, dt_s: 0.1, actions }, now);
                next += 1;
            }
            if holds.contains(&k) {
                s.hold();
            }
            let c = s.tick(now);
            let v = check.clearance(&chain.frames(&c.joints));
            prop_assert!(v.clearance_m >= 0.0, "tick {}: {}", k, v);
            out.push(c.joints);
        }
        COMMANDS.fetch_add(out.len() as u64, Ordering::Relaxed);
        if let Err(e) = limits.audit(&out, 1.0 / RATE) {
            prop_assert!(false, "{}", e);
        }
    }
}

/// Runs the property and counts the commands it checked.
#[test]
fn no_commanded_configuration_leaves_the_workspace_over_a_million_commands() {
    no_commanded_configuration_leaves_the_workspace();
    let n = COMMANDS.load(Ordering::Relaxed);
    assert!(n >= 1_000_000, "{n} commands checked (cases whose start pose is refused check none)");
}
