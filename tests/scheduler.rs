//! The chunk-execution scheduler: stamping and skipping, blending, pre-emption, holds, start-up, and
//! (property tests) that no command it ever emits breaks a limit, whatever chunks and timing it gets.

use playfusion::control::limits::ArmLimits;
use playfusion::control::scheduler::{Blend, ChunkScheduler, Command, SchedulerConfig};
use playfusion::control::trajectory::TimedChunk;
use proptest::prelude::*;

const HOME: [f64; 7] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];

fn chunk(t_obs: f64, dt: f64, h: usize, f: impl Fn(usize, usize) -> f64) -> TimedChunk {
    TimedChunk { t_obs_s: t_obs, dt_s: dt, actions: (0..h).map(|k| (0..8).map(|c| f(k, c)).collect()).collect() }
}

fn run(s: &mut ChunkScheduler, t0: f64, rate: f64, ticks: usize, out: &mut Vec<Command>) {
    for k in 0..ticks {
        out.push(s.tick(t0 + k as f64 / rate));
    }
}

fn joints(cmds: &[Command]) -> Vec<Vec<f64>> {
    cmds.iter().map(|c| c.joints.clone()).collect()
}

#[test]
fn starts_at_the_measured_pose_and_waits_for_a_plan() {
    let mut s = ChunkScheduler::new(ArmLimits::fr3(), SchedulerConfig::default(), 100.0, &HOME, 0.04);
    let mut out = Vec::new();
    run(&mut s, 0.0, 100.0, 50, &mut out);
    for c in &out {
        assert_eq!(c.joints, HOME.to_vec(), "no motion without a plan");
    }
}

#[test]
fn tracks_a_chunk_and_skips_actions_already_in_the_past() {
    let rate = 100.0;
    let mut s = ChunkScheduler::new(ArmLimits::fr3(), SchedulerConfig { blend: Blend::None, ..Default::default() }, rate, &HOME, 0.04);
    // A slow ramp on joint 0: 0.05 rad per 0.1 s action, observed at t = 1.0, arriving 0.3 s late.
    let c = chunk(1.0, 0.1, 16, |k, col| if col == 0 { 0.05 * k as f64 } else if col < 7 { HOME[col] } else { 0.04 });
    s.accept(c, 1.3).unwrap();
    let mut out = Vec::new();
    run(&mut s, 1.3, rate, 150, &mut out);
    ArmLimits::fr3().audit(&joints(&out), 1.0 / rate).unwrap();
    // The stream heads for where the plan is *now* (0.15 rad at 1.3 s), not where it started (0.0).
    let after = out.iter().find(|c| c.t_s >= 1.9).unwrap();
    let planned_now = 0.05 * (after.t_s - 1.0) / 0.1;
    assert!((after.joints[0] - planned_now).abs() < 0.03, "tracks the current plan: {} vs {planned_now}", after.joints[0]);
    assert!(out.iter().all(|c| c.joints[0] >= -1e-9), "never replays the stale start of the chunk");
    let last = out.last().unwrap();
    assert!((last.joints[0] - 0.75).abs() < 0.02, "ends at the chunk's last action: {}", last.joints[0]);
}

#[test]
fn a_switch_blends_without_a_jump_and_preempts_the_old_plan() {
    let rate = 500.0;
    let limits = ArmLimits::fr3();
    let mut s = ChunkScheduler::new(limits.clone(), SchedulerConfig { blend: Blend::Linear { window_s: 0.2 }, ..Default::default() }, rate, &HOME, 0.04);
    let up = chunk(0.0, 0.1, 16, |k, col| if col == 1 { HOME[1] + 0.02 * k as f64 } else if col < 7 { HOME[col] } else { 0.04 });
    s.accept(up, 0.0).unwrap();
    let mut out = Vec::new();
    run(&mut s, 0.0, rate, 300, &mut out);
    // New instruction at 0.6 s: a plan going the other way.
    let down = chunk(0.6, 0.1, 16, |k, col| if col == 1 { HOME[1] + 0.12 - 0.02 * k as f64 } else if col < 7 { HOME[col] } else { 0.0 });
    s.accept(down, 0.6).unwrap();
    run(&mut s, 0.6, rate, 600, &mut out);
    limits.audit(&joints(&out), 1.0 / rate).unwrap();
    let peak = out.iter().map(|c| c.joints[1]).fold(f64::MIN, f64::max);
    let end = out.last().unwrap().joints[1];
    assert!(peak < HOME[1] + 0.16, "turned around after the switch (peak {peak})");
    assert!(end < HOME[1] - 0.05, "follows the new plan: {end}");
    let max_step = out.windows(2).map(|w| (w[1].joints[1] - w[0].joints[1]).abs()).fold(0.0, f64::max);
    assert!(max_step <= limits.joints[1].velocity / rate + 1e-9, "no jump: {max_step}");
    assert!(out.last().unwrap().gripper_m < 0.04, "gripper follows the new plan within its speed");
}

#[test]
fn hold_brakes_to_rest_within_limits_and_a_new_plan_resumes() {
    let rate = 1000.0;
    let limits = ArmLimits::fr3();
    let mut s = ChunkScheduler::new(limits.clone(), SchedulerConfig::default(), rate, &HOME, 0.04);
    // A fast plan: joint 0 sweeps 2 rad in 1 s (faster than the arm may go: the filter caps it).
    s.accept(chunk(0.0, 0.1, 16, |k, col| if col == 0 { 0.2 * k as f64 } else if col < 7 { HOME[col] } else { 0.04 }), 0.0).unwrap();
    let mut out = Vec::new();
    run(&mut s, 0.0, rate, 500, &mut out);
    s.hold();
    assert!(s.is_holding());
    run(&mut s, 0.5, rate, 1000, &mut out);
    limits.audit(&joints(&out), 1.0 / rate).unwrap();
    let n = out.len();
    assert!((out[n - 1].joints[0] - out[n - 2].joints[0]).abs() < 1e-9, "at rest after the hold");
    s.accept(chunk(1.5, 0.1, 16, |_, col| if col < 7 { HOME[col] } else { 0.04 }), 1.5).unwrap();
    run(&mut s, 1.5, rate, 3000, &mut out);
    limits.audit(&joints(&out), 1.0 / rate).unwrap();
    assert!((out.last().unwrap().joints[0] - HOME[0]).abs() < 1e-3, "resumed and went home");
}

