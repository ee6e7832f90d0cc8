//! What `ros2 param describe` shows for each node parameter: its description, type, numeric range and
//! whether it is read-only. Descriptions are the doc comments of the config fields the parameters come
//! from (build.rs extracts them) and, for the blend, live_parameters.rs. The ranges below are also the
//! ones `NodeConfig::validate` and the live parameters check, so what `describe` says and what the node
//! accepts cannot drift apart.

use super::live_parameters::LiveParameters;
use super::parameter_bounds::bound;
use ros2_client::parameters::raw;
use ros2_client::ParameterValue;

include!(concat!(env!("OUT_DIR"), "/parameter_docs.rs"));

/// A parameter's description, or None when it has none (a test keeps every parameter described).
pub fn description(name: &str) -> Option<&'static str> {
    PARAMETER_DOCS.iter().chain(LiveParameters::DOCS).find(|(n, _)| *n == name).map(|(_, d)| *d)
}

/// The descriptor `ros2 param describe NODE name` shows.
pub fn descriptor(name: &str, value: &ParameterValue) -> raw::ParameterDescriptor {
    let dynamic = LiveParameters::is_dynamic(name);
    let b = bound(name);
    let range = |from: f64, to: f64| raw::FloatingPointRange { from_value: from, to_value: to, step: 0.0 };
    let mut constraints = b.map(|b| b.allowed.to_string()).unwrap_or_default();
    if !dynamic {
        let read_only = LiveParameters::READ_ONLY;
        constraints = if constraints.is_empty() { read_only.to_string() } else { format!("{constraints}; {read_only}") };
    } else {
        constraints = format!("{constraints}{}takes effect while the node runs", if constraints.is_empty() { "" } else { "; " });
    }
    raw::ParameterDescriptor {
        name: name.to_string(),
        r#type: ParameterValue::to_parameter_type_raw(value),
        description: description(name).unwrap_or("").to_string(),
        additional_constraints: constraints,
        read_only: !dynamic,
        dynamic_typing: false,
        floating_point_range: b
            .filter(|b| !b.integer && matches!(value, ParameterValue::Double(_)))
            .map(|b| range(b.lo, b.hi))
            .into_iter()
            .collect(),
        integer_range: b
            .filter(|_| matches!(value, ParameterValue::Integer(_)))
            .map(|b| raw::IntegerRange {
                from_value: b.lo as i64,
                to_value: if b.hi >= i64::MAX as f64 { i64::MAX } else { b.hi as i64 },
                step: if b.integer { 1 } else { 0 },
            })
            .into_iter()
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros::config::NodeConfig;
    use crate::ros::parameter_bounds::BOUNDS;

    /// The dotted names of every leaf of the default config, as the node declares them.
    fn leaves(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, serde_json::Value)>) {
        match v {
            serde_json::Value::Object(m) => {
                m.iter().for_each(|(k, v)| leaves(&if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") }, v, out))
            }
            leaf => out.push((prefix.to_string(), leaf.clone())),
        }
    }

    #[test]
    fn every_parameter_is_described_and_every_range_names_a_numeric_parameter() {
        let mut all = Vec::new();
        leaves("", &serde_json::to_value(NodeConfig::default()).unwrap(), &mut all);
        let mut names: Vec<String> = all.iter().map(|(n, _)| n.clone()).collect();
        names.extend(
            LiveParameters::new(500.0, crate::control::scheduler::Blend::None, true).declared().into_iter().map(|(n, _)| n.to_string()),
        );
        let undescribed: Vec<&String> = names.iter().filter(|n| description(n).is_none_or(|d| d.len() < 10)).collect();
        assert!(undescribed.is_empty(), "parameters without a description (add a /// doc comment to their config field): {undescribed:?}");
        for b in BOUNDS {
            assert!(names.iter().any(|n| n == b.name), "BOUNDS names {}, which is no node parameter", b.name);
        }
        for (n, v) in &all {
            if v.is_number() {
                assert!(bound(n).is_some(), "numeric parameter {n} has no range in BOUNDS");
            }
        }
    }

    #[test]
    fn descriptors_carry_type_range_and_read_only() {
        let d = descriptor("control_rate_hz", &ParameterValue::Double(100.0));
        assert!(d.read_only && d.r#type == 3 && d.description.contains("rate"));
        assert_eq!((d.floating_point_range[0].from_value, d.floating_point_range[0].to_value), (1.0, 1000.0));
        assert!(d.additional_constraints.contains("restart"), "{}", d.additional_constraints);
        let d = descriptor("realtime_priority", &ParameterValue::Integer(80));
        assert_eq!((d.integer_range[0].from_value, d.integer_range[0].to_value, d.integer_range[0].step), (0, 99, 1));
        let d = descriptor("max_obs_age_ms", &ParameterValue::Double(500.0));
        assert!(!d.read_only && d.additional_constraints.contains("while the node runs"));
        let d = descriptor("scheduler.blend.mode", &ParameterValue::String("inpaint".into()));
        assert!(!d.read_only && d.r#type == 4 && d.description.contains("inpaint"));
        assert!(bound("completion.threshold").is_some_and(|b| !b.admits(1.0) && b.admits(0.9) && !b.admits(f64::NAN)));
        assert!(bound("realtime_priority").is_some_and(|b| b.admits(0.0) && !b.admits(1.5) && !b.admits(100.0)));
    }
}
