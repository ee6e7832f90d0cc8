//! The workspace: where the arm's checked points may be, in the base frame (m). A box for the points it
//! names (the flange and the TCP, say), keep-out half-spaces (the table top with a margin) for the points
//! each names, and a least distance of the flange from the base's vertical axis (the column). Points are
//! links of the kinematic chain (kinematics.rs), each with an offset in its link's frame (a fingertip).
//! `clearance` is the signed distance to the nearest boundary (positive inside), which the command
//! guard (workspace_guard.rs) uses to skip configurations that cannot reach a boundary.

use super::kinematics::Chain;
use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};

/// A point of the arm: a link of the chain and an offset in that link's frame (m).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckedPoint {
    pub name: String,
    pub link: String,
    #[serde(default)]
    pub offset_m: [f64; 3],
}

/// Points must stay where `normal . p >= offset_m + margin_m` (normal pointing into the allowed side).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct KeepOut {
    pub name: String,
    pub normal: [f64; 3],
    pub offset_m: f64,
    #[serde(default)]
    pub margin_m: f64,
    /// Names of `points` this plane applies to.
    pub points: Vec<String>,
}

/// The `workspace` block of the node config (config/node/*.yaml documents each field).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkspaceConfig {
    pub enabled: bool,
    /// The arm's points the checks use.
    pub points: Vec<CheckedPoint>,
    /// The box's corners, base frame, m.
    pub box_min_m: [f64; 3],
    pub box_max_m: [f64; 3],
    /// Names of `points` kept inside the box.
    pub box_points: Vec<String>,
    pub keep_out: Vec<KeepOut>,
    /// The flange's least distance from the base's vertical axis, m (0: none).
    #[serde(default)]
    pub min_flange_radius_m: f64,
    /// The point `min_flange_radius_m` applies to.
    #[serde(default = "flange")]
    pub flange_point: String,
}

fn flange() -> String {
    "flange".into()
}

/// Which boundary a point crossed, and by how much (m, negative: outside).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Violation {
    pub point: String,
    pub boundary: String,
    pub clearance_m: f64,
    /// The point's position in the base frame, m.
    pub position_m: [f64; 3],
}

impl std::fmt::Display for Violation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [x, y, z] = self.position_m;
        write!(f, "{} at ({x:.3}, {y:.3}, {z:.3}) m is {:.3} m past {}", self.point, -self.clearance_m, self.boundary)
    }
}

#[derive(Debug, Clone)]
struct Resolved {
    name: String,
    frame: usize,
    offset: Vector3<f64>,
}

/// A config resolved against a chain: each point's frame index, the planes' unit normals.
#[derive(Debug, Clone)]
pub struct Workspace {
    points: Vec<Resolved>,
    boxed: Vec<usize>,
    box_min: Vector3<f64>,
    box_max: Vector3<f64>,
    planes: Vec<(String, Vector3<f64>, f64, Vec<usize>)>,
    radius: Option<(usize, f64)>,
}

impl Workspace {
    pub fn new(config: &WorkspaceConfig, chain: &Chain) -> Result<Self, String> {
        let links = chain.links();
        let mut points = Vec::new();
        for p in &config.points {
            let frame = links
                .iter()
                .position(|l| *l == p.link)
                .ok_or_else(|| format!("workspace point '{}': link '{}' is not on the kinematic chain ({links:?})", p.name, p.link))?;
            points.push(Resolved { name: p.name.clone(), frame, offset: Vector3::from(p.offset_m) });
        }
        let index = |what: &str, name: &str| {
            points.iter().position(|p| p.name == name).ok_or_else(|| {
                format!(
                    "workspace {what} names point '{name}', which `points` does not define ({:?})",
                    config.points.iter().map(|p| &p.name).collect::<Vec<_>>()
                )
            })
        };
        let boxed = config.box_points.iter().map(|n| index("box_points", n)).collect::<Result<_, _>>()?;
        if (0..3).any(|i| !(config.box_min_m[i] < config.box_max_m[i])) {
            return Err(format!(
                "workspace box: box_min_m {:?} must be below box_max_m {:?} on every axis",
                config.box_min_m, config.box_max_m
            ));
        }
        let mut planes = Vec::new();
        for k in &config.keep_out {
            let n = Vector3::from(k.normal);
            if !(n.norm() > 1e-9) || !k.offset_m.is_finite() || !k.margin_m.is_finite() {
                return Err(format!("workspace keep_out '{}': needs a non-zero normal and finite offset_m, margin_m", k.name));
            }
            let pts = k.points.iter().map(|p| index(&format!("keep_out '{}'", k.name), p)).collect::<Result<_, _>>()?;
            planes.push((k.name.clone(), n.normalize(), k.offset_m / n.norm() + k.margin_m, pts));
        }
        let radius = if config.min_flange_radius_m > 0.0 {
            Some((index("flange_point", &config.flange_point)?, config.min_flange_radius_m))
        } else {
            None
        };
        Ok(Self { points, boxed, box_min: Vector3::from(config.box_min_m), box_max: Vector3::from(config.box_max_m), planes, radius })
    }

    /// The longest offset of a checked point from its link, m (for the chain's reach bound).
    pub fn max_offset_m(&self) -> f64 {
        self.points.iter().map(|p| p.offset.norm()).fold(0.0, f64::max)
    }

    fn position(&self, frames: &[Isometry3<f64>], p: usize) -> Point3<f64> {
        frames[self.points[p].frame] * Point3::from(self.points[p].offset)
    }

    /// The smallest signed distance of any checked point to its boundaries (positive inside), with the
    /// point and boundary that give it.
    pub fn clearance(&self, frames: &[Isometry3<f64>]) -> Violation {
        let mut worst = Violation { point: String::new(), boundary: String::new(), clearance_m: f64::INFINITY, position_m: [0.0; 3] };
        let mut consider = |p: usize, at: &Point3<f64>, boundary: String, d: f64| {
            if d < worst.clearance_m || d.is_nan() {
                worst = Violation {
                    point: self.points[p].name.clone(),
                    boundary,
                    clearance_m: if d.is_nan() { f64::NEG_INFINITY } else { d },
                    position_m: [at.x, at.y, at.z],
                };
            }
        };
        const AXES: [&str; 3] = ["x", "y", "z"];
        for &p in &self.boxed {
            let at = self.position(frames, p);
            for i in 0..3 {
                consider(p, &at, format!("the box's {} min ({} m)", AXES[i], self.box_min[i]), at[i] - self.box_min[i]);
                consider(p, &at, format!("the box's {} max ({} m)", AXES[i], self.box_max[i]), self.box_max[i] - at[i]);
            }
        }
        for (name, n, offset, pts) in &self.planes {
            for &p in pts {
                let at = self.position(frames, p);
                consider(p, &at, format!("the plane '{name}'"), n.dot(&at.coords) - offset);
            }
        }
        if let Some((p, r)) = self.radius {
            let at = self.position(frames, p);
            consider(p, &at, format!("the base column ({r} m radius)"), (at.x * at.x + at.y * at.y).sqrt() - r);
        }
        worst
    }
}
