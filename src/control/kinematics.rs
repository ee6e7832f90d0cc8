//! Forward kinematics from the robot's description: the URDF's serial chain from its root link to a
//! tip link (each joint's `<origin xyz rpy>` and `<axis>`), and every link's pose in the base frame from
//! the arm's joint positions (nalgebra isometries). The chain's movable joints, base to tip, are the
//! arm's joints in order. URDF conventions: rpy is roll about x, then pitch about y, then yaw about z,
//! all fixed axes (R = Rz Ry Rx); a revolute joint turns its child about `axis` in the joint frame, a
//! prismatic one slides it along `axis`.

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};
use std::collections::BTreeMap;

/// The chain of the Franka Panda and FR3 (config/robots/panda_kinematics.urdf).
pub const PANDA_KINEMATICS_URDF: &str = include_str!("../../config/robots/panda_kinematics.urdf");
/// The Franka Kitchen simulation's Panda (config/robots/kitchen_panda_kinematics.urdf).
pub const KITCHEN_PANDA_KINEMATICS_URDF: &str = include_str!("../../config/robots/kitchen_panda_kinematics.urdf");

/// A bundled chain by name (`panda`, also the FR3's, or `kitchen_panda`), else the URDF file at `name`.
pub fn urdf_text(name: &str) -> Result<String, String> {
    match name.trim() {
        "" | "panda" => Ok(PANDA_KINEMATICS_URDF.into()),
        "kitchen_panda" => Ok(KITCHEN_PANDA_KINEMATICS_URDF.into()),
        path => std::fs::read_to_string(path).map_err(|e| format!("{path}: {e} (a URDF file, or a bundled chain: panda, kitchen_panda)")),
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Motion {
    Fixed,
    Revolute(Unit<Vector3<f64>>),
    Prismatic(Unit<Vector3<f64>>),
}

#[derive(Debug, Clone)]
struct ChainJoint {
    name: String,
    child: String,
    origin: Isometry3<f64>,
    motion: Motion,
}

/// A serial chain, base link first.
#[derive(Debug, Clone)]
pub struct Chain {
    pub base: String,
    joints: Vec<ChainJoint>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum KinematicsError {
    #[error("robot description is not a URDF: {0}")]
    Xml(String),
    #[error("robot description: joint {joint}: {problem}")]
    Joint { joint: String, problem: String },
    #[error("robot description has no link '{link}' to end the kinematic chain at (links: {known:?})")]
    NoTip { link: String, known: Vec<String> },
    #[error(
        "the kinematic chain to '{tip}' has {found} movable joints, but the arm has {arm}: name a tip link after the arm's last joint"
    )]
    JointCount { tip: String, found: usize, arm: usize },
}

fn vector(joint: &str, what: &str, text: Option<&str>, default: [f64; 3]) -> Result<Vector3<f64>, KinematicsError> {
    let Some(text) = text else { return Ok(Vector3::from(default)) };
    let v: Vec<f64> = text
        .split_whitespace()
        .map(str::parse)
        .collect::<Result<_, _>>()
        .map_err(|_| KinematicsError::Joint { joint: joint.into(), problem: format!("{what}=\"{text}\" is not three numbers") })?;
    match v[..] {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok(Vector3::new(x, y, z)),
        _ => Err(KinematicsError::Joint { joint: joint.into(), problem: format!("{what}=\"{text}\" is not three finite numbers") }),
    }
}

impl Chain {
    /// The chain from the URDF's root to `tip`.
    pub fn from_urdf(xml: &str, tip: &str) -> Result<Self, KinematicsError> {
        let doc = roxmltree::Document::parse(xml).map_err(|e| KinematicsError::Xml(e.to_string()))?;
        let robot = doc.root_element();
        let links: Vec<String> =
            robot.children().filter(|n| n.has_tag_name("link")).filter_map(|n| n.attribute("name")).map(String::from).collect();
        // child link -> (joint, its parent link)
        let mut by_child: BTreeMap<String, (ChainJoint, String)> = BTreeMap::new();
        for j in robot.children().filter(|n| n.has_tag_name("joint")) {
            let name = j.attribute("name").unwrap_or_default().to_string();
            let link = |tag: &str| j.children().find(|c| c.has_tag_name(tag)).and_then(|c| c.attribute("link")).map(String::from);
            let (Some(parent), Some(child)) = (link("parent"), link("child")) else {
                return Err(KinematicsError::Joint { joint: name, problem: "needs a <parent link> and a <child link>".into() });
            };
            let origin = j.children().find(|c| c.has_tag_name("origin"));
            let xyz = vector(&name, "origin xyz", origin.and_then(|o| o.attribute("xyz")), [0.0; 3])?;
            let rpy = vector(&name, "origin rpy", origin.and_then(|o| o.attribute("rpy")), [0.0; 3])?;
            let axis =
                vector(&name, "axis xyz", j.children().find(|c| c.has_tag_name("axis")).and_then(|a| a.attribute("xyz")), [1.0, 0.0, 0.0])?;
            let unit = || {
                Unit::try_new(axis, 1e-9).ok_or_else(|| KinematicsError::Joint { joint: name.clone(), problem: "has a zero axis".into() })
            };
            let motion = match j.attribute("type").unwrap_or_default() {
                "fixed" => Motion::Fixed,
                "revolute" | "continuous" => Motion::Revolute(unit()?),
                "prismatic" => Motion::Prismatic(unit()?),
                other => {
                    return Err(KinematicsError::Joint { joint: name, problem: format!("type '{other}' is not a serial-chain joint") })
                }
            };
            let origin = Isometry3::from_parts(Translation3::from(xyz), UnitQuaternion::from_euler_angles(rpy.x, rpy.y, rpy.z));
            by_child.insert(child.clone(), (ChainJoint { name, child, origin, motion }, parent));
        }
        if !links.iter().any(|l| l == tip) {
            return Err(KinematicsError::NoTip { link: tip.into(), known: links });
        }
        let mut joints = Vec::new();
        let mut link = tip.to_string();
        while let Some((j, parent)) = by_child.remove(&link) {
            joints.push(j);
            link = parent;
        }
        joints.reverse();
        Ok(Self { base: link, joints })
    }

    /// The Franka Panda / FR3 chain, base `panda_link0` to the TCP `panda_hand_tcp`.
    pub fn panda() -> Self {
        Self::from_urdf(PANDA_KINEMATICS_URDF, "panda_hand_tcp").expect("the bundled Panda chain parses")
    }

    /// Movable joints, base to tip.
    pub fn dof(&self) -> usize {
        self.joints.iter().filter(|j| j.motion != Motion::Fixed).count()
    }

    /// The chain's joint names, base to tip (fixed ones included).
    pub fn joint_names(&self) -> Vec<&str> {
        self.joints.iter().map(|j| j.name.as_str()).collect()
    }

    /// Every link after the base, base to tip.
    pub fn links(&self) -> Vec<&str> {
        self.joints.iter().map(|j| j.child.as_str()).collect()
    }

    /// The pose of every link of `links()` in the base frame; `q` holds the movable joints' positions.
    pub fn frames(&self, q: &[f64]) -> Vec<Isometry3<f64>> {
        let mut out = Vec::with_capacity(self.joints.len());
        let mut pose = Isometry3::identity();
        let mut k = 0;
        for j in &self.joints {
            pose *= j.origin;
            match j.motion {
                Motion::Fixed => {}
                Motion::Revolute(axis) => {
                    pose *= UnitQuaternion::from_axis_angle(&axis, q.get(k).copied().unwrap_or(0.0));
                    k += 1;
                }
                Motion::Prismatic(axis) => {
                    pose *= Translation3::from(axis.into_inner() * q.get(k).copied().unwrap_or(0.0));
                    k += 1;
                }
            }
            out.push(pose);
        }
        out
    }

    /// For each movable joint, how far a checked point (at most `offset_m` from its link) moves at
    /// most per unit of that joint: for a revolute one, the lengths of the joint origins after it plus
    /// the offset (m per rad); for a prismatic one, 1 (m per m).
    pub fn reach_after(&self, offset_m: f64) -> Vec<f64> {
        let mut out = Vec::new();
        for (i, j) in self.joints.iter().enumerate() {
            if j.motion != Motion::Fixed {
                let rest: f64 = self.joints[i + 1..].iter().map(|n| n.origin.translation.vector.norm()).sum();
                out.push(if matches!(j.motion, Motion::Prismatic(_)) { 1.0 } else { rest + offset_m });
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_panda_at_zero_reaches_forward_and_down_as_franka_documents() {
        let c = Chain::panda();
        assert_eq!(c.dof(), 7);
        assert_eq!(c.base, "panda_link0");
        let f = c.frames(&[0.0; 7]);
        let links = c.links();
        let at = |name: &str| f[links.iter().position(|l| *l == name).unwrap()].translation.vector;
        // All joints at zero: the flange 0.088 m forward, at 0.333 + 0.316 + 0.384 - 0.107 m.
        let flange = at("panda_link8");
        assert!((flange - Vector3::new(0.088, 0.0, 0.926)).norm() < 1e-9, "{flange}");
        let tcp = at("panda_hand_tcp");
        assert!((tcp - Vector3::new(0.088, 0.0, 0.926 - 0.1034)).norm() < 1e-9, "{tcp}");
        // The Panda's "ready" pose: the TCP in front of the base, above the table.
        let ready = c.frames(&[0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]);
        let tcp = ready[links.iter().position(|l| *l == "panda_hand_tcp").unwrap()].translation.vector;
        assert!((tcp - Vector3::new(0.307, 0.0, 0.487)).norm() < 2e-3, "{tcp}");
    }

    #[test]
    fn bad_descriptions_are_named() {
        assert!(matches!(Chain::from_urdf("<robot", "x"), Err(KinematicsError::Xml(_))));
        let e = Chain::from_urdf(PANDA_KINEMATICS_URDF, "hand").unwrap_err();
        assert!(e.to_string().contains("no link 'hand'"), "{e}");
        let bad = PANDA_KINEMATICS_URDF.replace("0 -0.316 0", "0 x 0");
        let e = Chain::from_urdf(&bad, "panda_hand_tcp").unwrap_err();
        assert!(e.to_string().contains("panda_joint3") && e.to_string().contains("not three numbers"), "{e}");
    }
}
