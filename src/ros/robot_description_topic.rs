//! The URDF on the `robot_description` topic, as robot_state_publisher publishes it (std_msgs/String,
//! reliable, transient local, so a node that starts later still receives it), for the joint limits
//! (control/robot_description.rs) when the `robot_description` parameter is empty.

use super::topics;
use crate::msgs::messages::StringMsg;
use ros2_client::qos::{Durability, History, Reliability};
use ros2_client::{MessageTypeName, Node, QosProfile};
use std::time::{Duration, Instant};

/// Waits up to `wait_s` for the URDF on `topic` (a resolved name); the error says what to do.
pub fn receive(node: &mut Node, topic: &str, wait_s: f64) -> anyhow::Result<String> {
    let qos = QosProfile::subscription_default()
        .reliability(Reliability::Reliable { when_full: ros2_client::qos::WhenFull::Fail })
        .durability(Durability::TransientLocal)
        .history(History::KeepLast { depth: 1 });
    let t = node.create_topic(&topics::name(topic)?, MessageTypeName::new("std_msgs", "String"), &qos)?;
    let sub = node.create_subscription::<StringMsg>(&t, Some(qos))?;
    let deadline = Instant::now() + Duration::from_secs_f64(wait_s);
    while Instant::now() < deadline {
        match sub.take() {
            Ok(Some((msg, _))) if !msg.data.trim().is_empty() => return Ok(msg.data),
            Ok(_) => std::thread::sleep(Duration::from_millis(20)),
            Err(e) => tracing::warn!("{topic}: unreadable message ({e:?}); waiting for the next"),
        }
    }
    anyhow::bail!(
        "no URDF on {topic} within robot_description_wait_s {wait_s} s: start robot_state_publisher (it publishes it transient local), \
         remap the topic (-r robot_description:=/NAME), pass the URDF in the robot_description parameter, or set robot_description_wait_s 0 to use the built-in limits"
    )
}
