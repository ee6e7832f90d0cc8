//! The workspace: where the arm's checked points may be, in the base frame (m). A box for the points it
//! names (the flange and the TCP, say), keep-out half-spaces (the table top with a margin) for the points
//! each names, and a least distance of the flange from the base's vertical axis (the column). Points are
//! links of the kinematic chain (kinematics.rs); a fingertip is a fixed link of the URDF.
//! `clearance` is the signed distance to the nearest boundary (positive inside), which the command
//! guard (workspace_guard.rs) uses to skip configurations that cannot reach a boundary.

use super::kinematics::Chain;
use nalgebra::{Isometry3, Point3, Vector3};
use serde::{Deserialize, Serialize};

/// The `workspace` block of the node config: plain numbers and link names, as ROS parameters hold
/// them (config/node/*.yaml documents each field). Points are links of the kinematic chain.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorkspaceConfig {
    /// Check the workspace at the command path's last step (control/workspace_guard.rs).
    pub enabled: bool,
    /// The URDF whose chain gives the link poses: a file, or a bundled chain, `panda` (the Panda's and
    /// FR3's, config/robots/panda_kinematics.urdf; also when empty) or `kitchen_panda` (the Franka
    /// Kitchen simulation's).
    pub urdf: String,
    /// The link the chain ends at.
    pub tip_link: String,
    /// The box's lower corner (x, y, z), base frame, m.
    pub box_min_m: Vec<f64>,
    /// The box's upper corner (x, y, z), base frame, m.
    pub box_max_m: Vec<f64>,
    /// Links kept inside the box.
    pub box_links: Vec<String>,
    /// Keep-out half-spaces, four numbers each: a normal (nx, ny, nz) pointing into the allowed side
    /// and an offset d; allowed where n . p >= d + keep_out_margin_m (base frame, m).
    pub keep_out_planes: Vec<f64>,
    /// How far the links must stay on the allowed side of every plane, m.
    pub keep_out_margin_m: f64,
    /// Links kept on the allowed side of every plane.
    pub keep_out_links: Vec<String>,
    /// `flange_link`'s least distance from the base's vertical axis (the column), m; 0: none.
    pub min_flange_radius_m: f64,
    /// The link `min_flange_radius_m` applies to.
    pub flange_link: String,
}

impl Default for WorkspaceConfig {
    /// Off; when enabled as it stands, a Panda or FR3 on a table: the flange and the TCP within the
    /// arm's reach, and they and the elbow 2 cm above the mounting plane.
    fn default() -> Self {
        Self {
            enabled: false,
            urdf: String::new(),
            tip_link: "panda_hand_tcp".into(),
            box_min_m: vec![-0.95, -0.95, -0.05],
            box_max_m: vec![0.95, 0.95, 1.3],
            box_links: vec!["panda_link8".into(), "panda_hand_tcp".into()],
            keep_out_planes: vec![0.0, 0.0, 1.0, 0.0],
            keep_out_margin_m: 0.02,
            keep_out_links: vec!["panda_link4".into(), "panda_link8".into(), "panda_hand_tcp".into()],
            min_flange_radius_m: 0.0,
            flange_link: "panda_link8".into(),
        }
    }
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
        write!(f, "{} at ({x:.3}, {y:.3}, {z:.3}) m: {:.3} m past {}", self.point, -self.clearance_m, self.boundary)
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
        let mut points: Vec<Resolved> = Vec::new();
        let mut index = |what: &str, link: &str| -> Result<usize, String> {
            if let Some(k) = points.iter().position(|p| p.name == link) {
                return Ok(k);
            }
            let frame = links
                .iter()
                .position(|l| *l == link)
                .ok_or_else(|| format!("workspace.{what} names link '{link}', which is not on the kinematic chain {links:?}"))?;
            points.push(Resolved { name: link.into(), frame, offset: Vector3::zeros() });
            Ok(points.len() - 1)
        };
        let boxed = config.box_links.iter().map(|l| index("box_links", l)).collect::<Result<Vec<_>, _>>()?;
        let corner = |name: &str, v: &[f64]| -> Result<Vector3<f64>, String> {
            match v {
                [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok(Vector3::new(*x, *y, *z)),
                _ => Err(format!("workspace.{name} must be three finite numbers (x, y, z in m), not {v:?}")),
            }
        };
        let (box_min, box_max) = (corner("box_min_m", &config.box_min_m)?, corner("box_max_m", &config.box_max_m)?);
        if (0..3).any(|i| box_min[i] >= box_max[i]) {
            return Err(format!("workspace: box_min_m {box_min:?} must be below box_max_m {box_max:?} on every axis"));
        }
        if !config.keep_out_planes.len().is_multiple_of(4) || !config.keep_out_margin_m.is_finite() {
            return Err(format!(
                "workspace.keep_out_planes holds {} numbers: it takes four per plane (nx, ny, nz, d), and keep_out_margin_m a finite number",
                config.keep_out_planes.len()
            ));
        }
        let plane_points = config.keep_out_links.iter().map(|l| index("keep_out_links", l)).collect::<Result<Vec<_>, _>>()?;
        let mut planes = Vec::new();
        for (k, p) in config.keep_out_planes.chunks(4).enumerate() {
            let n = Vector3::new(p[0], p[1], p[2]);
            if n.norm() <= 1e-9 || !n.norm().is_finite() || !p[3].is_finite() {
                return Err(format!("workspace.keep_out_planes plane {k} ({p:?}): needs a non-zero normal and a finite offset"));
            }
            let name = format!(
                "keep-out plane {k} ({:.3} x + {:.3} y + {:.3} z >= {:.3} m)",
                p[0] / n.norm(),
                p[1] / n.norm(),
                p[2] / n.norm(),
                p[3] / n.norm() + config.keep_out_margin_m
            );
            planes.push((name, n.normalize(), p[3] / n.norm() + config.keep_out_margin_m, plane_points.clone()));
        }
        let radius = if config.min_flange_radius_m > 0.0 {
            Some((index("flange_link", &config.flange_link)?, config.min_flange_radius_m))
        } else {
            None
        };
        Ok(Self { points, boxed, box_min, box_max, planes, radius })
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
                consider(p, &at, name.clone(), n.dot(&at.coords) - offset);
            }
        }
        if let Some((p, r)) = self.radius {
            let at = self.position(frames, p);
            consider(p, &at, format!("the base column ({r} m radius)"), (at.x * at.x + at.y * at.y).sqrt() - r);
        }
        worst
    }
}
