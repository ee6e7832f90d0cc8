//! `playfusion dataset import --lerobot DIR`: a LeRobotDataset (v3.0 or v2.1) into the same training
//! cache a rosbag2 import writes. Each episode becomes a recording; contiguous runs of one task (and
//! of one subtask) become annotated segments with the task string as the instruction, unless the
//! dataset carries playfusion's own segments table (`meta/playfusion_segments.parquet`, written by
//! `dataset export`), which is taken exactly. One episode is held in memory at a time, and each data
//! and video file is read front to back once.

use super::episodes::{self, EpisodeMeta};
use super::info::{Feature, Info, Version};
use super::mapping::{CameraFeature, LeRobotMapping, Selection};
use super::table::Table;
use super::video::VideoReader;
use crate::data::annotations::{Annotations, Segment};
use crate::data::cache::{CacheLayout, EpisodeWriter, SegmentSteps};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// playfusion's exact, possibly overlapping segments, beside LeRobot's per-frame tasks.
pub const SEGMENTS_PATH: &str = "meta/playfusion_segments.parquet";

#[derive(Debug, Clone, Serialize)]
pub struct LeRobotEpisodeSummary {
    pub episode: String,
    pub frames: usize,
    pub steps: usize,
    pub segments: usize,
    /// Frames whose task is one of the mapping's unlabelled tasks (no segment).
    pub unlabelled_frames: usize,
}

#[derive(Debug, Clone, Serialize)]
pub struct LeRobotImportSummary {
    pub codebase_version: String,
    pub fps: f64,
    pub dt_s: f64,
    pub cameras: BTreeMap<String, String>,
    pub episodes: Vec<LeRobotEpisodeSummary>,
}

/// Everything the import needs from the dataset's metadata, checked before anything is written.
struct Plan {
    info: Info,
    state: (String, Selection),
    action: (String, Selection),
    cameras: BTreeMap<String, CameraFeature>,
    stride: usize,
    layout: CacheLayout,
    tasks: BTreeMap<i64, String>,
    subtasks: Option<BTreeMap<i64, String>>,
    segments: Option<Table>,
    episodes: Vec<EpisodeMeta>,
    unlabelled: Vec<String>,
    /// Hindsight annotations by episode name (`episode_000003`): they replace the dataset's own
    /// labels for the episodes they name (`playfusion annotate` writes them).
    annotations: BTreeMap<String, Vec<Segment>>,
}

/// The cache's name for episode `index` (LeRobot's own file naming).
pub fn episode_name(index: i64) -> String {
    format!("episode_{index:06}")
}

fn plan(root: &Path, m: &LeRobotMapping, annotations: Option<&Path>) -> Result<Plan, String> {
    let (info, version) = Info::read(root).map_err(|e| e.to_string())?;
    let feature = |k: &str| -> Result<&Feature, String> { info.feature(k, root).map_err(|e| e.to_string()) };
    let (sf, af) = (feature(&m.state_feature)?, feature(&m.action_feature)?);
    let (ss, sa) = (m.select(&m.state_feature, sf)?, m.select(&m.action_feature, af)?);
    if ss.arm.len() != sa.arm.len() {
        return Err(format!("the state has {} arm entries and the action {}: they must name the same joints", ss.arm.len(), sa.arm.len()));
    }
    let cameras = m.cameras(&info, root)?;
    let dt_s = m.dt_s.unwrap_or(1.0 / info.fps);
    let ratio = dt_s * info.fps;
    if !(ratio.round() >= 1.0 && (ratio - ratio.round()).abs() < 1e-6) {
        return Err(format!(
            "{}: the dataset runs at {} fps, and dt_s = {dt_s} s is not a whole number of its frames: set dt_s in the mapping to a multiple of {:.6} s",
            Info::path(root).display(),
            info.fps,
            1.0 / info.fps
        ));
    }
    let layout = CacheLayout {
        dt_s,
        arm_joint_names: m.arm_names(sf, &ss),
        cameras: cameras.iter().map(|(k, c)| (k.clone(), [c.height, c.width])).collect(),
    };
    let segments_path = root.join(SEGMENTS_PATH);
    let segments = if segments_path.exists() { Some(Table::read(&segments_path, None)?) } else { None };
    let episodes = episodes::episodes(root, &info, version)?;
    for e in &episodes {
        let files = std::iter::once(&e.data_file)
            .chain(e.videos.iter().filter(|(k, _)| cameras.values().any(|c| &c.feature == *k)).map(|(_, v)| &v.file));
        if let Some(missing) = files.into_iter().find(|f| !f.exists()) {
            return Err(format!(
                "episode {}: {} does not exist; the dataset is incomplete (download it whole)",
                e.index,
                missing.display()
            ));
        }
    }
    let stride = ratio.round() as usize;
    let annotations = match annotations {
        Some(path) => by_episode(path, &episodes, stride, dt_s)?,
        None => BTreeMap::new(),
    };
    Ok(Plan {
        annotations,
        tasks: episodes::tasks(root, version)?,
        subtasks: if version == Version::V30 { episodes::subtasks(root)? } else { None },
        info,
        state: (m.state_feature.clone(), ss),
        action: (m.action_feature.clone(), sa),
        cameras,
        stride,
        layout,
        segments,
        episodes,
        unlabelled: m.unlabelled_tasks.clone(),
    })
}

