//! The node's inputs: every subscription, converted to plain data at once and put into the shared
//! state. Two threads, so that decoding a huge camera frame never delays joint states, instructions or
//! /clock. Stamps further ahead of the node's clock than `max_future_stamp_ms` are rejected and counted
//! (a message stamped an hour ahead would otherwise look fresh for an hour and blind the watchdog);
//! samples the middleware cannot deserialise are counted too. The node's own status, received back,
//! feeds the DDS liveness check (control_loop.rs).

use super::config::NodeConfig;
use super::node_clock::{stamp_s, NodeClock};
use super::shared_state::{Input, Shared};
use crate::control::observation::{Frame, JointSample};
use crate::model::config::{CameraConfig, ModelConfig};
use crate::msgs::convert::{clean_instruction, image_to_rgb, joint_state_to_state};
use crate::msgs::messages::*;
use futures::StreamExt;
use ros2_client::builtin_interfaces::Time;
use ros2_client::Subscription;
use std::sync::atomic::Ordering;
use std::sync::{Arc, Mutex};

pub struct Subscriptions {
    pub cameras: Vec<Subscription<Image>>,
    pub joint_states: Subscription<JointState>,
    pub instructions: Subscription<StringMsg>,
    pub clock: Option<Subscription<Clock>>,
    /// The node's own status topic.
    pub status_loopback: Subscription<PolicyStatus>,
}

/// Names of the subscribed topics, for messages.
pub struct TopicNames {
    pub cameras: Vec<String>,
    pub joint_states: String,
    pub instruction: String,
}

/// The stamp in seconds, or how far (ms) it lies beyond the tolerated future.
fn checked_stamp(t: &Time, clock: &NodeClock, max_future_s: f64) -> Result<f64, f64> {
    let s = stamp_s(t, clock);
    let now = clock.now_s();
    if clock.started() && s - now > max_future_s {
        Err((s - now) * 1e3)
    } else {
        Ok(s)
    }
}

/// Starts the camera thread and the thread for everything else.
pub fn spawn(
    subs: Subscriptions,
    names: TopicNames,
    shared: Arc<Mutex<Shared>>,
    clock: NodeClock,
    cfg: &NodeConfig,
    model: &ModelConfig,
) -> std::io::Result<()> {
    let Subscriptions { cameras, joint_states, instructions, clock: clock_sub, status_loopback } = subs;
    let max_future_s = cfg.max_future_stamp_ms / 1e3;
    {
        let (shared, clock, model, max_pixels, topics) =
            (shared.clone(), clock.clone(), model.clone(), cfg.max_image_pixels, names.cameras.clone());
        std::thread::Builder::new().name("ros-input-images".into()).spawn(move || {
            let streams = cameras.iter().enumerate().map(|(i, sub)| {
                let camera = Camera { index: i, config: model.cameras[i].clone(), topic: topics[i].clone(), max_pixels, max_future_s };
                let (shared, clock) = (shared.clone(), clock.clone());
                sub.async_stream().for_each(move |r| {
                    match r {
                        Ok((msg, _)) => on_image(&shared, &camera, &clock, &msg),
                        Err(e) => shared.lock().expect("state lock").undecodable(&camera.topic, &format!("{e:?}")),
                    }
                    futures::future::ready(())
                })
            });
            futures::executor::block_on(futures::future::join_all(streams));
        })?;
    }
    let cfg = cfg.clone();
    std::thread::Builder::new().name("ros-input".into()).spawn(move || {
        let joints = joint_states.async_stream().for_each(|r| {
            let mut s = shared.lock().expect("state lock");
            match r {
                Ok((msg, _)) => on_joint_state(&mut s, &msg, &clock, &cfg, &names.joint_states),
                Err(e) => s.undecodable(&names.joint_states, &format!("{e:?}")),
            }
            futures::future::ready(())
        });
        let instructions = instructions.async_stream().for_each(|r| {
            let mut s = shared.lock().expect("state lock");
            match r {
                Ok((msg, _)) => on_instruction(&mut s, &msg.data, cfg.max_instruction_bytes, &names.instruction),
                Err(e) => {
                    s.counters.rejected_instructions += 1;
                    s.undecodable(&names.instruction, &format!("{e:?}"));
                }
            }
            futures::future::ready(())
        });
        let sim_clock = async {
            if let (Some(sub), Some(ns)) = (&clock_sub, &clock.sim_ns) {
                sub.async_stream()
                    .for_each(|r| {
                        if let Ok((c, _)) = r {
                            ns.store(c.clock.to_nanos(), Ordering::Relaxed);
                        }
                        futures::future::ready(())
                    })
                    .await;
            }
        };
        let loopback = status_loopback.async_stream().for_each(|r| {
            if r.is_ok() {
                shared.lock().expect("state lock").statuses_without_loopback = 0;
            }
            futures::future::ready(())
        });
        futures::executor::block_on(async { futures::join!(joints, instructions, sim_clock, loopback) });
    })?;
    Ok(())
}

