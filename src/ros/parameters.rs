//! The node's configuration from the places ROS 2 puts parameters, in rcl's order: the defaults, then
//! each params file in the order given, then each `-p NAME:=VALUE`; later ones win. A params file is
//! the standard one (`playfusion: {ros__parameters: {...}}`); its entries for `/**`, `/**/NODE`, the
//! node's name or its fully qualified name apply. Nested maps and dotted names are the same parameter
//! (`scheduler: {blend: {mode: linear}}` is `scheduler.blend.mode`). A group with a `mode` (the
//! scheduler's blend) starts afresh when the mode changes, so `-p scheduler.blend.mode:=linear
//! -p scheduler.blend.window_s:=0.2` replaces the inpaint blend and its `overlap_s`.

use super::config::NodeConfig;
use super::ros_args::RosArgs;
use crate::model::config::ConfigError;
use serde_json::{Map, Value};
use std::path::{Path, PathBuf};

/// The node's configuration: defaults, then `files` and `args.params_files`, then `args.params`, validated.
pub fn node_config(files: &[PathBuf], args: &RosArgs) -> Result<NodeConfig, ConfigError> {
    let mut value = serde_json::to_value(NodeConfig::default()).expect("the default node config serialises");
    let fqn = args.fully_qualified_name();
    let mut origins = Vec::new();
    for path in files.iter().chain(&args.params_files) {
        let origin = path.display().to_string();
        for (name, leaf) in params_file(path, args.node_name(), &fqn)? {
            set(&mut value, &name, leaf).map_err(|problem| ConfigError::Parameter { origin: origin.clone(), name, problem })?;
        }
        origins.push(origin);
    }
    for (name, text) in &args.params {
        let origin = format!(
            "-p {name}:={}",
            if text.len() > 40 {
                format!("{}...", &text[..text.char_indices().nth(40).map_or(text.len(), |(i, _)| i)])
            } else {
                text.clone()
            }
        );
        let leaf = parse_value(text, get(&value, name)).map_err(|problem| ConfigError::Parameter {
            origin: origin.clone(),
            name: name.clone(),
            problem,
        })?;
        set(&mut value, name, leaf).map_err(|problem| ConfigError::Parameter { origin: origin.clone(), name: name.clone(), problem })?;
        origins.push(origin);
    }
    let origin = if origins.is_empty() { "the defaults".to_string() } else { origins.join(", ") };
    let cfg: NodeConfig = serde_json::from_value(value).map_err(|e| ConfigError::Parameter {
        origin: origin.clone(),
        name: "(one of them)".into(),
        problem: e.to_string(),
    })?;
    cfg.validate(&origin)?;
    Ok(cfg)
}

/// The parameters a params file gives this node, flattened to dotted names ("mode" first in each group).
fn params_file(path: &Path, node: &str, fqn: &str) -> Result<Vec<(String, Value)>, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read { path: path.into(), source })?;
    let doc: serde_yaml::Value = serde_yaml::from_str(&text).map_err(|source| ConfigError::Parse { path: path.into(), source })?;
    let bad = |problem: String| ConfigError::Parameter { origin: path.display().to_string(), name: "(file)".into(), problem };
    let entries =
        doc.as_mapping().ok_or_else(|| bad("is not a params file: expected `NODE: {ros__parameters: {...}}` at the top".into()))?;
    let keys: Vec<String> = entries.keys().filter_map(|k| k.as_str().map(String::from)).collect();
    let mut out = Vec::new();
    for key in keys.iter().filter(|k| applies(k, node, fqn)) {
        let params = entries.get(key.as_str()).and_then(|e| e.get("ros__parameters")).and_then(|p| p.as_mapping());
        let params = params.ok_or_else(|| bad(format!("entry `{key}` has no `ros__parameters:` map under it")))?;
        flatten("", params, &mut out);
    }
    if out.is_empty() && !keys.iter().any(|k| applies(k, node, fqn)) {
        return Err(bad(format!(
            "has no entry for node {fqn} (its entries: {keys:?}); write `{node}:` or `/**:` with `ros__parameters:` under it"
        )));
    }
    Ok(out)
}

fn applies(key: &str, node: &str, fqn: &str) -> bool {
    key == "/**" || key == fqn || key == node || key == format!("/**/{node}")
}

fn flatten(prefix: &str, map: &serde_yaml::Mapping, out: &mut Vec<(String, Value)>) {
    let mut entries: Vec<(&serde_yaml::Value, &serde_yaml::Value)> = map.iter().collect();
    entries.sort_by_key(|(k, _)| k.as_str() != Some("mode"));
    for (k, v) in entries {
        let key = k.as_str().map_or_else(|| to_json(k).to_string(), String::from);
        let name = if prefix.is_empty() { key } else { format!("{prefix}.{key}") };
        match v.as_mapping() {
            Some(m) if !m.is_empty() => flatten(&name, m, out),
            _ => out.push((name, to_json(v))),
        }
    }
}

