//! The chunk-execution scheduler: stamping and skipping, blending, pre-emption, holds, start-up, and
//! (property tests) that no command it ever emits breaks a limit, whatever chunks and timing it gets.

use playfusion::control::limits::ArmLimits;
use playfusion::control::scheduler::{Blend, ChunkScheduler, Command, SchedulerConfig};
use playfusion::control::trajectory::{ChunkError, TimedChunk};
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
    let mut s = ChunkScheduler::new(ArmLimits::fr3(), SchedulerConfig::default(), 100.0, &HOME, 0.04, 0.0).unwrap();
    let mut out = Vec::new();
    run(&mut s, 0.0, 100.0, 50, &mut out);
    for c in &out {
        assert_eq!(c.joints, HOME.to_vec(), "no motion without a plan");
    }
}

#[test]
fn tracks_a_chunk_and_skips_actions_already_in_the_past() {
    let rate = 100.0;
    let mut s = ChunkScheduler::new(ArmLimits::fr3(), SchedulerConfig { blend: Blend::None, ..Default::default() }, rate, &HOME, 0.04, 0.0)
        .unwrap();
    // A slow ramp on joint 0: 0.05 rad per 0.1 s action, observed at t = 1.0, arriving 0.3 s late.
    let c = chunk(1.0, 0.1, 16, |k, col| {
        if col == 0 {
            0.05 * k as f64
        } else if col < 7 {
            HOME[col]
        } else {
            0.04
        }
    });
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
    let mut s = ChunkScheduler::new(
        limits.clone(),
        SchedulerConfig { blend: Blend::Linear { window_s: 0.2 }, ..Default::default() },
        rate,
        &HOME,
        0.04,
        0.0,
    )
    .unwrap();
    let up = chunk(0.0, 0.1, 16, |k, col| {
        if col == 1 {
            HOME[1] + 0.02 * k as f64
        } else if col < 7 {
            HOME[col]
        } else {
            0.04
        }
    });
    s.accept(up, 0.0).unwrap();
    let mut out = Vec::new();
    run(&mut s, 0.0, rate, 300, &mut out);
    // New instruction at 0.6 s: a plan going the other way.
    let down = chunk(0.6, 0.1, 16, |k, col| {
        if col == 1 {
            HOME[1] + 0.12 - 0.02 * k as f64
        } else if col < 7 {
            HOME[col]
        } else {
            0.0
        }
    });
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
    let mut s = ChunkScheduler::new(limits.clone(), SchedulerConfig::default(), rate, &HOME, 0.04, 0.0).unwrap();
    // A fast plan: joint 0 sweeps 2 rad in 1 s (faster than the arm may go: the filter caps it).
    s.accept(
        chunk(0.0, 0.1, 16, |k, col| {
            if col == 0 {
                0.2 * k as f64
            } else if col < 7 {
                HOME[col]
            } else {
                0.04
            }
        }),
        0.0,
    )
    .unwrap();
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
    let mut s = ChunkScheduler::new(ArmLimits::fr3(), SchedulerConfig::default(), 100.0, &HOME, 0.04, 0.0).unwrap();
    assert!(s.replan_due(0.0, 8, 0.05), "no plan yet: plan now");
    s.accept(chunk(1.0, 0.1, 16, |_, col| if col < 7 { HOME[col] } else { 0.04 }), 1.0).unwrap();
    assert!(!s.replan_due(1.2, 8, 0.1), "T_a = 8 actions run to 1.8 s");
    assert!(s.replan_due(1.71, 8, 0.1), "with 0.1 s of expected latency, start at 1.7 s");
}