#[test]
fn replanning_starts_before_the_executed_part_runs_out() {
    let mut s = ChunkScheduler::new(ArmLimits::fr3(), SchedulerConfig::default(), 100.0, &HOME, 0.04);
    assert!(s.replan_due(0.0, 8, 0.05), "no plan yet: plan now");
    s.accept(chunk(1.0, 0.1, 16, |_, col| if col < 7 { HOME[col] } else { 0.04 }), 1.0).unwrap();
    assert!(!s.replan_due(1.2, 8, 0.1), "T_a = 8 actions run to 1.8 s");
    assert!(s.replan_due(1.71, 8, 0.1), "with 0.1 s of expected latency, start at 1.7 s");
}

#[test]
fn malformed_chunks_are_rejected_and_change_nothing() {
    let mut s = ChunkScheduler::new(ArmLimits::fr3(), SchedulerConfig::default(), 100.0, &HOME, 0.04);
    let bad = chunk(0.0, 0.1, 4, |k, c| if k == 2 && c == 3 { f64::NAN } else { 0.0 });
    assert!(s.accept(bad, 0.0).unwrap_err().to_string().contains("not finite"));
    let narrow = TimedChunk { t_obs_s: 0.0, dt_s: 0.1, actions: vec![vec![0.0; 7]] };
    assert!(s.accept(narrow, 0.0).is_err());
    assert!(s.active().is_none() && s.is_holding());
}

#[derive(Debug, Clone)]
enum Event {
    Chunk { at_tick: usize, obs_lag_ticks: usize, dt: f64, actions: Vec<Vec<f64>> },
    Hold { at_tick: usize },
}

fn event(h: usize) -> impl Strategy<Value = Event> {
    prop_oneof![
        4 => (0usize..400, 0usize..60, prop_oneof![Just(0.05), Just(0.1), Just(0.2)], prop::collection::vec(prop::collection::vec(-4.0f64..5.0, 8), 1..=h))
            .prop_map(|(at_tick, obs_lag_ticks, dt, actions)| Event::Chunk { at_tick, obs_lag_ticks, dt, actions }),
        1 => (0usize..400).prop_map(|at_tick| Event::Hold { at_tick }),
    ]
}

fn blend() -> impl Strategy<Value = Blend> {
    prop_oneof![Just(Blend::None), (0.0f64..0.5).prop_map(|window_s| Blend::Linear { window_s }), (0.0f64..1.0).prop_map(|decay| Blend::Ensemble { decay })]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, ..ProptestConfig::default() })]

    /// Adversarial chunks (far outside the limits, jumping every action), switches at random ticks,
    /// stale observation stamps, holds, any blend mode and control rate: every command stays in limits.
    #[test]
    fn no_command_ever_breaks_a_limit(
        panda in any::<bool>(),
        rate in prop_oneof![Just(100.0), Just(500.0), Just(1000.0)],
        start in prop::collection::vec(-1.0f64..1.0, 7),
        events in prop::collection::vec(event(16), 1..12),
        blend in blend(),
        bandwidth in 0.5f64..20.0,
    ) {
        let limits = if panda { ArmLimits::panda() } else { ArmLimits::fr3() };
        // A start pose inside the limits.
        let measured: Vec<f64> = start.iter().zip(&limits.joints).map(|(u, l)| l.position_min + (u + 1.0) / 2.0 * (l.position_max - l.position_min)).collect();
        let config = SchedulerConfig { blend, tracking_bandwidth_hz: bandwidth, max_chunks: 8 };
        let mut s = ChunkScheduler::new(limits.clone(), config, rate, &measured, 0.04);
        let mut events = events;
        events.sort_by_key(|e| match e { Event::Chunk { at_tick, .. } | Event::Hold { at_tick } => *at_tick });
        let ticks = 600;
        let (mut out, mut next) = (Vec::with_capacity(ticks), 0);
        for k in 0..ticks {
            let now = k as f64 / rate;
            while next < events.len() {
                match &events[next] {
                    Event::Chunk { at_tick, obs_lag_ticks, dt, actions } if *at_tick <= k => {
                        let t_obs = now - *obs_lag_ticks as f64 / rate;
                        s.accept(TimedChunk { t_obs_s: t_obs, dt_s: *dt, actions: actions.clone() }, now).unwrap();
                    }
                    Event::Hold { at_tick } if *at_tick <= k => s.hold(),
                    _ => break,
                }
                next += 1;
            }
            out.push(s.tick(now));
        }
        let cmds = joints(&out);
        let first: Vec<f64> = cmds[0].clone();
        for (q, m) in first.iter().zip(&measured) {
            prop_assert!((q - m).abs() <= 2.62 / rate + 1e-9, "first command starts at the measured pose");
        }
        if let Err(e) = limits.audit(&cmds, 1.0 / rate) {
            prop_assert!(false, "{}", e);
        }
        for c in &out {
            prop_assert!(c.gripper_m >= limits.gripper_min_m && c.gripper_m <= limits.gripper_max_m);
        }
    }
}