/// The per-frame columns the import uses: a whole data file's, or one episode's picked out of them.
struct Columns {
    states: Vec<Vec<f64>>,
    actions: Vec<Vec<f64>>,
    timestamps: Vec<f64>,
    tasks: Vec<i64>,
    subtasks: Option<Vec<i64>>,
}

impl Columns {
    /// The rows `at`, in order.
    fn pick(&self, at: &[usize]) -> Self {
        Self {
            states: at.iter().map(|&r| self.states[r].clone()).collect(),
            actions: at.iter().map(|&r| self.actions[r].clone()).collect(),
            timestamps: at.iter().map(|&r| self.timestamps[r]).collect(),
            tasks: at.iter().map(|&r| self.tasks[r]).collect(),
            subtasks: self.subtasks.as_ref().map(|s| at.iter().map(|&r| s[r]).collect()),
        }
    }
}

/// One episode's rows out of its data file (a v3.0 file holds many episodes), cameras decoded.
struct Rows {
    cols: Columns,
    images: BTreeMap<String, Vec<Vec<u8>>>,
}

/// The data file being read, its columns converted once, kept while consecutive episodes come from it
/// (a file is at most LeRobot's data_files_size_in_mb, 100 MB by default).
struct DataFile {
    path: PathBuf,
    episode_of_row: Vec<i64>,
    cols: Columns,
    /// Image feature -> each row's encoded bytes.
    images: BTreeMap<String, Vec<Vec<u8>>>,
}

impl Plan {
    fn read_data_file(&self, path: &std::path::Path) -> Result<DataFile, String> {
        let mut cols = vec![self.state.0.as_str(), self.action.0.as_str(), "timestamp", "episode_index", "task_index"];
        let has_subtasks = self.subtasks.is_some() && self.info.features.contains_key("subtask_index");
        if has_subtasks {
            cols.push("subtask_index");
        }
        let image_features: Vec<&String> =
            self.cameras.values().map(|c| &c.feature).filter(|f| self.info.features[*f].dtype == "image").collect();
        cols.extend(image_features.iter().map(|s| s.as_str()));
        let t = Table::read(path, Some(&cols))?;
        let mut images = BTreeMap::new();
        for f in image_features {
            images.insert(f.clone(), t.image_bytes(f)?);
        }
        // Every row as wide as info.json says, before any entry is picked out of it.
        let vectors = |key: &str, sel: &Selection| -> Result<Vec<Vec<f64>>, String> {
            let width = self.info.features[key].shape.iter().product::<usize>();
            let rows = t.vectors(key)?;
            if let Some(r) = rows.iter().position(|v| v.len() != width) {
                return Err(format!(
                    "{} row {r}: '{key}' has {} values, but meta/info.json gives it {width}",
                    path.display(),
                    rows[r].len()
                ));
            }
            Ok(rows.iter().map(|v| sel.apply(v)).collect())
        };
        Ok(DataFile {
            path: path.into(),
            episode_of_row: t.ints("episode_index")?,
            cols: Columns {
                states: vectors(&self.state.0, &self.state.1)?,
                actions: vectors(&self.action.0, &self.action.1)?,
                timestamps: t.floats("timestamp")?,
                tasks: t.ints("task_index")?,
                subtasks: if has_subtasks { Some(t.ints("subtask_index")?) } else { None },
            },
            images,
        })
    }

