//! Joint limits from the robot's own description, as ros2_control reads them: a URDF's
//! `<joint><limit lower upper velocity/>` (the `robot_description` parameter) and a ros2_control
//! `joint_limits.yaml` (`joint_limits: {NAME: {has_velocity_limits: true, max_velocity: ..,
//! has_acceleration_limits, max_acceleration, has_jerk_limits, max_jerk, has_position_limits,
//! min_position, max_position}}`). The built-in tables (limits.rs) stay the fallback. Both are applied
//! joint by joint and the narrower bound wins, so a description can only tighten what the node
//! commands; each disagreement is reported so the user sees which side was narrower.

use super::limits::{ArmLimits, AxisLimits};
use std::collections::BTreeMap;

/// What a description says about one joint; None where it is silent.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct JointBounds {
    pub position: Option<(f64, f64)>,
    pub velocity: Option<f64>,
    pub acceleration: Option<f64>,
    pub jerk: Option<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum DescriptionError {
    #[error("robot_description is not a URDF: {0}. Pass the XML itself (`-p robot_description:=\"$(xacro robot.urdf.xacro)\"`)")]
    Xml(String),
    #[error("robot_description: joint {joint}: {problem}")]
    Joint { joint: String, problem: String },
    #[error("joint limits file {path}: {problem} (expected ros2_control's `joint_limits: {{JOINT: {{has_velocity_limits: true, max_velocity: ..}}}}`)")]
    LimitsFile { path: String, problem: String },
    #[error(
        "{source_name} lists no joint {joint} of arm_joint_names (it has {known:?}): check arm_joint_names against the robot's description"
    )]
    Missing { source_name: String, joint: String, known: Vec<String> },
}

/// The bounds of every limited joint in a URDF (revolute and prismatic joints with a `<limit>`).
pub fn from_urdf(xml: &str) -> Result<BTreeMap<String, JointBounds>, DescriptionError> {
    let doc = roxmltree::Document::parse(xml).map_err(|e| DescriptionError::Xml(e.to_string()))?;
    let mut out = BTreeMap::new();
    for joint in doc.descendants().filter(|n| n.has_tag_name("joint") && n.parent().is_some_and(|p| p.has_tag_name("robot"))) {
        let name = joint.attribute("name").unwrap_or_default().to_string();
        let kind = joint.attribute("type").unwrap_or_default();
        let Some(limit) = joint.children().find(|c| c.has_tag_name("limit")) else { continue };
        let num = |attr: &str| -> Result<Option<f64>, DescriptionError> {
            limit
                .attribute(attr)
                .map(|v| {
                    v.trim().parse::<f64>().map_err(|_| DescriptionError::Joint {
                        joint: name.clone(),
                        problem: format!("limit {attr}=\"{v}\" is not a number"),
                    })
                })
                .transpose()
        };
        let position = match (kind, num("lower")?, num("upper")?) {
            ("continuous", _, _) => None,
            (_, Some(lo), Some(hi)) if lo <= hi => Some((lo, hi)),
            (_, Some(lo), Some(hi)) => return Err(DescriptionError::Joint { joint: name, problem: format!("lower {lo} > upper {hi}") }),
            _ => None,
        };
        let velocity = num("velocity")?.filter(|v| *v > 0.0);
        out.insert(name, JointBounds { position, velocity, acceleration: None, jerk: None });
    }
    Ok(out)
}