/// A `-p` value: YAML, except that a text parameter (a URDF, a path; the optional ones default to
/// null) takes the text as it is when it does not read as a YAML scalar.
fn parse_value(text: &str, current: Option<&Value>) -> Result<Value, String> {
    let parsed = serde_yaml::from_str::<serde_yaml::Value>(text);
    let scalar = matches!(&parsed, Ok(v) if !v.is_mapping() && !v.is_sequence());
    let is_text = matches!(current, Some(Value::String(_))) || (matches!(current, Some(Value::Null)) && !scalar);
    match parsed {
        Ok(serde_yaml::Value::String(s)) => Ok(Value::String(s)),
        Ok(_) | Err(_) if is_text => Ok(Value::String(text.to_string())),
        Ok(v) => Ok(to_json(&v)),
        Err(e) => Err(format!("the value is not YAML: {e}")),
    }
}

fn get<'v>(root: &'v Value, name: &str) -> Option<&'v Value> {
    name.split('.').try_fold(root, |at, key| at.get(key))
}

fn to_json(v: &serde_yaml::Value) -> Value {
    serde_json::to_value(v).unwrap_or(Value::Null)
}

/// Sets the parameter `name` (dotted) in the config tree; unknown names are refused with the known ones.
fn set(root: &mut Value, name: &str, leaf: Value) -> Result<(), String> {
    let parts: Vec<&str> = name.split('.').collect();
    let (last, groups) = parts.split_last().expect("split gives at least one part");
    let mut at = root;
    for (i, key) in groups.iter().enumerate() {
        let group = parts[..i].join(".");
        let obj = at.as_object_mut().ok_or_else(|| format!("`{group}` is a parameter, not a group of them"))?;
        if !obj.contains_key(*key) {
            return Err(unknown(&group, obj));
        }
        at = obj.get_mut(*key).expect("checked above");
    }
    let group = groups.join(".");
    let obj = at.as_object_mut().ok_or_else(|| format!("`{group}` is a parameter, not a group of them"))?;
    if !obj.contains_key(*last) && !obj.contains_key("mode") {
        return Err(unknown(&group, obj));
    }
    if *last == "mode" && obj.get("mode") != Some(&leaf) {
        obj.clear();
    }
    obj.insert((*last).to_string(), leaf);
    Ok(())
}