    fn rows(&self, e: &EpisodeMeta, file: &mut Option<DataFile>) -> Result<Rows, String> {
        if file.as_ref().is_none_or(|f| f.path != e.data_file) {
            *file = Some(self.read_data_file(&e.data_file)?);
        }
        let f = file.as_ref().expect("read above");
        let at: Vec<usize> = (0..f.episode_of_row.len()).filter(|&r| f.episode_of_row[r] == e.index).collect();
        let where_ = format!("{} episode {}", f.path.display(), e.index);
        if at.len() != e.length {
            return Err(format!("{where_}: {} rows, but the episodes metadata says {}", at.len(), e.length));
        }
        let cols = f.cols.pick(&at);
        let timestamps = &cols.timestamps;
        if let Some(k) = timestamps.windows(2).position(|w| w[1] <= w[0]) {
            return Err(format!(
                "{where_}: timestamps go from {:.4} s (frame {k}) to {:.4} s (frame {}): they must increase; re-record or repair the episode",
                timestamps[k],
                timestamps[k + 1],
                k + 1
            ));
        }
        if let Some((k, t)) = cols.tasks.iter().enumerate().find(|(_, t)| !self.tasks.contains_key(t)) {
            return Err(format!(
                "{where_} frame {k}: task_index {t} has no task in meta/tasks ({} tasks); the tasks table is incomplete",
                self.tasks.len()
            ));
        }
        let mut images = BTreeMap::new();
        for (name, cam) in &self.cameras {
            if let Some(bytes) = f.images.get(&cam.feature) {
                let frames = at
                    .iter()
                    .enumerate()
                    .map(|(k, &r)| decode_image(&bytes[r], cam).map_err(|x| format!("{where_} frame {k} {}: {x}", cam.feature)))
                    .collect::<Result<Vec<_>, _>>()?;
                images.insert(name.clone(), frames);
            }
        }
        Ok(Rows { cols, images })
    }
}

fn decode_image(bytes: &[u8], cam: &CameraFeature) -> Result<Vec<u8>, String> {
    let img = image::load_from_memory(bytes).map_err(|e| format!("image does not decode: {e}"))?.to_rgb8();
    Ok(resize(img, cam))
}

/// The model's size, resized as the rosbag2 import does (triangle filter); untouched at that size.
fn resize(img: image::RgbImage, cam: &CameraFeature) -> Vec<u8> {
    if img.dimensions() == (cam.width, cam.height) {
        return img.into_raw();
    }
    image::imageops::resize(&img, cam.width, cam.height, image::imageops::FilterType::Triangle).into_raw()
}

/// Each video camera's file being decoded, kept open while consecutive episodes come from it.
#[derive(Default)]
struct Videos {
    open: BTreeMap<String, (PathBuf, VideoReader)>,
}