/// One camera stream's settings, for its handler.
struct Camera {
    index: usize,
    config: CameraConfig,
    topic: String,
    max_pixels: u64,
    max_future_s: f64,
}

/// A camera frame: refused when stamped in the future (before decoding), else converted to the model's
/// size outside the lock (a big frame holds up nobody else) and buffered, or rejected with the reason.
fn on_image(shared: &Mutex<Shared>, cam: &Camera, clock: &NodeClock, msg: &Image) {
    let source = || format!("camera '{}' ({})", cam.config.name, cam.topic);
    match checked_stamp(&msg.header.stamp, clock, cam.max_future_s) {
        Err(ahead_ms) => shared.lock().expect("state lock").reject_future_stamp(Input::Image, &source(), ahead_ms, cam.max_future_s * 1e3),
        Ok(stamp_s) => {
            let converted = image_to_rgb(msg, cam.config.width as u32, cam.config.height as u32, cam.max_pixels);
            let mut s = shared.lock().expect("state lock");
            match converted {
                Ok(rgb) => {
                    s.buffer.push_frame(cam.index, Frame { stamp_s, rgb });
                    s.counters.images_accepted[cam.index] += 1;
                }
                Err(e) => s.reject(Input::Image, format!("{}: {e}; image dropped", source())),
            }
        }
    }
}

/// A joint state: the configured joints in order plus the gripper width, or rejected with the reason.
fn on_joint_state(s: &mut Shared, msg: &JointState, clock: &NodeClock, cfg: &NodeConfig, topic: &str) {
    let state = joint_state_to_state(msg, &cfg.arm_joint_names, &cfg.gripper_joint_names);
    match (state, checked_stamp(&msg.header.stamp, clock, cfg.max_future_stamp_ms / 1e3)) {
        (_, Err(ahead_ms)) => s.reject_future_stamp(Input::JointState, topic, ahead_ms, cfg.max_future_stamp_ms),
        (Ok(state), Ok(stamp_s)) => {
            s.buffer.push_joints(JointSample { stamp_s, state });
            s.counters.joint_states_accepted += 1;
        }
        (Err(e), _) => s.reject(Input::JointState, format!("{topic}: {e}; joint state dropped")),
    }
}

/// An instruction: cleaned (clean_instruction), and a new one replaces the current one.
fn on_instruction(s: &mut Shared, data: &str, max_bytes: usize, topic: &str) {
    if !s.active() {
        let state = s.managed.map_or("", |m| m.label());
        return s.reject(
            Input::Instruction,
            format!("{topic}: the managed node is {state}, so instructions are refused (`ros2 lifecycle set NODE activate`); instruction dropped"),
        );
    }
    match clean_instruction(data, max_bytes) {
        // The same text again changes nothing, unless the arm holds on it (a goal was cancelled).
        Ok(text) if s.instruction.as_deref() == Some(text.as_str()) && s.hold_version != Some(s.instruction_version) => {}
        Ok(text) => {
            s.instruct(text);
        }
        Err(e) => s.reject(Input::Instruction, format!("{topic}: {e}; instruction dropped")),
    }
}
