//! The workspace at the command path's last step, after the joint-limit filter (limits.rs). A step is
//! sent only if braking every joint from it (each axis's own braking law, within its limits) keeps every
//! checked point inside the workspace at every commanded configuration on the way to rest. Otherwise the
//! arm brakes from where it is: that braking path is the tail of one already checked, so by induction no
//! commanded configuration ever leaves the workspace, and the stop is a deceleration within the joint
//! limits, not a jump. Motion that keeps its braking path inside (away from a boundary, or back in) is
//! allowed at once.
//!
//! The path is not checked at every configuration: a point moves at most `reach_i` metres per radian of
//! joint i (kinematics.rs `reach_after`), so after a check with clearance d, configurations whose summed
//! `reach_i |dq_i|` since that check stays under d cannot be outside, and the next check is due only
//! then. Far from every boundary one forward-kinematics evaluation covers the whole braking path.

use super::kinematics::Chain;
use super::limits::{ArmLimits, AxisState};
use super::workspace::{Violation, Workspace};

const MAX_BRAKE_STEPS: usize = 100_000;

#[derive(Debug, Clone)]
pub struct WorkspaceGuard {
    chain: Chain,
    workspace: Workspace,
    reach: Vec<f64>,
    /// Forward-kinematics evaluations so far (the benchmark reports them per command).
    pub evaluations: u64,
}

impl WorkspaceGuard {
    pub fn new(chain: Chain, workspace: Workspace) -> Self {
        let reach = chain.reach_after(workspace.max_offset_m());
        Self { chain, workspace, reach, evaluations: 0 }
    }

    pub fn dof(&self) -> usize {
        self.chain.dof()
    }

    /// The nearest boundary at joint positions `q` (negative clearance: outside).
    pub fn clearance(&mut self, q: &[f64]) -> Violation {
        self.evaluations += 1;
        self.workspace.clearance(&self.chain.frames(q))
    }

    /// Ok if every configuration of the braking path from `axes` keeps every point inside; else the
    /// first violation found.
    pub fn braking_path_inside(&mut self, axes: &[AxisState], limits: &ArmLimits, dt: f64) -> Result<(), Violation> {
        let mut s = axes.to_vec();
        let q = |s: &[AxisState]| s.iter().map(|a| a.q).collect::<Vec<f64>>();
        let first = self.clearance(&q(&s));
        if first.clearance_m < 0.0 {
            return Err(first);
        }
        let (mut budget, mut moved) = (first.clearance_m, 0.0);
        for _ in 0..MAX_BRAKE_STEPS {
            if s.iter().zip(&limits.joints).all(|(a, l)| l.at_rest(*a, dt)) {
                return Ok(());
            }
            for (i, (a, l)) in s.iter_mut().zip(&limits.joints).enumerate() {
                let next = l.braking_step(*a, dt);
                moved += self.reach[i] * (next.q - a.q).abs();
                *a = next;
            }
            if moved >= budget {
                let c = self.clearance(&q(&s));
                if c.clearance_m < 0.0 {
                    return Err(c);
                }
                (budget, moved) = (c.clearance_m, 0.0);
            }
        }
        Err(self.clearance(&q(&s)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::scheduler::{ChunkScheduler, SchedulerConfig};
    use crate::control::trajectory::TimedChunk;
    use crate::control::workspace::WorkspaceConfig;

    /// A table plane at z = `table_m` for the TCP and the flange; a box that the ready pose is well inside.
    pub fn table(table_m: f64) -> WorkspaceConfig {
        WorkspaceConfig {
            enabled: true,
            keep_out_planes: vec![0.0, 0.0, 1.0, table_m],
            keep_out_margin_m: 0.0,
            keep_out_links: vec!["panda_hand_tcp".into(), "panda_link8".into()],
            ..WorkspaceConfig::default()
        }
    }

    pub const READY: [f64; 7] = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785];

    fn scheduler(table_m: f64) -> ChunkScheduler {
        let chain = Chain::panda();
        let guard = WorkspaceGuard::new(chain.clone(), Workspace::new(&table(table_m), &chain).unwrap());
        ChunkScheduler::new(ArmLimits::panda(), SchedulerConfig::default(), 1000.0, &READY, 0.04, 0.0)
            .unwrap()
            .with_workspace(guard)
            .unwrap()
    }

    /// A chunk from `from` to `to` over `seconds`.
    fn chunk(t0: f64, from: &[f64], to: &[f64], seconds: f64) -> TimedChunk {
        let n = (seconds / 0.1) as usize + 1;
        let actions = (0..n)
            .map(|k| {
                let w = k as f64 / (n - 1) as f64;
                let mut row: Vec<f64> = from.iter().zip(to).map(|(a, b)| a + w * (b - a)).collect();
                row.push(0.04);
                row
            })
            .collect();
        TimedChunk { t_obs_s: t0, dt_s: 0.1, actions }
    }

    #[test]
    fn a_plan_into_the_table_stops_above_it_and_a_plan_away_moves_again() {
        // The ready pose's TCP is at z ~ 0.49 m; the table is at 0.40 m; the plan tips the shoulder
        // forward, which would take the TCP to z ~ 0.32 m.
        let mut s = scheduler(0.40);
        let mut down = READY;
        down[1] += 0.5;
        s.accept(chunk(0.0, &READY, &down, 1.5), 0.0).unwrap();
        let chain = Chain::panda();
        let ws = Workspace::new(&table(0.40), &chain).unwrap();
        let mut lowest: f64 = f64::INFINITY;
        let mut commands = Vec::new();
        for k in 0..3000 {
            let c = s.tick(k as f64 * 0.001);
            let v = ws.clearance(&chain.frames(&c.joints));
            assert!(v.clearance_m >= 0.0, "tick {k}: {v}");
            lowest = lowest.min(v.clearance_m);
            commands.push(c.joints);
        }
        ArmLimits::panda().audit(&commands, 0.001).unwrap();
        let (_, why) = s.workspace_stop().expect("the workspace stopped the plan");
        assert!(why.boundary.contains("keep-out plane 0"), "{why:?}");
        assert!(lowest < 0.05, "it stopped near the table, not far above it: {lowest} m");
        assert!(s.at_rest(), "at rest by the table");
        // Back up: allowed (steps still blended with the old plan's push down are refused until the
        // blend has passed).
        let here = s.commanded();
        s.accept(chunk(3.0, &here, &READY, 1.5), 3.0).unwrap();
        for k in 0..2000 {
            let c = s.tick(3.0 + k as f64 * 0.001);
            assert!(ws.clearance(&chain.frames(&c.joints)).clearance_m >= 0.0);
        }
        let stop = s.workspace_stop().unwrap().0;
        assert!(stop < 3.0 + 0.3, "no refusal once the old plan's blend is over: the last at {stop} s");
        assert!(s.commanded().iter().zip(READY).all(|(a, b)| (a - b).abs() < 0.02), "{:?}", s.commanded());
    }

    #[test]
    fn a_start_outside_the_workspace_is_refused_with_the_point_and_the_plane() {
        let chain = Chain::panda();
        let guard = WorkspaceGuard::new(chain.clone(), Workspace::new(&table(0.6), &chain).unwrap());
        let e = ChunkScheduler::new(ArmLimits::panda(), SchedulerConfig::default(), 1000.0, &READY, 0.04, 0.0)
            .unwrap()
            .with_workspace(guard)
            .err()
            .unwrap();
        let text = e.to_string();
        assert!(text.contains("panda_hand_tcp") && text.contains("keep-out plane 0"), "{text}");
    }
}
