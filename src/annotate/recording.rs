//! One recording opened for annotation: its cameras' frames (decoded on request, as JPEG), the joint
//! positions and gripper width over time, all on the recording's clock (the time the annotations YAML
//! uses). A rosbag2 recording is read as it is, on the bag's clock (s from its first message); topics
//! are found by type: every `sensor_msgs/msg/Image` or `CompressedImage` topic is a camera, the
//! `sensor_msgs/msg/JointState` topic gives the joints. A LeRobotDataset is imported first (as
//! `dataset import --lerobot` does, into a scratch cache) and each episode is a recording named as the
//! import names it (`episode_000003`), on the policy grid (step k at k * dt_s).

use crate::data::bag::Bag;
use crate::data::cache::{DatasetIndex, Episode};
use crate::data::lerobot::import::import_lerobot;
use crate::data::lerobot::mapping::LeRobotMapping;
use crate::msgs::cdr::decode;
use crate::msgs::convert::{image_to_rgb, DEFAULT_MAX_IMAGE_PIXELS};
use crate::msgs::messages::{CompressedImage, Image, JointState};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// A camera topic (a camera name for a LeRobotDataset): each frame's time and where it is (the index
/// of its message in the bag, or its step in the episode).
#[derive(Debug, Clone, Serialize)]
pub struct Camera {
    pub topic: String,
    pub times_s: Vec<f64>,
    #[serde(skip)]
    messages: Vec<usize>,
}

/// Joint positions over time, and the gripper width (the sum of the finger joints).
#[derive(Debug, Clone, Default, Serialize)]
pub struct Signals {
    pub times_s: Vec<f64>,
    pub joint_names: Vec<String>,
    /// Indexed `[joint][sample]`.
    pub positions: Vec<Vec<f64>>,
    pub gripper_width: Vec<f64>,
}

pub struct Recording {
    /// The name the annotations use: the bag folder's or file's name.
    pub name: String,
    pub duration_s: f64,
    pub cameras: Vec<Camera>,
    pub signals: Signals,
    frames: Frames,
}

/// Where the frames come from.
enum Frames {
    Bag(Bag),
    /// An imported episode; per camera its cache name and [height, width].
    Episode(Episode, Vec<(String, [u32; 2])>),
}

/// Refuses `path` when it is, or holds (in its folder, or at any depth with `recursive`), a symbolic
/// link leaving its folder; `what` names the folder in the error.
fn check_links(path: &Path, what: &str, recursive: bool) -> Result<(), String> {
    let io = |p: &Path, e: std::io::Error| format!("{}: {e}", p.display());
    let root = path.canonicalize().map_err(|e| io(path, e))?;
    let folder = if root.is_dir() { root.clone() } else { root.parent().map(Path::to_path_buf).unwrap_or_default() };
    let inside = |p: &Path| -> Result<PathBuf, String> {
        let real = p.canonicalize().map_err(|e| io(p, e))?;
        if real.starts_with(&folder) {
            return Ok(real);
        }
        Err(format!(
            "{} is a link to {}, outside the {what}'s folder {}: copy the file in instead",
            p.display(),
            real.display(),
            folder.display()
        ))
    };
    if !root.is_dir() {
        return inside(path).map(drop);
    }
    let mut dirs = vec![root.clone()];
    while let Some(dir) = dirs.pop() {
        for entry in std::fs::read_dir(&dir).map_err(|e| io(&dir, e))? {
            let p = entry.map_err(|e| io(&dir, e))?.path();
            let real = inside(&p)?;
            if recursive && real.is_dir() && p.symlink_metadata().is_ok_and(|m| m.is_dir()) {
                dirs.push(real);
            }
        }
    }
    Ok(())
}

impl Recording {
    pub fn open(path: &Path) -> Result<Self, String> {
        check_links(path, "recording", false)?;
        let bag = Bag::open(path).map_err(|e| e.to_string())?;
        let name = path.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default();
        let origin = bag.messages.first().map_or(0, |m| m.log_time_ns);
        let t = |ns: i64| (ns - origin) as f64 * 1e-9;
        let duration_s = bag.messages.last().map_or(0.0, |m| t(m.log_time_ns));
        let mut cameras: Vec<Camera> = Vec::new();
        let mut signals = Signals::default();
        for (i, m) in bag.messages.iter().enumerate() {
            match m.type_name.as_str() {
                "sensor_msgs/msg/Image" | "sensor_msgs/msg/CompressedImage" => {
                    let cam = match cameras.iter_mut().position(|c| c.topic == m.topic) {
                        Some(k) => &mut cameras[k],
                        None => {
                            cameras.push(Camera { topic: m.topic.clone(), times_s: Vec::new(), messages: Vec::new() });
                            cameras.last_mut().expect("pushed")
                        }
                    };
                    cam.times_s.push(t(m.log_time_ns));
                    cam.messages.push(i);
                }
                "sensor_msgs/msg/JointState" => {
                    let Ok(js) = decode::<JointState>(&m.data) else { continue };
                    if signals.joint_names.is_empty() {
                        signals.joint_names = js.name.clone();
                        signals.positions = vec![Vec::new(); js.name.len()];
                    }
                    if js.name != signals.joint_names || js.position.len() != js.name.len() {
                        continue;
                    }
                    signals.times_s.push(t(m.log_time_ns));
                    let mut width = 0.0;
                    for (k, (n, q)) in js.name.iter().zip(&js.position).enumerate() {
                        signals.positions[k].push(*q);
                        if n.contains("finger") {
                            width += q;
                        }
                    }
                    signals.gripper_width.push(width);
                }
                _ => {}
            }
        }
        if cameras.is_empty() {
            let topics: Vec<String> = bag.topics().into_iter().map(|t| format!("{} ({})", t.name, t.type_name)).collect();
            return Err(format!(
                "{}: no camera topic (sensor_msgs/msg/Image or CompressedImage) to annotate by; it has {topics:?}",
                path.display()
            ));
        }
        Ok(Self { name, duration_s, cameras, signals, frames: Frames::Bag(bag) })
    }

