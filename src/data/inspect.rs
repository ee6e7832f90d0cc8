//! `playfusion dataset inspect BAG...`: what a recording holds before it is imported: per topic the
//! type, message count, rate and time span, and whether every message of the known types decodes.

use super::bag::{Bag, BagError, RawMessage};
use crate::msgs::cdr::decode;
use crate::msgs::messages::{CompressedImage, Float64MultiArray, Image, JointState};

#[derive(Debug, Clone, serde::Serialize)]
pub struct TopicReport {
    pub name: String,
    pub type_name: String,
    pub count: usize,
    pub rate_hz: f64,
    pub first_s: f64,
    pub last_s: f64,
    /// Messages of a known type that failed to decode, and the first reason.
    pub undecodable: usize,
    pub first_error: Option<String>,
    /// Joint names of the first JointState, or "WxH encoding" of the first image.
    pub detail: Option<String>,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct BagReport {
    pub path: String,
    pub duration_s: f64,
    pub topics: Vec<TopicReport>,
}

/// Decodes one message of a known type; Ok(None) for types this tool does not know.
fn check(m: &RawMessage) -> Result<Option<String>, String> {
    let e = |e: crate::msgs::cdr::CdrError| e.to_string();
    Ok(match m.type_name.as_str() {
        "sensor_msgs/msg/JointState" => Some(decode::<JointState>(&m.data).map_err(e)?.name.join(",")),
        "sensor_msgs/msg/Image" => {
            let i = decode::<Image>(&m.data).map_err(e)?;
            Some(format!("{}x{} {}", i.width, i.height, i.encoding))
        }
        "sensor_msgs/msg/CompressedImage" => Some(decode::<CompressedImage>(&m.data).map_err(e)?.format),
        "std_msgs/msg/Float64MultiArray" => Some(format!("{} values", decode::<Float64MultiArray>(&m.data).map_err(e)?.data.len())),
        _ => None,
    })
}

pub fn inspect(path: &std::path::Path) -> Result<BagReport, BagError> {
    let bag = Bag::open(path)?;
    let (t0, t1) = bag.span_s().unwrap_or((0.0, 0.0));
    let topics = bag
        .topics()
        .into_iter()
        .map(|t| {
            let msgs: Vec<&RawMessage> = bag.messages.iter().filter(|m| m.topic == t.name).collect();
            let (first, last) = (msgs[0].log_time_ns as f64 * 1e-9, msgs[msgs.len() - 1].log_time_ns as f64 * 1e-9);
            let (mut undecodable, mut first_error, mut detail) = (0, None, None);
            for m in &msgs {
                match check(m) {
                    Ok(d) => {
                        if detail.is_none() {
                            detail = d;
                        }
                    }
                    Err(reason) => {
                        undecodable += 1;
                        first_error.get_or_insert_with(|| format!("{} at {:.3} s: {reason}", t.name, m.log_time_ns as f64 * 1e-9 - t0));
                    }
                }
            }
            let rate_hz = if msgs.len() > 1 && last > first { (msgs.len() - 1) as f64 / (last - first) } else { 0.0 };
            TopicReport {
                name: t.name,
                type_name: t.type_name,
                count: t.count,
                rate_hz,
                first_s: first - t0,
                last_s: last - t0,
                undecodable,
                first_error,
                detail,
            }
        })
        .collect();
    Ok(BagReport { path: path.display().to_string(), duration_s: t1 - t0, topics })
}
