//! Proposed segment boundaries, from what the arm did: the gripper closing or opening (the width
//! crossing between its low and high levels, with hysteresis), and the arm slowing to a near stop
//! between motions (minima of the joint speed), and, with a completion detector, where a task became
//! done (completion.rs). The annotator accepts, moves or dismisses them; they never become segments
//! by themselves.

use super::recording::Signals;
use serde::Serialize;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Proposal {
    pub t_s: f64,
    pub kind: &'static str,
    /// The task a "looks done" proposal saw completed (a segment ending there is labelled with it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub instruction: Option<String>,
}

/// A slow-down counts when the joint speed's local minimum is under this fraction of its 90th percentile.
const SLOW_FRACTION: f64 = 0.5;
/// Of slow-downs closer than this, the slowest is kept, s.
const SLOW_SEPARATION_S: f64 = 0.6;
/// Proposals closer than this are one, s.
const MERGE_S: f64 = 0.3;

fn percentile(v: &[f64], q: f64) -> f64 {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if s.is_empty() {
        return 0.0;
    }
    s.sort_by(f64::total_cmp);
    s[((s.len() - 1) as f64 * q).round() as usize]
}

/// The gripper closing and opening.
fn gripper_events(s: &Signals) -> Vec<Proposal> {
    let w = &s.gripper_width;
    let (lo, hi) = (percentile(w, 0.05), percentile(w, 0.95));
    if hi - lo < 1e-3 {
        return Vec::new();
    }
    let (close_below, open_above) = (lo + 0.3 * (hi - lo), lo + 0.7 * (hi - lo));
    let mut open = w.first().is_some_and(|&x| x > (lo + hi) / 2.0);
    let mut out = Vec::new();
    for (k, &x) in w.iter().enumerate() {
        if open && x < close_below {
            open = false;
            out.push(Proposal { t_s: s.times_s[k], kind: "gripper closes", instruction: None });
        } else if !open && x > open_above {
            open = true;
            out.push(Proposal { t_s: s.times_s[k], kind: "gripper opens", instruction: None });
        }
    }
    out
}

/// Arm joint speed (rad/s, fingers left out), smoothed over about 0.2 s.
fn arm_speed(s: &Signals) -> Vec<f64> {
    let n = s.times_s.len();
    let arm: Vec<usize> = (0..s.joint_names.len()).filter(|&j| !s.joint_names[j].contains("finger")).collect();
    let raw: Vec<f64> = (0..n)
        .map(|k| {
            if k == 0 {
                return 0.0;
            }
            let dt = (s.times_s[k] - s.times_s[k - 1]).max(1e-6);
            arm.iter().map(|&j| (s.positions[j][k] - s.positions[j][k - 1]).powi(2)).sum::<f64>().sqrt() / dt
        })
        .collect();
    let rate = if n > 1 { (n - 1) as f64 / (s.times_s[n - 1] - s.times_s[0]).max(1e-6) } else { 1.0 };
    let half = ((0.1 * rate).round() as usize).max(1);
    (0..n)
        .map(|k| {
            let (a, b) = (k.saturating_sub(half), (k + half + 1).min(n));
            raw[a..b].iter().sum::<f64>() / (b - a) as f64
        })
        .collect()
}

/// Where the arm slows to a near stop between motions (a pause, a via point, the end of a push):
/// local minima of the joint speed under SLOW_FRACTION of its typical moving speed, the slowest of any
/// within SLOW_SEPARATION_S of each other.
fn slow_downs(s: &Signals) -> Vec<Proposal> {
    let v = arm_speed(s);
    let slow = SLOW_FRACTION * percentile(&v, 0.9);
    let mut minima: Vec<usize> = (1..v.len().saturating_sub(1)).filter(|&k| v[k] < v[k - 1] && v[k] <= v[k + 1] && v[k] < slow).collect();
    minima.sort_by(|&a, &b| v[a].total_cmp(&v[b]));
    let mut kept: Vec<usize> = Vec::new();
    for k in minima {
        if kept.iter().all(|&j| (s.times_s[k] - s.times_s[j]).abs() >= SLOW_SEPARATION_S) {
            kept.push(k);
        }
    }
    kept.into_iter().map(|k| Proposal { t_s: s.times_s[k], kind: "arm slows", instruction: None }).collect()
}

/// Every proposal of a recording, in time order, near-duplicates merged: with `completions` (a
/// completion detector's "looks done"), a completion replaces a signal proposal near it, since it
/// also names the task.
pub fn propose(s: &Signals, completions: Vec<Proposal>) -> Vec<Proposal> {
    let mut all = if s.times_s.len() < 3 { Vec::new() } else { gripper_events(s) };
    if s.times_s.len() >= 3 {
        all.extend(slow_downs(s));
    }
    all.extend(completions);
    all.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    let mut out: Vec<Proposal> = Vec::new();
    for p in all {
        match out.last_mut() {
            Some(q) if p.t_s - q.t_s < MERGE_S => {
                if p.instruction.is_some() && q.instruction.is_none() {
                    *q = p;
                }
            }
            _ => out.push(p),
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An arm that moves, pauses 1 s, moves and closes its gripper.
    fn signals() -> Signals {
        let times: Vec<f64> = (0..300).map(|k| k as f64 * 0.02).collect();
        let q: Vec<f64> = times
            .iter()
            .map(|&t| {
                if t < 2.0 {
                    t
                } else if t < 3.0 {
                    2.0
                } else {
                    2.0 + (t - 3.0)
                }
            })
            .collect();
        let width: Vec<f64> = times.iter().map(|&t| if t < 4.5 { 0.08 } else { 0.01 }).collect();
        Signals { times_s: times, joint_names: vec!["j1".into(), "finger".into()], positions: vec![q, width.clone()], gripper_width: width }
    }

    #[test]
    fn a_pause_and_a_grasp_are_proposed_where_they_happen() {
        let p = propose(&signals(), Vec::new());
        let near = |t: f64, kind: &str| p.iter().any(|x| (x.t_s - t).abs() < 0.15 && x.kind == kind);
        assert!(p.iter().any(|x| (2.0..=3.0).contains(&x.t_s) && x.kind == "arm slows"), "{p:?}");
        assert!(near(4.5, "gripper closes"), "{p:?}");
        assert_eq!(p.len(), 2, "one slow-down for the pause, one grasp: {p:?}");
    }

    #[test]
    fn a_completion_replaces_the_signal_proposal_beside_it_and_keeps_its_task() {
        let done = Proposal { t_s: 4.6, kind: "looks done", instruction: Some("close the gripper".into()) };
        let p = propose(&signals(), vec![done.clone()]);
        assert_eq!(p.len(), 2, "{p:?}");
        assert_eq!(p[1], done, "the grasp at 4.5 s gives way to the completion at 4.6 s: {p:?}");
    }

    #[test]
    fn a_still_recording_proposes_nothing() {
        let mut s = signals();
        s.positions[0] = vec![0.5; 300];
        s.gripper_width = vec![0.04; 300];
        assert!(propose(&s, Vec::new()).is_empty());
    }
}
