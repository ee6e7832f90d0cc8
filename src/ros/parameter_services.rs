//! The node's six rcl_interfaces parameter services (`ros2 param list/get/set/describe/dump/load`), served
//! here instead of by ros2-client so that `describe` answers with real descriptors: type, description,
//! range and read-only (parameter_descriptors.rs). Values, validation, the set action and
//! `/parameter_events` stay ros2-client's: every set goes through `Node::set_parameter`.

use super::parameter_descriptors::descriptor;
use super::service_server;
use ros2_client::parameters::raw;
use ros2_client::rcl_interfaces::*;
use ros2_client::{Message, Node, ParameterValue};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

type Server<Req, Resp> = ros2_client::Server<Req, Resp>;

/// Why a set is refused before ros2-client sees it (the node's validator), for the atomic service,
/// which checks every parameter before setting any.
pub type Check = Box<dyn Fn(&str, &ParameterValue) -> Result<(), String> + Send>;

pub struct ParameterServices {
    get: Server<GetParametersRequest, GetParametersResponse>,
    get_types: Server<GetParameterTypesRequest, GetParameterTypesResponse>,
    set: Server<SetParametersRequest, SetParametersResponse>,
    set_atomically: Server<SetParametersRequest, SetParametersAtomicallyResponse>,
    list: Server<ListParametersRequest, ListParametersResponse>,
    describe: Server<DescribeParametersRequest, DescribeParametersResponse>,
    check: Check,
}

/// How often the services look for requests: parameter calls are interactive, not real-time.
const POLL: Duration = Duration::from_millis(10);

fn server<Req: Message + Clone + 'static, Resp: Message + 'static>(
    node: &mut Node,
    service: &str,
    ty: &str,
) -> anyhow::Result<Server<Req, Resp>> {
    service_server::create(node, service, ("rcl_interfaces", ty))
}

fn answer<Req: Message + Clone + 'static, Resp: Message + 'static>(server: &Server<Req, Resp>, respond: impl FnOnce(&Req) -> Resp) -> bool {
    service_server::answer(server, "parameter", respond)
}

impl ParameterServices {
    /// The six services under the node's name (`/ns/node/get_parameters`, ...). The node must be
    /// created with `start_parameter_services(false)`, or two servers would answer each request.
    pub fn create(node: &mut Node, check: Check) -> anyhow::Result<Self> {
        Ok(Self {
            get: server(node, "get_parameters", "GetParameters")?,
            get_types: server(node, "get_parameter_types", "GetParameterTypes")?,
            set: server(node, "set_parameters", "SetParameters")?,
            set_atomically: server(node, "set_parameters_atomically", "SetParametersAtomically")?,
            list: server(node, "list_parameters", "ListParameters")?,
            describe: server(node, "describe_parameters", "DescribeParameters")?,
            check,
        })
    }

    /// Answers requests on a thread of its own until `stop`.
    pub fn spawn(self, node: Arc<Node>, stop: Arc<AtomicBool>) -> std::io::Result<std::thread::JoinHandle<()>> {
        std::thread::Builder::new().name("ros-parameters".into()).spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                if !self.answer_one_round(&node) {
                    std::thread::sleep(POLL);
                }
            }
        })
    }

    /// Answers whatever requests are waiting; false if there were none.
    fn answer_one_round(&self, node: &Node) -> bool {
        let mut busy = false;
        busy |= answer(&self.get, |r| GetParametersResponse {
            values: r.names.iter().map(|n| node.get_parameter(n).unwrap_or(ParameterValue::NotSet).into()).collect(),
        });
        busy |= answer(&self.get_types, |r| GetParameterTypesResponse {
            values: r
                .names
                .iter()
                .map(|n| ParameterValue::to_parameter_type_raw(&node.get_parameter(n).unwrap_or(ParameterValue::NotSet)))
                .collect(),
        });
        busy |= answer(&self.set, |r| SetParametersResponse { results: r.parameter.iter().map(|p| result(set_one(node, p))).collect() });
        busy |= answer(&self.set_atomically, |r| SetParametersAtomicallyResponse { result: result(self.set_all(node, &r.parameter)) });
        busy |= answer(&self.list, |r| ListParametersResponse { result: list(&node.list_parameters(), &r.prefixes, r.depth) });
        busy |= answer(&self.describe, |r| DescribeParametersResponse {
            values: r.names.iter().map(|n| node.get_parameter(n).map_or_else(|| unknown(n), |v| descriptor(n, &v))).collect(),
        });
        busy
    }

    /// All or nothing: every parameter is checked before any is set.
    fn set_all(&self, node: &Node, params: &[raw::Parameter]) -> Result<(), String> {
        for p in params {
            let value = ParameterValue::from(p.value.clone());
            if node.get_parameter(&p.name).is_none() {
                return Err(format!("parameter '{}' is not declared by this node (`ros2 param list` shows them)", p.name));
            }
            (self.check)(&p.name, &value)?;
        }
        params.iter().try_for_each(|p| set_one(node, p))
    }
}