    /// Whether `path` is a LeRobotDataset folder (it has meta/info.json).
    pub fn is_lerobot(path: &Path) -> bool {
        crate::data::lerobot::info::Info::path(path).is_file()
    }

    /// Every episode of the LeRobotDataset at `root`, imported with `mapping` into `scratch` (a
    /// folder this call may replace).
    pub fn open_lerobot(root: &Path, mapping: &LeRobotMapping, scratch: &Path) -> Result<Vec<Self>, String> {
        check_links(root, "dataset", true)?;
        import_lerobot(root, mapping, None, scratch)?;
        let index = DatasetIndex::open(scratch).map_err(|e| format!("{}: {e}", scratch.display()))?;
        let mut out = Vec::with_capacity(index.episodes.len());
        for name in &index.episodes {
            let ep = Episode::open(&index, scratch, name).map_err(|e| format!("{}: {e}", scratch.join(name).display()))?;
            let steps = ep.index.steps;
            let times_s: Vec<f64> = (0..steps).map(|k| k as f64 * index.dt_s).collect();
            let arm = index.arm_joint_names.len();
            let rows: Vec<Vec<f32>> = (0..steps).map(|k| ep.state(k)).collect();
            let signals = Signals {
                times_s: times_s.clone(),
                joint_names: index.arm_joint_names.clone(),
                positions: (0..arm).map(|j| rows.iter().map(|r| r[j] as f64).collect()).collect(),
                gripper_width: rows.iter().map(|r| r.get(arm).copied().unwrap_or(0.0) as f64).collect(),
            };
            let cams: Vec<(String, [u32; 2])> = index.cameras.iter().map(|(k, v)| (k.clone(), *v)).collect();
            if cams.is_empty() {
                return Err(format!("{}: no camera feature to annotate by", root.display()));
            }
            let cameras =
                cams.iter().map(|(k, _)| Camera { topic: k.clone(), times_s: times_s.clone(), messages: (0..steps).collect() }).collect();
            let duration_s = steps.saturating_sub(1) as f64 * index.dt_s;
            out.push(Self { name: name.clone(), duration_s, cameras, signals, frames: Frames::Episode(ep, cams) });
        }
        Ok(out)
    }

    /// The frame of `camera` shown at time `t_s` (the newest at or before it), as RGB and its size.
    pub fn frame_at(&self, camera: usize, t_s: f64) -> Result<(Vec<u8>, u32, u32), String> {
        let cam = self.cameras.get(camera).ok_or_else(|| format!("no camera {camera} (this recording has {})", self.cameras.len()))?;
        let k = cam.times_s.partition_point(|&x| x <= t_s + 1e-6).saturating_sub(1);
        let bag = match &self.frames {
            Frames::Bag(bag) => bag,
            Frames::Episode(ep, cams) => {
                let (name, [h, w]) = &cams[camera];
                return Ok((ep.image(name, cam.messages[k], (*h * *w * 3) as usize).to_vec(), *w, *h));
            }
        };
        let m = &bag.messages[cam.messages[k]];
        let err = |e: String| format!("{} {} at {:.3} s: {e}", self.name, cam.topic, cam.times_s[k]);
        if m.type_name.ends_with("CompressedImage") {
            let c: CompressedImage = decode(&m.data).map_err(|e| err(e.to_string()))?;
            let img = image::load_from_memory(&c.data).map_err(|e| err(e.to_string()))?.to_rgb8();
            let (w, h) = img.dimensions();
            return Ok((img.into_raw(), w, h));
        }
        let img: Image = decode(&m.data).map_err(|e| err(e.to_string()))?;
        let rgb = image_to_rgb(&img, img.width, img.height, DEFAULT_MAX_IMAGE_PIXELS).map_err(|e| err(e.to_string()))?;
        Ok((rgb, img.width, img.height))
    }

    /// The frame at `t_s` as a JPEG.
    pub fn jpeg_at(&self, camera: usize, t_s: f64, quality: u8) -> Result<Vec<u8>, String> {
        let (rgb, w, h) = self.frame_at(camera, t_s)?;
        let mut out = Vec::new();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality)
            .encode(&rgb, w, h, image::ExtendedColorType::Rgb8)
            .map_err(|e| e.to_string())?;
        Ok(out)
    }
}
