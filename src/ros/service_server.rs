//! The node's own service servers (the parameter and lifecycle services): created under the node's
//! name with the QoS rclcpp's services use, and answered one waiting request at a time.

use ros2_client::{Message, Name, Node, QosProfile, RmwRequestId, Server, ServiceMapping, ServiceTypeName};

/// `~/service` of type `package/srv/ty`.
pub fn create<Req: Message + Clone + 'static, Resp: Message + 'static>(
    node: &mut Node,
    service: &str,
    (package, ty): (&str, &str),
) -> anyhow::Result<Server<Req, Resp>> {
    let qos = QosProfile::publisher_default().history(ros2_client::qos::History::KeepLast { depth: 10 });
    let name = Name::new(&node.fully_qualified_name(), service).map_err(|e| anyhow::anyhow!("service name {service}: {e:?}"))?;
    Ok(node.create_server(ServiceMapping::Enhanced, &name, &ServiceTypeName::new(package, ty), qos.clone(), qos)?)
}

/// Takes one waiting request, if any, and sends the response; true if there was one. `what` names
/// the services in warnings.
pub fn answer<Req: Message + Clone + 'static, Resp: Message + 'static>(
    server: &Server<Req, Resp>,
    what: &str,
    respond: impl FnOnce(&Req) -> Resp,
) -> bool {
    let (id, request): (RmwRequestId, Req) = match server.receive_request() {
        Ok(Some(r)) => r,
        Ok(None) => return false,
        Err(e) => {
            tracing::warn!("{what} service request unreadable ({e:?}); ignored");
            return false;
        }
    };
    if let Err(e) = server.send_response(id, respond(&request)) {
        tracing::warn!("{what} service response not sent: {e:?}");
    }
    true
}