fn unknown(group: &str, obj: &Map<String, Value>) -> String {
    let names = obj.keys().map(String::as_str).collect::<Vec<_>>().join(", ");
    format!("no such parameter; {} has {names}", if group.is_empty() { "the node" } else { group })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::scheduler::Blend;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    fn ros(s: &str) -> RosArgs {
        RosArgs::parse(&s.split_whitespace().map(String::from).collect::<Vec<_>>()).unwrap()
    }

    #[test]
    fn files_then_overrides_in_order_nested_or_dotted() {
        let dir = tempfile::tempdir().unwrap();
        let a = write(
            dir.path(),
            "a.yaml",
            "/**:\n  ros__parameters:\n    control_rate_hz: 50\n    scheduler: {blend: {overlap_s: 0.3, mode: inpaint}}\n",
        );
        let b = write(dir.path(), "b.yaml", "playfusion:\n  ros__parameters:\n    control_rate_hz: 200\n    tracking.max_error_rad: 0.5\n");
        let c = node_config(&[a.clone(), b.clone()], &ros("--ros-args -p status_rate_hz:=5")).unwrap();
        assert_eq!((c.control_rate_hz, c.status_rate_hz, c.tracking.max_error_rad), (200.0, 5.0, 0.5));
        assert_eq!(c.scheduler.blend, Blend::Inpaint { overlap_s: 0.3 });
        let c = node_config(&[b, a], &ros("--ros-args -p scheduler.blend.mode:=linear -p scheduler.blend.window_s:=0.1")).unwrap();
        assert_eq!((c.control_rate_hz, c.scheduler.blend), (50.0, Blend::Linear { window_s: 0.1 }));
    }

    #[test]
    fn entries_for_other_nodes_do_not_apply_and_a_file_for_none_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let f = write(
            dir.path(),
            "f.yaml",
            "/robot2/playfusion:\n  ros__parameters: {control_rate_hz: 10}\nother: {ros__parameters: {x: 1}}\n",
        );
        assert_eq!(node_config(std::slice::from_ref(&f), &ros("--ros-args -r __ns:=/robot2")).unwrap().control_rate_hz, 10.0);
        let e = node_config(&[f], &ros("--ros-args -r __ns:=/robot1")).unwrap_err().to_string();
        assert!(e.contains("no entry for node /robot1/playfusion") && e.contains("ros__parameters"), "{e}");
    }

    #[test]
    fn unknown_names_bad_values_and_out_of_range_values_say_which_parameter() {
        let e = node_config(&[], &ros("--ros-args -p control_rate:=50")).unwrap_err().to_string();
        assert!(e.contains("control_rate") && e.contains("control_rate_hz"), "{e}");
        let e = node_config(&[], &ros("--ros-args -p scheduler.nope:=1")).unwrap_err().to_string();
        assert!(e.contains("scheduler has") && e.contains("blend"), "{e}");
        let e = node_config(&[], &ros("--ros-args -p inference_steps:=ten")).unwrap_err().to_string();
        assert!(e.contains("-p inference_steps:=ten"), "{e}");
        let e = node_config(&[], &ros("--ros-args -p control_rate_hz:=5000")).unwrap_err().to_string();
        assert!(e.contains("control_rate_hz") && e.contains("1..=1000"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let flat = write(dir.path(), "flat.yaml", "control_rate_hz: 50\n");
        let e = node_config(&[flat], &RosArgs::default()).unwrap_err().to_string();
        assert!(e.contains("no entry for node /playfusion"), "{e}");
    }

    #[test]
    fn a_ready_pose_of_the_wrong_length_outside_the_limits_or_too_fast_is_refused_naming_it() {
        let e = node_config(&[], &ros("--ros-args -p ready_pose.joints_rad:=[0.0,0.0]")).unwrap_err().to_string();
        assert!(e.contains("ready_pose.joints_rad") && e.contains("lists 2 joints, the arm has 7"), "{e}");
        let e =
            node_config(&[], &ros("--ros-args -p ready_pose.joints_rad:=[0.0,-0.785,0.0,-2.356,0.0,1.571,9.0]")).unwrap_err().to_string();
        assert!(e.contains("joint 7 is 9 rad, outside the arm's position limits"), "{e}");
        let e = node_config(&[], &ros("--ros-args -p ready_pose.speed_rad_s:=5.0")).unwrap_err().to_string();
        assert!(e.contains("ready_pose.speed_rad_s") && e.contains("0.01..=2 rad/s"), "{e}");
        let c = node_config(&[], &ros("--ros-args -p ready_pose.between_steps:=true")).unwrap();
        assert!(c.ready_pose.between_steps && c.ready_pose.joints_rad.len() == 7);
        let c = node_config(&[], &ros("--ros-args -p ready_pose.gripper_width_m:=0.08 -p ready_pose.settle_s:=1.0")).unwrap();
        assert_eq!((c.ready_pose.gripper_width_m, c.ready_pose.settle_s), (Some(0.08), 1.0));
        let e = node_config(&[], &ros("--ros-args -p ready_pose.gripper_width_m:=0.5")).unwrap_err().to_string();
        assert!(e.contains("ready_pose.gripper_width_m") && e.contains("0..=0.08 m, or null"), "{e}");
    }

    #[test]
    fn a_text_parameter_takes_a_urdf_or_a_path_as_it_is() {
        let urdf = "<robot name=\"r\"><joint name=\"fr3_joint1\" type=\"revolute\"><limit lower=\"-1\" upper=\"1\" velocity=\"0.5\"/></joint></robot>";
        let c = node_config(
            &[],
            &RosArgs {
                params: vec![("robot_description".into(), urdf.into()), ("joint_limits_file".into(), "/tmp/x: y.yaml".into())],
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(c.robot_description, urdf);
        let c = node_config(&[], &ros("--ros-args -p language_model_dir:=/opt/minilm -p sampler:=ddpm")).unwrap();
        assert_eq!(c.language_model_dir.as_deref(), Some(Path::new("/opt/minilm")));
        assert_eq!(c.sampler, crate::model::config::SamplerKind::Ddpm);
    }

    #[test]
    fn the_presets_are_params_files_for_the_default_node() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/node");
        for preset in ["franka_fr3.yaml", "panda.yaml", "kitchen_sim.yaml"] {
            node_config(&[root.join(preset)], &RosArgs::default()).unwrap_or_else(|e| panic!("{preset}: {e}"));
            node_config(&[root.join(preset)], &ros("--ros-args -r __ns:=/robot2 -r __node:=arm"))
                .unwrap_or_else(|e| panic!("{preset} under /robot2/arm: {e}"));
        }
    }
}
