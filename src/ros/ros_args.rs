//! The node's `--ros-args`, read as rcl reads them: `-r __node:=NAME` and `-r __ns:=/NS` name the node,
//! `-r FROM:=TO` remaps a topic (both sides resolved against the namespace and node name, so
//! `-r joint_states:=/franka/joint_states` and `-r /ns/joint_states:=...` are the same rule),
//! `-p NAME:=VALUE` sets any parameter (the value is YAML: `50`, `true`, `inpaint`, `[a, b]`), and
//! `--params-file FILE` reads a standard ROS 2 params file (parameters.rs), and `--enclave /NAME` (`-e`)
//! names the SROS2 enclave the node's DDS participant takes its identity from (dds_security.rs).

use std::path::PathBuf;

/// The node's name when `-r __node:=` does not give one.
pub const DEFAULT_NODE_NAME: &str = "playfusion";

#[derive(Debug, Default, Clone, PartialEq)]
pub struct RosArgs {
    pub node_name: Option<String>,
    pub namespace: Option<String>,
    pub remaps: Vec<(String, String)>,
    /// `-p NAME:=VALUE`, in the order given (later ones win).
    pub params: Vec<(String, String)>,
    /// `--params-file FILE`, in the order given (later ones win).
    pub params_files: Vec<PathBuf>,
    /// `--enclave /NAME`: the keystore's enclave for DDS security.
    pub enclave: Option<String>,
}

impl RosArgs {
    /// Reads everything after the first `--ros-args` (a `--` ends the ROS arguments).
    pub fn parse(args: &[String]) -> anyhow::Result<Self> {
        let mut out = Self::default();
        let mut it = args.iter().skip_while(|a| a.as_str() != "--ros-args").skip(1);
        while let Some(flag) = it.next() {
            if flag == "--" {
                break;
            }
            let value = it.next().ok_or_else(|| anyhow::anyhow!("--ros-args: {flag} needs a value"))?;
            if flag == "--params-file" {
                out.params_files.push(value.into());
                continue;
            }
            if flag == "--enclave" || flag == "-e" {
                out.enclave = Some(value.clone());
                continue;
            }
            let (k, v) = value.split_once(":=").ok_or_else(|| anyhow::anyhow!("--ros-args {flag} {value}: expected NAME:=VALUE"))?;
            match (flag.as_str(), k) {
                ("-r" | "--remap", "__node" | "__name") => out.node_name = Some(v.into()),
                ("-r" | "--remap", "__ns") => out.namespace = Some(v.into()),
                ("-r" | "--remap", _) => out.remaps.push((k.into(), v.into())),
                ("-p" | "--param", _) => out.params.push((k.into(), v.into())),
                _ => anyhow::bail!("--ros-args {flag} {value}: supported are -r __node:=NAME, -r __ns:=/NS, -r FROM:=TO, -p NAME:=VALUE, --params-file FILE and --enclave /NAME"),
            }
        }
        Ok(out)
    }

    pub fn node_name(&self) -> &str {
        self.node_name.as_deref().unwrap_or(DEFAULT_NODE_NAME)
    }

    /// The namespace, absolute and without a trailing '/' ("/" for the root).
    pub fn namespace(&self) -> String {
        let ns = self.namespace.as_deref().unwrap_or("/").trim_end_matches('/');
        if ns.is_empty() {
            "/".into()
        } else if ns.starts_with('/') {
            ns.into()
        } else {
            format!("/{ns}")
        }
    }

    /// The node's fully qualified name, e.g. "/robot2/playfusion".
    pub fn fully_qualified_name(&self) -> String {
        expand(self.node_name(), &self.namespace(), self.node_name())
    }

    /// The fully qualified name of `topic` once expanded and remapped (the first matching rule wins).
    pub fn resolve(&self, topic: &str) -> String {
        let (ns, node) = (self.namespace(), self.node_name());
        let name = expand(topic, &ns, node);
        self.remaps.iter().find(|(from, _)| expand(from, &ns, node) == name).map_or(name, |(_, to)| expand(to, &ns, node))
    }
}

/// A topic name made absolute: `/a` stays, `~/a` is under the node (`/ns/node/a`), `a` under the
/// namespace (`/ns/a`).
pub fn expand(name: &str, namespace: &str, node: &str) -> String {
    let under = |base: &str, rest: &str| format!("{}/{}", base.trim_end_matches('/'), rest.trim_start_matches('/'));
    if name.starts_with('/') {
        name.to_string()
    } else if let Some(rest) = name.strip_prefix('~') {
        under(&under(namespace, node), rest).trim_end_matches('/').to_string()
    } else {
        under(namespace, name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(s: &str) -> RosArgs {
        RosArgs::parse(&s.split_whitespace().map(String::from).collect::<Vec<_>>()).unwrap()
    }

    #[test]
    fn names_expand_against_the_namespace_and_node() {
        assert_eq!(expand("joint_states", "/", "playfusion"), "/joint_states");
        assert_eq!(expand("joint_states", "/robot2", "playfusion"), "/robot2/joint_states");
        assert_eq!(expand("~/instruction", "/robot2", "pf"), "/robot2/pf/instruction");
        assert_eq!(expand("~/instruction", "/", "playfusion"), "/playfusion/instruction");
        assert_eq!(expand("/diagnostics", "/robot2", "pf"), "/diagnostics");
        assert_eq!(expand("camera/image_raw", "/a/b", "pf"), "/a/b/camera/image_raw");
    }

    #[test]
    fn a_remap_matches_the_resolved_name_whichever_way_it_is_written() {
        for rule in ["joint_states:=/franka/joint_states", "/robot2/joint_states:=/franka/joint_states"] {
            let a = args(&format!("--ros-args -r __ns:=/robot2 -r {rule}"));
            assert_eq!(a.resolve("joint_states"), "/franka/joint_states", "{rule}");
            assert_eq!(a.resolve("~/status"), "/robot2/playfusion/status");
        }
        let a = args("--ros-args -r __node:=arm -r __ns:=robot2/ -r ~/instruction:=say");
        assert_eq!((a.namespace().as_str(), a.fully_qualified_name().as_str()), ("/robot2", "/robot2/arm"));
        assert_eq!(a.resolve("~/instruction"), "/robot2/say");
    }

    #[test]
    fn parameters_and_params_files_are_kept_in_order() {
        let a = args("serve --config x --ros-args -p control_rate_hz:=50 --params-file a.yaml -p scheduler.blend.mode:=linear --params-file b.yaml -- extra");
        assert_eq!(a.params, vec![("control_rate_hz".into(), "50".into()), ("scheduler.blend.mode".into(), "linear".into())]);
        assert_eq!(a.params_files, vec![PathBuf::from("a.yaml"), PathBuf::from("b.yaml")]);
        assert!(RosArgs::parse(&["--ros-args".into(), "-x".into(), "a:=b".into()]).is_err());
        assert!(RosArgs::parse(&["--ros-args".into(), "-p".into(), "novalue".into()]).is_err());
        assert_eq!(args("--ros-args --enclave /lab/arm -r __ns:=/x").enclave.as_deref(), Some("/lab/arm"));
        assert_eq!(args("--ros-args -e /playfusion").enclave.as_deref(), Some("/playfusion"));
    }
}
