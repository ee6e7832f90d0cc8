//! `playfusion dataset import`: play recordings to training episodes. Each bag's streams are
//! time-aligned on the policy's grid of period dt (joint states and commanded targets interpolated
//! linearly, camera frames the newest at or before each grid time, compressed frames decoded), images
//! resized to the model's size, and the result written to the on-disk cache (cache.rs). Problems are
//! errors or counted warnings that name the bag, topic and time; nothing is dropped silently.

use super::annotations::Annotations;
use super::bag::{Bag, RawMessage};
use super::cache::{EpisodeWriter, SegmentSteps};
use super::config::{CameraStream, DatasetConfig};
use crate::msgs::cdr::decode;
use crate::msgs::convert::{image_to_rgb, joint_state_to_state};
use crate::msgs::messages::{CompressedImage, Float64, Float64MultiArray, Image, JointState};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ImportError {
    #[error(transparent)]
    Bag(#[from] super::bag::BagError),
    #[error(transparent)]
    Annotations(#[from] super::annotations::AnnotationError),
    #[error("cannot read dataset config {path}: {reason}")]
    Config { path: PathBuf, reason: String },
    #[error("bag {bag}: topic {topic} is missing (the bag has {have:?})")]
    MissingTopic { bag: String, topic: String, have: Vec<String> },
    #[error("bag {bag} topic {topic} at {t_s:.3} s: {reason}")]
    Message { bag: String, topic: String, t_s: f64, reason: String },
    #[error("bag {bag}: streams do not overlap in time (joint states, commands and cameras)")]
    NoOverlap { bag: String },
    #[error("writing the cache {path}: {reason}")]
    Write { path: PathBuf, reason: String },
}

/// Counted, non-fatal findings of one bag.
#[derive(Debug, Default, Clone, Serialize)]
pub struct ImportWarnings {
    /// Messages whose stamp is not after the previous one on the same topic (kept in stamp order).
    pub unsorted_stamps: usize,
    /// Messages with the same stamp as the previous one (the later one is dropped).
    pub duplicate_stamps: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct EpisodeSummary {
    pub bag: String,
    pub steps: usize,
    pub duration_s: f64,
    pub segments: usize,
    pub rates_hz: BTreeMap<String, f64>,
    pub warnings: ImportWarnings,
}

/// A time series of one stream after decoding.
struct Series<T> {
    t: Vec<f64>,
    v: Vec<T>,
}

/// A stamp in seconds after `origin_ns`: the header stamp, or the log time when the header is unset.
/// Relative times keep sub-nanosecond precision in f64 (absolute epoch seconds would not).
fn stamp_of(header_ns: i64, log_ns: i64, origin_ns: i64) -> f64 {
    ((if header_ns != 0 { header_ns } else { log_ns }) - origin_ns) as f64 * 1e-9
}

/// Grid lookups accept a frame stamped this much after the grid time (clock rounding).
const STAMP_TOLERANCE_S: f64 = 1e-6;

/// Sorts by stamp and drops exact duplicates, counting both.
fn tidy<T>(mut s: Vec<(f64, T)>, w: &mut ImportWarnings) -> Series<T> {
    w.unsorted_stamps += s.windows(2).filter(|p| p[1].0 < p[0].0).count();
    s.sort_by(|a, b| a.0.total_cmp(&b.0));
    let before = s.len();
    s.dedup_by(|b, a| b.0 == a.0);
    w.duplicate_stamps += before - s.len();
    let (t, v) = s.into_iter().unzip();
    Series { t, v }
}

fn rate(s: &[f64]) -> f64 {
    if s.len() < 2 {
        0.0
    } else {
        (s.len() - 1) as f64 / (s[s.len() - 1] - s[0]).max(1e-9)
    }
}

/// Linear interpolation of vector samples at `t` (clamped at the ends).
fn interp(s: &Series<Vec<f64>>, t: f64) -> Vec<f64> {
    let i = s.t.partition_point(|&x| x <= t);
    if i == 0 {
        return s.v[0].clone();
    }
    if i >= s.t.len() {
        return s.v[s.t.len() - 1].clone();
    }
    let (t0, t1) = (s.t[i - 1], s.t[i]);
    let w = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
    s.v[i - 1].iter().zip(&s.v[i]).map(|(a, b)| a + w * (b - a)).collect()
}

/// A decoded frame: its time on the recording's clock (s), RGB bytes and its (width, height) as recorded.
type Frame = (f64, Vec<u8>, (u32, u32));

fn decode_image(m: &RawMessage, cam: &CameraStream, origin_ns: i64) -> Result<Frame, String> {
    match m.type_name.as_str() {
        "sensor_msgs/msg/Image" => {
            let img: Image = decode(&m.data).map_err(|e| e.to_string())?;
            let size = (img.width, img.height);
            Ok((
                stamp_of(img.header.stamp.to_nanos(), m.log_time_ns, origin_ns),
                image_to_rgb(&img, cam.width, cam.height, crate::msgs::convert::DEFAULT_MAX_IMAGE_PIXELS).map_err(|e| e.to_string())?,
                size,
            ))
        }
        "sensor_msgs/msg/CompressedImage" => {
            let c: CompressedImage = decode(&m.data).map_err(|e| e.to_string())?;
            let img = image::load_from_memory(&c.data).map_err(|e| format!("{} image does not decode: {e}", c.format))?.to_rgb8();
            let size = img.dimensions();
            let rgb = image::imageops::resize(&img, cam.width, cam.height, image::imageops::FilterType::Triangle).into_raw();
            Ok((stamp_of(c.header.stamp.to_nanos(), m.log_time_ns, origin_ns), rgb, size))
        }
        other => Err(format!("type {other} is not an image type")),
    }
}

/// Imports one bag into `writer`.
pub fn import_bag(
    config: &DatasetConfig,
    bag_path: &Path,
    name: &str,
    annotations: &Annotations,
    annotations_path: &Path,
    writer: &mut EpisodeWriter,
) -> Result<EpisodeSummary, ImportError> {
    let bag = Bag::open(bag_path)?;
    let span = bag.span_s().unwrap_or((0.0, 0.0));
    let mut durations: BTreeMap<String, f64> = annotations.segments.iter().map(|s| (s.bag.clone(), f64::INFINITY)).collect();
    durations.insert(name.into(), span.1 - span.0);
    annotations.validate(annotations_path, &durations)?;
    check_topics(config, &bag, name)?;
    let mut w = ImportWarnings::default();
    let streams = Streams::read(config, &bag, name, &mut w)?;
    let grid = streams.resample(config, name)?;
    // Segments in grid steps (bag-relative seconds -> steps from the grid start).
    let to_step = |x: f64| ((x - grid.start) / config.dt_s).round().clamp(0.0, (grid.steps() - 1) as f64) as usize;
    let segments: Vec<SegmentSteps> = annotations
        .segments
        .iter()
        .filter(|s| s.bag == name)
        .map(|s| SegmentSteps { start: to_step(s.start), end: to_step(s.end), instruction: s.instruction.clone() })
        .collect();
    writer
        .write(name, &config.into(), &grid.states, &grid.actions, &grid.images, &segments, streams.origin_ns as f64 * 1e-9 + grid.start)
        .map_err(|reason| ImportError::Write { path: writer.dir().into(), reason })?;
    let (steps, duration_s) = (grid.steps(), grid.end - grid.start);
    Ok(EpisodeSummary { bag: name.into(), steps, duration_s, segments: segments.len(), rates_hz: streams.rates_hz(config), warnings: w })
}

/// Every topic the config names is in the bag, or the error lists what the bag has.
fn check_topics(config: &DatasetConfig, bag: &Bag, name: &str) -> Result<(), ImportError> {
    let have: Vec<String> = bag.topics().into_iter().map(|t| t.name).collect();
    let mut needed: Vec<&String> = vec![&config.joint_states_topic, &config.command_topic];
    needed.extend(config.cameras.values().map(|c| &c.topic));
    needed.extend(config.gripper_command_topic.iter());
    match needed.into_iter().find(|t| !have.contains(t)) {
        Some(topic) => Err(ImportError::MissingTopic { bag: name.into(), topic: topic.clone(), have }),
        None => Ok(()),
    }
}

/// A bag's streams, decoded, sorted and de-duplicated, on the bag's clock (s from its first message).
struct Streams {
    origin_ns: i64,
    joints: Series<Vec<f64>>,
    commands: Series<Vec<f64>>,
    gripper: Option<Series<Vec<f64>>>,
    frames: BTreeMap<String, Series<Vec<u8>>>,
}

/// The streams on the policy's grid of period dt, from `start` to `end` (s).
struct Grid {
    start: f64,
    end: f64,
    states: Vec<Vec<f64>>,
    actions: Vec<Vec<f64>>,
    images: BTreeMap<String, Vec<Vec<u8>>>,
}

impl Grid {
    fn steps(&self) -> usize {
        self.states.len()
    }
}

fn on<'a>(bag: &'a Bag, topic: &'a str) -> impl Iterator<Item = &'a RawMessage> + 'a {
    bag.messages.iter().filter(move |m| m.topic == topic)
}

impl Streams {
    fn read(config: &DatasetConfig, bag: &Bag, name: &str, w: &mut ImportWarnings) -> Result<Self, ImportError> {
        let origin_ns = bag.messages.first().map_or(0, |m| m.log_time_ns);
        let err = |topic: &str, m: &RawMessage, reason: String| ImportError::Message {
            bag: name.into(),
            topic: topic.into(),
            t_s: (m.log_time_ns - origin_ns) as f64 * 1e-9,
            reason,
        };
        let mut joints = Vec::new();
        for m in on(bag, &config.joint_states_topic) {
            let js: JointState = decode(&m.data).map_err(|e| err(&config.joint_states_topic, m, e.to_string()))?;
            let state = joint_state_to_state(&js, &config.arm_joint_names, &config.gripper_joint_names)
                .map_err(|e| err(&config.joint_states_topic, m, e.to_string()))?;
            joints.push((stamp_of(js.header.stamp.to_nanos(), m.log_time_ns, origin_ns), state));
        }
        let mut commands = Vec::new();
        for m in on(bag, &config.command_topic) {
            let c: Float64MultiArray = decode(&m.data).map_err(|e| err(&config.command_topic, m, e.to_string()))?;
            if c.data.len() != config.arm_joint_names.len() || c.data.iter().any(|x| !x.is_finite()) {
                let need = config.arm_joint_names.len();
                return Err(err(
                    &config.command_topic,
                    m,
                    format!("command has {} values (need {need} finite joint targets)", c.data.len()),
                ));
            }
            commands.push((stamp_of(0, m.log_time_ns, origin_ns), c.data));
        }
        let mut gripper = None;
        if let Some(topic) = &config.gripper_command_topic {
            let mut g = Vec::new();
            for m in on(bag, topic) {
                let v: Float64 = decode(&m.data).map_err(|e| err(topic, m, e.to_string()))?;
                g.push((stamp_of(0, m.log_time_ns, origin_ns), vec![v.data]));
            }
            gripper = Some(tidy(g, w));
        }
        let mut frames = BTreeMap::new();
        for (cam_name, cam) in &config.cameras {
            let mut v = Vec::new();
            let mut first_size = None;
            for m in on(bag, &cam.topic) {
                let (t, rgb, size) = decode_image(m, cam, origin_ns).map_err(|e| err(&cam.topic, m, e))?;
                match first_size {
                    None => first_size = Some(size),
                    Some(s) if s != size => {
                        return Err(err(&cam.topic, m, format!("image size changed from {}x{} to {}x{}", s.0, s.1, size.0, size.1)))
                    }
                    _ => {}
                }
                v.push((t, rgb));
            }
            frames.insert(cam_name.clone(), tidy(v, w));
        }
        Ok(Self { origin_ns, joints: tidy(joints, w), commands: tidy(commands, w), gripper, frames })
    }

    /// Joint states and commands interpolated linearly, each camera's newest frame at or before each
    /// grid time, over the span where every stream has data.
    fn resample(&self, config: &DatasetConfig, name: &str) -> Result<Grid, ImportError> {
        let (joints, commands) = (&self.joints, &self.commands);
        let mut start = joints.t[0].max(commands.t[0]);
        let mut end = joints.t[joints.t.len() - 1].min(commands.t[commands.t.len() - 1]);
        for f in self.frames.values() {
            start = start.max(f.t[0]);
            end = end.min(f.t[f.t.len() - 1]);
        }
        if end <= start {
            return Err(ImportError::NoOverlap { bag: name.into() });
        }
        let steps = ((end - start) / config.dt_s).floor() as usize + 1;
        let mut grid = Grid { start, end, states: Vec::with_capacity(steps), actions: Vec::with_capacity(steps), images: BTreeMap::new() };
        for k in 0..steps {
            let t = start + k as f64 * config.dt_s;
            let state = interp(joints, t);
            let mut action = interp(commands, t);
            action.push(match &self.gripper {
                Some(g) => interp(g, t)[0],
                None => state[state.len() - 1],
            });
            grid.states.push(state);
            grid.actions.push(action);
            for (cam, f) in &self.frames {
                let i = f.t.partition_point(|&x| x <= t + STAMP_TOLERANCE_S).saturating_sub(1);
                grid.images.entry(cam.clone()).or_default().push(f.v[i].clone());
            }
        }
        Ok(grid)
    }

    /// Each stream's mean rate, by topic.
    fn rates_hz(&self, config: &DatasetConfig) -> BTreeMap<String, f64> {
        let mut rates = BTreeMap::from([
            (config.joint_states_topic.clone(), rate(&self.joints.t)),
            (config.command_topic.clone(), rate(&self.commands.t)),
        ]);
        for (cam, f) in &self.frames {
            rates.insert(config.cameras[cam].topic.clone(), rate(&f.t));
        }
        rates
    }
}

/// Imports every bag of a dataset config into the cache at `out`; annotations are checked first.
pub fn import_dataset(config_path: &Path, out: &Path) -> Result<Vec<EpisodeSummary>, ImportError> {
    let cfg_err = |reason: String| ImportError::Config { path: config_path.into(), reason };
    let text = std::fs::read_to_string(config_path).map_err(|e| cfg_err(e.to_string()))?;
    let config: DatasetConfig = serde_yaml::from_str(&text).map_err(|e| cfg_err(e.to_string()))?;
    if !(config.dt_s > 0.0 && config.dt_s.is_finite()) {
        return Err(cfg_err(format!("dt_s = {} must be a positive number of seconds", config.dt_s)));
    }
    let base = config_path.parent().unwrap_or(Path::new("."));
    let annotations_path = base.join(&config.annotations);
    let annotations = Annotations::from_yaml_file(&annotations_path)?;
    let names: Vec<String> =
        config.bags.iter().map(|b| b.file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or_default()).collect();
    // Names, spans and instructions now; each segment's end against its bag's length once the bag is read.
    let unbounded: BTreeMap<String, f64> = names.iter().map(|n| (n.clone(), f64::INFINITY)).collect();
    annotations.validate(&annotations_path, &unbounded)?;
    let write_err = |e: std::io::Error| ImportError::Write { path: out.into(), reason: e.to_string() };
    // Built beside `out` and swapped in when complete: a failed or interrupted import leaves the
    // previous cache as it was, never a mix of two.
    crate::util::durable::replace_dir(
        out,
        |fresh| {
            let mut writer = EpisodeWriter::new(fresh).map_err(write_err)?;
            let bar = indicatif::ProgressBar::new(config.bags.len() as u64);
            let mut summaries = Vec::new();
            for (bag, name) in config.bags.iter().zip(&names) {
                bar.set_message(name.clone());
                summaries.push(import_bag(&config, &base.join(bag), name, &annotations, &annotations_path, &mut writer)?);
                bar.inc(1);
            }
            bar.finish_and_clear();
            writer.finish().map_err(write_err)?;
            Ok(summaries)
        },
        write_err,
    )
}