fn set_one(node: &Node, p: &raw::Parameter) -> Result<(), String> {
    let value = ParameterValue::from(p.value.clone());
    if matches!(value, ParameterValue::NotSet) {
        return Err(format!("parameter '{}' cannot be undeclared", p.name));
    }
    node.set_parameter(&p.name, value)
}

fn result(r: Result<(), String>) -> raw::SetParametersResult {
    match r {
        Ok(()) => raw::SetParametersResult { successful: true, reason: String::new() },
        Err(reason) => raw::SetParametersResult { successful: false, reason },
    }
}

fn unknown(name: &str) -> raw::ParameterDescriptor {
    raw::ParameterDescriptor {
        name: name.to_string(),
        r#type: raw::ParameterType::NOT_SET,
        description: "not a parameter of this node (`ros2 param list` shows them)".into(),
        additional_constraints: String::new(),
        read_only: true,
        dynamic_typing: false,
        floating_point_range: vec![],
        integer_range: vec![],
    }
}

/// ListParameters as rclcpp answers it: with no prefixes, the names with fewer than `depth` dots
/// (0: any); otherwise the names equal to a prefix, or under `prefix.` with fewer than `depth` dots
/// counting the one after the prefix (so depth 2 lists direct children). The result's prefixes are the
/// distinct namespaces (up to the last dot) of the names listed.
pub fn list(names: &[String], prefixes: &[String], depth: u64) -> ListParametersResult {
    let within = |s: &str| depth == 0 || (s.matches('.').count() as u64) < depth;
    let mut out = ListParametersResult { names: vec![], prefixes: vec![] };
    let mut sorted = names.to_vec();
    sorted.sort();
    for name in sorted {
        let under = |p: &String| {
            name == *p || name.strip_prefix(p.as_str()).and_then(|r| r.strip_prefix('.')).is_some_and(|r| within(&format!(".{r}")))
        };
        if (prefixes.is_empty() && within(&name)) || prefixes.iter().any(under) {
            if let Some((ns, _)) = name.rsplit_once('.') {
                if !out.prefixes.iter().any(|p| p == ns) {
                    out.prefixes.push(ns.to_string());
                }
            }
            out.names.push(name);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn listing_follows_rclcpp_prefix_and_depth_rules() {
        let names: Vec<String> =
            ["control_rate_hz", "scheduler.max_chunks", "scheduler.blend.mode", "tracking.lag_ms"].iter().map(|s| s.to_string()).collect();
        let all = list(&names, &[], 0);
        assert_eq!(all.names.len(), 4);
        assert!(all.prefixes.contains(&"scheduler.blend".to_string()) && all.prefixes.contains(&"tracking".to_string()));
        assert_eq!(list(&names, &[], 1).names, vec!["control_rate_hz"]);
        assert!(list(&names, &["scheduler".into()], 1).names.is_empty(), "depth counts the separator after the prefix");
        assert_eq!(list(&names, &["scheduler".into()], 2).names, vec!["scheduler.max_chunks"]);
        assert_eq!(list(&names, &["scheduler".into()], 0).names, vec!["scheduler.blend.mode", "scheduler.max_chunks"]);
    }
}