impl Videos {
    /// The frames of `e` at `from_s + timestamps[k]`, each the decoded frame nearest that time (within
    /// a quarter frame).
    fn frames(&mut self, e: &EpisodeMeta, key: &str, cam: &CameraFeature, timestamps: &[f64], fps: f64) -> Result<Vec<Vec<u8>>, String> {
        let span = &e.videos[key];
        let reopen = self.open.get(key).is_none_or(|(p, _)| p != &span.file);
        if reopen {
            self.open.insert(key.into(), (span.file.clone(), VideoReader::open(&span.file)?));
        }
        let (path, reader) = self.open.get_mut(key).expect("opened above");
        let tol = 0.25 / fps;
        let mut out = Vec::with_capacity(timestamps.len());
        for (k, &t) in timestamps.iter().enumerate() {
            let want = span.from_s + t;
            loop {
                let Some((at, rgb)) = reader.next_frame()? else {
                    return Err(format!(
                        "{} (episode {}, {key}): the video ends before frame {k} at {want:.3} s; it has fewer frames than the data ({}): re-encode or drop the episode",
                        path.display(),
                        e.index,
                        timestamps.len()
                    ));
                };
                if at < want - tol {
                    continue;
                }
                if at > want + tol {
                    return Err(format!(
                        "{} (episode {}, {key}): no frame at {want:.3} s (frame {k}); the next is at {at:.3} s: the video and the data disagree",
                        path.display(),
                        e.index
                    ));
                }
                let img = image::RgbImage::from_raw(reader.width, reader.height, rgb).ok_or("decoded frame of the wrong size")?;
                out.push(resize(img, cam));
                break;
            }
        }
        Ok(out)
    }
}

/// Runs of equal labels as inclusive (start, end, label) frame spans, skipping the unlabelled ones.
fn runs(labels: &[i64], names: &BTreeMap<i64, String>, unlabelled: &[String]) -> Vec<(usize, usize, String)> {
    let mut out = Vec::new();
    let mut start = 0;
    for k in 1..=labels.len() {
        if k == labels.len() || labels[k] != labels[start] {
            if let Some(text) = names.get(&labels[start]).filter(|t| !unlabelled.contains(t) && !t.trim().is_empty()) {
                out.push((start, k - 1, text.clone()));
            }
            start = k;
        }
    }
    out
}

impl Plan {
    /// Segments of one episode, in frames: playfusion's own table when present, else task and subtask runs.
    fn frame_segments(&self, e: &EpisodeMeta, rows: &Rows) -> Result<Vec<(usize, usize, String)>, String> {
        if let Some(t) = &self.segments {
            let (ep, from, to, text) = (t.ints("episode_index")?, t.ints("from_frame")?, t.ints("to_frame")?, t.strings("instruction")?);
            return Ok((0..t.rows)
                .filter(|&r| ep[r] == e.index)
                .map(|r| (from[r].max(0) as usize, (to[r].max(0) as usize).min(e.length.saturating_sub(1)), text[r].clone()))
                .collect());
        }
        let mut segs = runs(&rows.cols.tasks, &self.tasks, &self.unlabelled);
        if let (Some(sub), Some(names)) = (&rows.cols.subtasks, &self.subtasks) {
            for s in runs(sub, names, &self.unlabelled) {
                if !segs.contains(&s) {
                    segs.push(s);
                }
            }
        }
        Ok(segs)
    }

    fn episode(
        &self,
        e: &EpisodeMeta,
        file: &mut Option<DataFile>,
        videos: &mut Videos,
        writer: &mut EpisodeWriter,
    ) -> Result<LeRobotEpisodeSummary, String> {
        let mut rows = self.rows(e, file)?;
        for (name, cam) in &self.cameras {
            if self.info.features[&cam.feature].dtype == "video" {
                let frames = videos.frames(e, &cam.feature, cam, &rows.cols.timestamps, self.info.fps)?;
                rows.images.insert(name.clone(), frames);
            }
        }
        let keep: Vec<usize> = (0..rows.cols.states.len()).step_by(self.stride).collect();
        let every = |v: &Vec<Vec<f64>>| keep.iter().map(|&k| v[k].clone()).collect::<Vec<_>>();
        let images: BTreeMap<String, Vec<Vec<u8>>> =
            rows.images.iter().map(|(k, v)| (k.clone(), keep.iter().map(|&i| v[i].clone()).collect())).collect();
        let steps = keep.len();
        let to_step = |frame: usize| (frame / self.stride).min(steps.saturating_sub(1));
        let name = episode_name(e.index);
        let segments: Vec<SegmentSteps> = match self.annotations.get(&name) {
            Some(annotated) => {
                let grid = |t: f64| ((t / self.layout.dt_s).round() as usize).min(steps.saturating_sub(1));
                annotated
                    .iter()
                    .map(|s| SegmentSteps { start: grid(s.start), end: grid(s.end), instruction: s.instruction.clone() })
                    .collect()
            }
            None => self
                .frame_segments(e, &rows)?
                .into_iter()
                .map(|(a, b, instruction)| SegmentSteps { start: to_step(a), end: to_step(b), instruction })
                .collect(),
        };
        let unlabelled_frames = rows.cols.tasks.iter().filter(|t| self.tasks.get(t).is_some_and(|s| self.unlabelled.contains(s))).count();
        let t0 = rows.cols.timestamps.first().copied().unwrap_or(0.0);
        writer.write(&name, &self.layout, &every(&rows.cols.states), &every(&rows.cols.actions), &images, &segments, t0)?;
        Ok(LeRobotEpisodeSummary { episode: name, frames: rows.cols.states.len(), steps, segments: segments.len(), unlabelled_frames })
    }
}