/// The bounds in a ros2_control joint_limits.yaml (only those whose `has_*_limits` is true).
pub fn from_joint_limits_yaml(text: &str, path: &str) -> Result<BTreeMap<String, JointBounds>, DescriptionError> {
    let bad = |problem: String| DescriptionError::LimitsFile { path: path.into(), problem };
    let doc: serde_yaml::Value = serde_yaml::from_str(text).map_err(|e| bad(e.to_string()))?;
    let joints = doc.get("joint_limits").and_then(|j| j.as_mapping()).ok_or_else(|| bad("no `joint_limits:` map".into()))?;
    let mut out = BTreeMap::new();
    for (name, entry) in joints {
        let name = name.as_str().unwrap_or_default().to_string();
        let flag = |k: &str| entry.get(k).and_then(|v| v.as_bool()).unwrap_or(false);
        let num = |k: &str| entry.get(k).and_then(|v| v.as_f64());
        let when = |has: &str, k: &str| -> Result<Option<f64>, DescriptionError> {
            if !flag(has) {
                return Ok(None);
            }
            num(k).filter(|v| *v > 0.0).map(Some).ok_or_else(|| bad(format!("{name}: {has} is true but {k} is missing or not positive")))
        };
        let position = match (flag("has_position_limits"), num("min_position"), num("max_position")) {
            (true, Some(lo), Some(hi)) if lo <= hi => Some((lo, hi)),
            (true, _, _) => return Err(bad(format!("{name}: has_position_limits needs min_position <= max_position"))),
            _ => None,
        };
        let b = JointBounds {
            position,
            velocity: when("has_velocity_limits", "max_velocity")?,
            acceleration: when("has_acceleration_limits", "max_acceleration")?,
            jerk: when("has_jerk_limits", "max_jerk")?,
        };
        out.insert(name, b);
    }
    Ok(out)
}

