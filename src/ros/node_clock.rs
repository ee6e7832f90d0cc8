//! The node's clock (wall time, or the latest `/clock` with `use_sim_time`) and the control loop's
//! pacing on it. On wall time the loop ticks on absolute deadlines (sleep, then spin the last 200 us).
//! On sim time it ticks when `/clock` reaches each deadline, as a ROS 2 timer on sim time does, so the
//! scheduler's fixed step is one control period of *sim* time whatever the simulator's speed: a sim
//! that runs at 3x real time, or waits for each command (lockstep), sees the same command stream.

use super::loop_stats::LoopStats;
use ros2_client::builtin_interfaces::Time;
use std::sync::atomic::{AtomicBool, AtomicI64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Wall time, or the latest /clock (ns; 0 until the first one arrives).
#[derive(Clone)]
pub struct NodeClock {
    pub sim_ns: Option<Arc<AtomicI64>>,
}

impl NodeClock {
    pub fn now_s(&self) -> f64 {
        match &self.sim_ns {
            Some(ns) => ns.load(Ordering::Relaxed) as f64 * 1e-9,
            None => Time::now().to_nanos() as f64 * 1e-9,
        }
    }

    /// Whether a /clock has arrived (always true on wall time).
    pub fn started(&self) -> bool {
        self.sim_ns.as_ref().is_none_or(|ns| ns.load(Ordering::Relaxed) != 0)
    }
}

/// A message stamp in seconds; a zero stamp means "now" on the node's clock.
pub fn stamp_s(t: &Time, clock: &NodeClock) -> f64 {
    let ns = t.to_nanos();
    if ns == 0 {
        clock.now_s()
    } else {
        ns as f64 * 1e-9
    }
}

/// What one wait of the control loop ended with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tick {
    /// A control period passed on the node's clock: plan, command, report.
    Control,
    /// Sim time has not advanced for a control period of wall time (no /clock yet, or the sim is
    /// paused): report status, but command nothing, since no time passed for the arm.
    ReportOnly,
}

/// Paces the control loop at `period` on the node's clock.
pub struct Pacer {
    period: Duration,
    wall_deadline: Instant,
    sim_deadline_s: Option<f64>,
}

/// How often the loop looks at /clock while waiting on sim time.
const SIM_POLL: Duration = Duration::from_micros(250);

impl Pacer {
    pub fn new(period: Duration) -> Self {
        Self { period, wall_deadline: Instant::now(), sim_deadline_s: None }
    }

    /// Waits for the next tick. A period or more behind (suspended, descheduled, or the clock jumped
    /// ahead) it re-anchors instead of bursting through the missed ticks.
    pub fn wait(&mut self, clock: &NodeClock, stop: &AtomicBool, stats: &mut LoopStats) -> Tick {
        if clock.sim_ns.is_none() {
            self.wait_wall(stats);
            return Tick::Control;
        }
        let period_s = self.period.as_secs_f64();
        let give_up = Instant::now() + self.period;
        loop {
            let now = clock.now_s();
            if clock.started() {
                let deadline = *self.sim_deadline_s.get_or_insert(now);
                if now + 1e-6 >= deadline {
                    // A period or more behind (the clock stepped ahead, or this loop woke late): one tick
                    // now and the next a period later. Catching up tick by tick would send a burst of
                    // commands that the robot receives within one of its own ticks, which is a jump.
                    let behind = now - deadline >= period_s - 1e-6;
                    self.sim_deadline_s = Some(if behind { now + period_s } else { deadline + period_s });
                    return Tick::Control;
                }
                if deadline - now > 4.0 * period_s {
                    self.sim_deadline_s = Some(now); // the clock went back (a restarted sim): follow it
                    continue;
                }
            }
            if Instant::now() >= give_up || stop.load(Ordering::Relaxed) {
                return Tick::ReportOnly;
            }
            std::thread::sleep(SIM_POLL);
        }
    }

    fn wait_wall(&mut self, stats: &mut LoopStats) {
        self.wall_deadline += self.period;
        let now = Instant::now();
        if self.wall_deadline > now {
            let wait = self.wall_deadline - now;
            if wait > Duration::from_micros(300) {
                let target = wait - Duration::from_micros(200);
                let t_sleep = Instant::now();
                std::thread::sleep(target);
                let overshoot = t_sleep.elapsed().saturating_sub(target).as_secs_f64() * 1e3;
                stats.sleep_overshoot_ms_max = stats.sleep_overshoot_ms_max.max(overshoot);
            }
            while Instant::now() < self.wall_deadline {
                std::hint::spin_loop();
            }
        } else if now - self.wall_deadline >= self.period {
            self.wall_deadline = now; // a period or more behind (descheduled, suspended): re-anchor, never burst
        }
        let woke = Instant::now();
        if woke > self.wall_deadline {
            stats.late_ms_max = stats.late_ms_max.max((woke - self.wall_deadline).as_secs_f64() * 1e3);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_time_ticks_once_per_period_of_the_clock_and_reports_when_it_stalls() {
        let ns = Arc::new(AtomicI64::new(0));
        let clock = NodeClock { sim_ns: Some(ns.clone()) };
        let stop = AtomicBool::new(false);
        let mut stats = LoopStats::default();
        let mut pacer = Pacer::new(Duration::from_millis(20));
        assert_eq!(pacer.wait(&clock, &stop, &mut stats), Tick::ReportOnly, "no /clock yet");
        ns.store(1_000_000_000, Ordering::Relaxed);
        assert_eq!(pacer.wait(&clock, &stop, &mut stats), Tick::Control, "the first clock ticks");
        assert_eq!(pacer.wait(&clock, &stop, &mut stats), Tick::ReportOnly, "no sim time passed");
        ns.store(1_010_000_000, Ordering::Relaxed);
        assert_eq!(pacer.wait(&clock, &stop, &mut stats), Tick::ReportOnly, "half a period is no tick");
        ns.store(1_020_000_000, Ordering::Relaxed);
        assert_eq!(pacer.wait(&clock, &stop, &mut stats), Tick::Control);
        ns.store(1_040_000_000, Ordering::Relaxed);
        assert_eq!(pacer.wait(&clock, &stop, &mut stats), Tick::Control);
        ns.store(1_080_000_000, Ordering::Relaxed); // two periods at once: one tick, no catch-up burst
        assert_eq!(pacer.wait(&clock, &stop, &mut stats), Tick::Control);
        assert_eq!(pacer.wait(&clock, &stop, &mut stats), Tick::ReportOnly, "one tick per period, not a burst");
        ns.store(1_090_000_000, Ordering::Relaxed);
        assert_eq!(pacer.wait(&clock, &stop, &mut stats), Tick::ReportOnly, "re-anchored at 1.08: next at 1.10");
        ns.store(1_100_000_000, Ordering::Relaxed);
        assert_eq!(pacer.wait(&clock, &stop, &mut stats), Tick::Control);
        ns.store(5_000_000_000, Ordering::Relaxed);
        assert_eq!(pacer.wait(&clock, &stop, &mut stats), Tick::Control, "a jump re-anchors");
        ns.store(5_010_000_000, Ordering::Relaxed);
        assert_eq!(pacer.wait(&clock, &stop, &mut stats), Tick::ReportOnly);
        ns.store(5_020_000_000, Ordering::Relaxed);
        assert_eq!(pacer.wait(&clock, &stop, &mut stats), Tick::Control, "ticks continue from the new anchor");
    }
}