/// The annotations file's segments by episode, checked against the episodes' lengths on the policy
/// grid (step k at k * dt_s, as `playfusion annotate` shows them); a name not in the dataset is an error.
fn by_episode(path: &Path, episodes: &[EpisodeMeta], stride: usize, dt_s: f64) -> Result<BTreeMap<String, Vec<Segment>>, String> {
    let a = Annotations::from_yaml_file(path).map_err(|e| e.to_string())?;
    let durations: BTreeMap<String, f64> =
        episodes.iter().map(|e| (episode_name(e.index), e.length.div_ceil(stride).saturating_sub(1) as f64 * dt_s)).collect();
    a.validate(path, &durations).map_err(|e| e.to_string())?;
    let mut out: BTreeMap<String, Vec<Segment>> = BTreeMap::new();
    for s in a.segments {
        out.entry(s.bag.clone()).or_default().push(s);
    }
    Ok(out)
}

/// Imports the LeRobotDataset at `root` into the cache at `out`, replacing it only when complete.
/// With `annotations`, their segments replace the dataset's labels for the episodes they name.
pub fn import_lerobot(
    root: &Path,
    mapping: &LeRobotMapping,
    annotations: Option<&Path>,
    out: &Path,
) -> Result<LeRobotImportSummary, String> {
    let p = plan(root, mapping, annotations)?;
    let io = |e: std::io::Error| format!("writing the cache {}: {e}", out.display());
    let episodes = crate::util::durable::replace_dir(
        out,
        |fresh| {
            let mut writer = EpisodeWriter::new(fresh).map_err(io)?;
            let bar = indicatif::ProgressBar::new(p.episodes.len() as u64);
            let (mut file, mut videos, mut out) = (None, Videos::default(), Vec::new());
            for e in &p.episodes {
                out.push(p.episode(e, &mut file, &mut videos, &mut writer)?);
                bar.inc(1);
            }
            bar.finish_and_clear();
            writer.finish().map_err(io)?;
            Ok(out)
        },
        io,
    )?;
    Ok(LeRobotImportSummary {
        codebase_version: p.info.codebase_version.clone(),
        fps: p.info.fps,
        dt_s: p.layout.dt_s,
        cameras: p.cameras.iter().map(|(k, c)| (k.clone(), c.feature.clone())).collect(),
        episodes,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_follow_the_labels_and_skip_unlabelled_play() {
        let names = BTreeMap::from([(0, "play".to_string()), (1, "open the microwave".to_string()), (2, "move the kettle".to_string())]);
        let r = runs(&[0, 0, 1, 1, 1, 0, 2, 2, 1], &names, &["play".to_string()]);
        assert_eq!(r, vec![(2, 4, "open the microwave".into()), (6, 7, "move the kettle".into()), (8, 8, "open the microwave".into())]);
        assert_eq!(runs(&[0, 0], &names, &[]).len(), 1, "play is a task unless the mapping says otherwise");
    }
}