#[test]
fn malformed_chunks_are_rejected_and_change_nothing() {
    let mut s = ChunkScheduler::new(ArmLimits::fr3(), SchedulerConfig::default(), 100.0, &HOME, 0.04, 0.0).unwrap();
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
    prop_oneof![
        Just(Blend::None),
        (0.0f64..0.5).prop_map(|window_s| Blend::Linear { window_s }),
        (0.0f64..1.0).prop_map(|decay| Blend::Ensemble { decay })
    ]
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
        let mut s = ChunkScheduler::new(limits.clone(), config, rate, &measured, 0.04, 0.0).unwrap();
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
                        match s.accept(TimedChunk { t_obs_s: t_obs, dt_s: *dt, actions: actions.clone() }, now) {
                            Ok(()) | Err(ChunkError::Expired { .. }) => {}
                            Err(e) => prop_assert!(false, "{}", e),
                        }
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

#[test]
fn a_hold_from_full_speed_comes_to_rest_within_the_limits() {
    let limits = ArmLimits::fr3();
    let rate = 100.0;
    let mut s = ChunkScheduler::new(limits.clone(), SchedulerConfig::default(), rate, &HOME, 0.04, 0.0).unwrap();
    s.accept(
        chunk(0.0, 0.1, 16, |k, col| if col < 7 { HOME[col] + 0.4 * k as f64 * if col % 2 == 0 { 1.0 } else { -1.0 } * 0.1 } else { 0.04 }),
        0.0,
    )
    .unwrap();
    let mut out: Vec<_> = (0..60).map(|k| s.tick(k as f64 / rate)).collect();
    assert!(!s.at_rest(), "moving before the hold");
    s.hold();
    let mut ticks = 0;
    while !s.at_rest() {
        out.push(s.tick((60 + ticks) as f64 / rate));
        ticks += 1;
        assert!(ticks < 200, "at rest within 2 s");
    }
    limits.audit(&joints(&out), 1.0 / rate).unwrap();
    assert!(ticks > 3, "braking from speed takes more than a few ticks ({ticks})");
}

#[test]
fn a_start_outside_the_limits_is_refused_and_an_expired_chunk_dropped() {
    let mut outside = HOME;
    outside[3] = -0.1; // joint 4's upper limit is -0.1518
    let e = ChunkScheduler::new(ArmLimits::fr3(), SchedulerConfig::default(), 100.0, &outside, 0.04, 0.005).err().expect("refused");
    assert_eq!(e.joint, 3);
    assert!(e.to_string().contains("outside its limits"));
    outside[3] = -0.1518 + 0.004; // within the tolerance: starts at the limit
    let s = ChunkScheduler::new(ArmLimits::fr3(), SchedulerConfig::default(), 100.0, &outside, 0.04, 0.005).unwrap();
    assert_eq!(s.commanded()[3], -0.1518);
    let mut s = ChunkScheduler::new(ArmLimits::fr3(), SchedulerConfig::default(), 100.0, &HOME, 0.04, 0.0).unwrap();
    let old = chunk(0.0, 0.1, 16, |_, col| if col < 7 { HOME[col] } else { 0.04 });
    assert!(matches!(s.accept(old.clone(), 1.6), Err(ChunkError::Expired { .. })), "ended at 1.5 s, arrived at 1.6 s");
    s.accept(old, 1.4).unwrap();
}

#[derive(Debug, Clone)]
enum Stress {
    Chunk {
        obs_lag_ticks: usize,
        dt: f64,
        actions: Vec<Vec<f64>>,
    },
    Hold,
    /// The process was descheduled: `ticks` control periods pass without a tick.
    Stall {
        ticks: usize,
    },
    /// The node's clock jumps (a sim reset back, a clock step ahead) by this many seconds.
    ClockJump {
        by_s: f64,
    },
}

fn stress() -> impl Strategy<Value = Stress> {
    prop_oneof![
        6 => (0usize..80, prop_oneof![Just(0.02), Just(0.05), Just(0.1), Just(0.2)], prop::collection::vec(prop::collection::vec(-6.0f64..6.0, 8), 1..=16))
            .prop_map(|(obs_lag_ticks, dt, actions)| Stress::Chunk { obs_lag_ticks, dt, actions }),
        2 => Just(Stress::Hold),
        1 => (1usize..3000).prop_map(|ticks| Stress::Stall { ticks }),
        1 => (-30.0f64..30.0).prop_map(|by_s| Stress::ClockJump { by_s }),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    /// The proof of the command path: 96 cases x 16 000 ticks through the scheduler and its limit
    /// filter (about 70 cases start inside the limits: over 10^6 commands), from random start poses
    /// (about 30 % outside the limits: refused unless within the tolerance), with adversarial chunks every few ticks (pre-empting the running one), holds,
    /// stalls of up to 3000 periods, clock jumps of +-30 s and control rates from 100 Hz to 1 kHz:
    /// 0 commands break a position, velocity, acceleration or jerk limit.
    #[test]
    fn a_million_commands_never_break_a_limit(
        panda in any::<bool>(),
        rate in prop_oneof![Just(100.0), Just(250.0), Just(500.0), Just(1000.0)],
        start in prop::collection::vec(-1.05f64..1.05, 7),
        events in prop::collection::vec((1usize..400, stress()), 40..120),
        blend in blend(),
        bandwidth in 0.5f64..20.0,
    ) {
        let limits = if panda { ArmLimits::panda() } else { ArmLimits::fr3() };
        let tolerance = 0.005;
        // -1..1 spans the joint range; beyond it the start pose lies outside the limits.
        let measured: Vec<f64> = start.iter().zip(&limits.joints).map(|(u, l)| l.position_min + (u + 1.0) / 2.0 * (l.position_max - l.position_min)).collect();
        let outside = measured.iter().zip(&limits.joints).any(|(q, l)| *q < l.position_min - tolerance || *q > l.position_max + tolerance);
        let config = SchedulerConfig { blend, tracking_bandwidth_hz: bandwidth, max_chunks: 8 };
        let started = ChunkScheduler::new(limits.clone(), config, rate, &measured, 0.04, tolerance);
        prop_assert_eq!(started.is_err(), outside, "refused exactly when outside the limits");
        let Ok(mut s) = started else { return Ok(()) };
        let ticks = 16_000;
        let (mut out, mut now, mut events) = (Vec::with_capacity(ticks), 0.0f64, events.into_iter().cycle());
        let (mut next_at, mut pending) = (0usize, events.next());
        for k in 0..ticks {
            while let Some((gap, e)) = pending.clone().filter(|_| k >= next_at) {
                match e {
                    Stress::Chunk { obs_lag_ticks, dt, actions } => {
                        let chunk = TimedChunk { t_obs_s: now - obs_lag_ticks as f64 / rate, dt_s: dt, actions };
                        match s.accept(chunk, now) {
                            Ok(()) | Err(ChunkError::Expired { .. }) => {}
                            Err(e) => prop_assert!(false, "{}", e),
                        }
                    }
                    Stress::Hold => s.hold(),
                    Stress::Stall { ticks } => now += ticks as f64 / rate,
                    Stress::ClockJump { by_s } => now += by_s,
                }
                next_at = k + gap;
                pending = events.next();
            }
            out.push(s.tick(now));
            now += 1.0 / rate;
        }
        prop_assert!((out[0].joints.iter().zip(&measured).map(|(q, m)| (q - m).abs()).fold(0.0, f64::max)) <= tolerance + 2.62 / rate + 1e-9, "starts at the measured pose");
        if let Err(e) = limits.audit(&joints(&out), 1.0 / rate) {
            prop_assert!(false, "{}", e);
        }
        for c in &out {
            prop_assert!(c.gripper_m >= limits.gripper_min_m && c.gripper_m <= limits.gripper_max_m);
        }
    }
}

#[test]
fn the_preview_is_the_stream_the_scheduler_will_command() {
    let limits = ArmLimits::fr3();
    let rate = 100.0;
    let mut s = ChunkScheduler::new(limits.clone(), SchedulerConfig::default(), rate, &HOME, 0.04, 0.0).unwrap();
    s.accept(chunk(0.0, 0.1, 16, |k, col| if col < 7 { HOME[col] + 0.3 * (k as f64 * 0.4).sin() } else { 0.04 }), 0.0).unwrap();
    run(&mut s, 0.0, rate, 20, &mut Vec::new());
    let preview = s.preview(0.2, 1.3, 0.01);
    assert_eq!(preview[0].q, s.commanded(), "starts at the commanded state");
    let mut ahead = Vec::new();
    run(&mut s, 0.2, rate, 130, &mut ahead);
    for (p, c) in preview[1..].iter().zip(&ahead) {
        let gap = p.q.iter().zip(&c.joints).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(gap < 1e-9, "at {} s the preview is {gap} rad off", p.t_s);
    }
    limits.audit(&preview.iter().map(|p| p.q.clone()).collect::<Vec<_>>(), 1.0 / rate).unwrap();
    // A hold's preview brakes to rest and ends there, at zero velocity.
    s.hold();
    let brake = s.preview(1.5, 5.0, 0.1);
    let last = brake.last().unwrap();
    assert!(last.v.iter().all(|v| v.abs() < 1e-6) && last.t_s < 5.0, "ends at rest: {last:?}");
}