/// `table` narrowed joint by joint (in `names` order) by a description; returns the limits and one line
/// per bound where the two disagree.
pub fn narrowed(
    table: &ArmLimits,
    names: &[String],
    source_name: &str,
    bounds: &BTreeMap<String, JointBounds>,
) -> Result<(ArmLimits, Vec<String>), DescriptionError> {
    let mut out = table.clone();
    let mut notes = Vec::new();
    for (axis, name) in out.joints.iter_mut().zip(names) {
        let b = bounds.get(name).ok_or_else(|| DescriptionError::Missing {
            source_name: source_name.into(),
            joint: name.clone(),
            known: bounds.keys().cloned().collect(),
        })?;
        let mut note = |what: &str, built_in: f64, described: f64, narrower: f64| {
            if (built_in - described).abs() > 1e-9 {
                let side = if narrower == described { source_name } else { "the built-in table" };
                notes.push(format!("{name} {what}: built-in {built_in}, {source_name} {described}; using {narrower} ({side})"));
            }
        };
        let AxisLimits { position_min, position_max, velocity, acceleration, jerk } = *axis;
        if let Some((lo, hi)) = b.position {
            axis.position_min = position_min.max(lo);
            axis.position_max = position_max.min(hi);
            note("lower position", position_min, lo, axis.position_min);
            note("upper position", position_max, hi, axis.position_max);
            if axis.position_min > axis.position_max {
                return Err(DescriptionError::Joint {
                    joint: name.clone(),
                    problem: format!("its range [{lo}, {hi}] does not overlap the built-in [{position_min}, {position_max}]"),
                });
            }
        }
        for (what, built_in, described, slot) in [
            ("velocity", velocity, b.velocity, &mut axis.velocity),
            ("acceleration", acceleration, b.acceleration, &mut axis.acceleration),
            ("jerk", jerk, b.jerk, &mut axis.jerk),
        ] {
            if let Some(d) = described {
                *slot = built_in.min(d);
                note(what, built_in, d, *slot);
            }
        }
    }
    Ok((out, notes))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(prefix: &str) -> Vec<String> {
        (1..=7).map(|i| format!("{prefix}_joint{i}")).collect()
    }

    #[test]
    fn a_urdf_can_only_narrow_the_table_and_each_difference_is_reported() {
        let xml = r#"<robot name="r"><link name="a"/>
            <joint name="fr3_joint1" type="revolute"><limit lower="-2.0" upper="2.9" velocity="2.0" effort="87"/></joint>
            <joint name="fr3_joint2" type="revolute"><limit lower="-1.7837" upper="1.7837" velocity="2.62" effort="87"/></joint>
            <joint name="fr3_finger_joint1" type="prismatic"><limit lower="0" upper="0.04" velocity="0.2" effort="100"/></joint>
            <joint name="fixed_one" type="fixed"/></robot>"#;
        let b = from_urdf(xml).unwrap();
        assert_eq!(b["fr3_joint1"], JointBounds { position: Some((-2.0, 2.9)), velocity: Some(2.0), acceleration: None, jerk: None });
        assert!(!b.contains_key("fixed_one"));
        let mut only_two = b.clone();
        for i in 3..=7 {
            only_two.insert(format!("fr3_joint{i}"), JointBounds::default());
        }
        let (l, notes) = narrowed(&ArmLimits::fr3(), &names("fr3"), "robot_description", &only_two).unwrap();
        assert_eq!((l.joints[0].position_min, l.joints[0].position_max, l.joints[0].velocity), (-2.0, 2.7437, 2.0));
        assert_eq!(l.joints[1], ArmLimits::fr3().joints[1]);
        assert_eq!(notes.len(), 3, "{notes:?}");
        assert!(notes[0].contains("fr3_joint1 lower position") && notes[0].contains("using -2 (robot_description)"), "{notes:?}");
        assert!(notes.iter().any(|n| n.contains("upper position") && n.contains("built-in table")), "{notes:?}");
        let e = narrowed(&ArmLimits::fr3(), &names("fr3"), "robot_description", &b).unwrap_err().to_string();
        assert!(e.contains("no joint fr3_joint3"), "{e}");
    }

    #[test]
    fn the_fr3_and_panda_descriptions_agree_with_the_built_in_tables() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/robot_description");
        for (file, table, prefix) in [("fr3.urdf", ArmLimits::fr3(), "fr3"), ("panda.urdf", ArmLimits::panda(), "panda")] {
            let b = from_urdf(&std::fs::read_to_string(dir.join(file)).unwrap()).unwrap();
            let (l, notes) = narrowed(&table, &names(prefix), file, &b).unwrap();
            assert!(notes.is_empty() && l == table, "{file}: {notes:?}");
        }
        let y = std::fs::read_to_string(dir.join("panda_joint_limits.yaml")).unwrap();
        let (l, notes) = narrowed(&ArmLimits::panda(), &names("panda"), "yaml", &from_joint_limits_yaml(&y, "yaml").unwrap()).unwrap();
        assert!(notes.is_empty() && l == ArmLimits::panda(), "{notes:?}");
        // The FR3 table under the Panda's limits: the narrower of each wins, and every difference is named.
        let (l, notes) = narrowed(
            &ArmLimits::fr3(),
            &names("panda"),
            "panda.urdf",
            &from_urdf(&std::fs::read_to_string(dir.join("panda.urdf")).unwrap()).unwrap(),
        )
        .unwrap();
        assert_eq!((l.joints[0].velocity, l.joints[0].position_max, l.joints[5].position_min), (2.175, 2.7437, 0.5445));
        assert!(notes.len() >= 14, "{notes:?}");
    }

    #[test]
    fn joint_limits_yaml_gives_acceleration_and_jerk_only_where_flagged() {
        let y = "joint_limits:\n  panda_joint1: {has_velocity_limits: true, max_velocity: 2.0, has_acceleration_limits: true, max_acceleration: 5.0, has_jerk_limits: false, max_jerk: 1.0}\n";
        let b = from_joint_limits_yaml(y, "x.yaml").unwrap();
        assert_eq!(b["panda_joint1"], JointBounds { position: None, velocity: Some(2.0), acceleration: Some(5.0), jerk: None });
        assert!(from_joint_limits_yaml("joint_limits:\n  j: {has_velocity_limits: true}\n", "x.yaml")
            .unwrap_err()
            .to_string()
            .contains("max_velocity"));
        assert!(from_joint_limits_yaml("limits: {}\n", "x.yaml").is_err());
        assert!(from_urdf("<robot><joint name='j' type='revolute'><limit lower='a' upper='1' velocity='1'/></joint></robot>")
            .unwrap_err()
            .to_string()
            .contains("not a number"));
        assert!(from_urdf("not xml").is_err());
    }
}
