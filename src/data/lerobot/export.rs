//! `playfusion dataset export --lerobot OUT`: rosbag2 play and its hindsight annotations (the input
//! `dataset import` takes) as a LeRobotDataset v3.0 that LeRobot's own `LeRobotDataset` loads and
//! trains on. The bags are first aligned and resampled exactly as for training (into a scratch cache),
//! so the export holds what the policy learns from: states and actions as float32, each camera as an
//! MP4 (H.264 or AV1, frame k of an episode at k / fps), per-frame tasks, stats, episodes metadata,
//! and playfusion's exact segments in `meta/playfusion_segments.parquet`.

use super::export_tables::{
    camera_key, features, write_episodes, write_segments, write_tasks, DataRows, EpisodeRows, SegmentRows, ACTION, EPISODES_PER_FILE, STATE,
};
use super::info::{fill, Feature, Info};
use super::stats::{vector_stats, ImageStats};
use super::video::{VideoCodec, VideoWriter};
use crate::data::cache::{DatasetIndex, Episode, SegmentSteps};
use serde::Serialize;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::Path;

/// How the export encodes and labels.
#[derive(Debug, Clone)]
pub struct ExportOptions {
    pub codec: VideoCodec,
    /// x264 / SVT-AV1 constant rate factor: lower is closer to the frames, larger files.
    pub crf: u32,
    /// The task of frames no segment covers (LeRobot gives every frame a task).
    pub unlabelled_task: String,
    pub robot_type: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct ExportSummary {
    pub episodes: usize,
    pub frames: usize,
    pub tasks: usize,
    pub fps: u32,
    pub video_bytes: u64,
}

/// Each frame's task: the shortest segment covering it (a single step inside a compound), else none.
fn frame_tasks(steps: usize, segments: &[SegmentSteps]) -> Vec<Option<&str>> {
    (0..steps)
        .map(|k| segments.iter().filter(|s| s.start <= k && k <= s.end).min_by_key(|s| s.end - s.start).map(|s| s.instruction.as_str()))
        .collect()
}

/// The export in progress: what has been written and what the metadata will say.
struct Exporter<'a> {
    out: &'a Path,
    index: DatasetIndex,
    o: &'a ExportOptions,
    fps: u32,
    feats: BTreeMap<String, Feature>,
    tasks: Vec<String>,
    states_all: Vec<Vec<f64>>,
    actions_all: Vec<Vec<f64>>,
    cam_stats: BTreeMap<String, ImageStats>,
    eps: EpisodeRows,
    segs: SegmentRows,
    data: DataRows,
    writers: BTreeMap<String, (VideoWriter, std::path::PathBuf)>,
    video_bytes: u64,
    /// Frames written so far: in the dataset, and in the current data and video files.
    global: i64,
    in_file: i64,
}

impl<'a> Exporter<'a> {
    fn new(cache: &Path, out: &'a Path, o: &'a ExportOptions) -> Result<Self, String> {
        let index = DatasetIndex::open(cache).map_err(|e| format!("{}: {e}", cache.display()))?;
        let fps_f = 1.0 / index.dt_s;
        if (fps_f - fps_f.round()).abs() > 1e-6 {
            return Err(format!("dt_s = {} s is {fps_f:.4} frames a second; LeRobot needs a whole fps: use a dt_s of 1/n s", index.dt_s));
        }
        let fps = fps_f.round() as u32;
        Ok(Self {
            out,
            feats: features(&index, fps, o.codec),
            cam_stats: index.cameras.keys().map(|c| (c.clone(), ImageStats::default())).collect(),
            index,
            o,
            fps,
            tasks: Vec::new(),
            states_all: Vec::new(),
            actions_all: Vec::new(),
            eps: EpisodeRows::default(),
            segs: SegmentRows::default(),
            data: DataRows::default(),
            writers: BTreeMap::new(),
            video_bytes: 0,
            global: 0,
            in_file: 0,
        })
    }

    fn task_index(&mut self, t: &str) -> i64 {
        let i = self.tasks.iter().position(|x| x == t).unwrap_or_else(|| {
            self.tasks.push(t.to_string());
            self.tasks.len() - 1
        });
        i as i64
    }

    /// Closes the data and video files of the episodes before `e`.
    fn roll(&mut self, e: usize) -> Result<(), String> {
        self.data.flush(self.out, &self.index, chunk_file_of(e.saturating_sub(1)), &self.feats)?;
        self.video_bytes += finish_videos(std::mem::take(&mut self.writers))?;
        self.in_file = 0;
        Ok(())
    }

    /// Rows of episode `e`; returns the tasks it uses.
    fn rows(&mut self, e: usize, ep: &Episode) -> Vec<String> {
        let labels = frame_tasks(ep.index.steps, &ep.index.segments);
        let mut here: Vec<String> = Vec::new();
        for (k, label) in labels.iter().enumerate() {
            let t = label.unwrap_or(&self.o.unlabelled_task).to_string();
            let ti = self.task_index(&t);
            if !here.contains(&t) {
                here.push(t);
            }
            let (s, a) = (ep.state(k), ep.action(k));
            self.states_all.push(s.iter().map(|&x| f64::from(x)).collect());
            self.actions_all.push(a.iter().map(|&x| f64::from(x)).collect());
            self.data.push(s, a, k, e, self.global + k as i64, ti, self.fps);
        }
        here
    }

    /// Every camera's frames of one episode, appended to the camera's current MP4.
    fn frames(&mut self, ep: &Episode, (chunk, file): (usize, usize)) -> Result<(), String> {
        for (cam, [h, w]) in &self.index.cameras {
            if !self.writers.contains_key(cam) {
                let rel = fill(
                    "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
                    &[("video_key", &camera_key(cam))],
                    &[("chunk_index", chunk), ("file_index", file)],
                );
                let path = self.out.join(rel);
                std::fs::create_dir_all(path.parent().expect("has a folder")).map_err(|x| x.to_string())?;
                let writer = VideoWriter::create(&path, self.o.codec, *w, *h, self.fps as i32, self.o.crf)?;
                self.writers.insert(cam.clone(), (writer, path));
            }
            let (writer, _) = self.writers.get_mut(cam).expect("created above");
            let stats = self.cam_stats.get_mut(cam).expect("every camera");
            for k in 0..ep.index.steps {
                let px = ep.image(cam, k, (*h * *w * 3) as usize);
                stats.add(px);
                writer.push(px)?;
            }
        }
        Ok(())
    }

    fn episode(&mut self, cache: &Path, e: usize, name: &str) -> Result<(), String> {
        if e.is_multiple_of(EPISODES_PER_FILE) && e > 0 {
            self.roll(e)?;
        }
        let ep = Episode::open(&self.index, cache, name).map_err(|x| format!("{}: {x}", cache.join(name).display()))?;
        let n = ep.index.steps as i64;
        let tasks = self.rows(e, &ep);
        self.frames(&ep, chunk_file_of(e))?;
        self.segs.push(e, &ep.index.segments);
        let fps = f64::from(self.fps);
        self.eps.push(
            e,
            tasks,
            n,
            chunk_file_of(e),
            (self.global, self.global + n),
            (self.in_file as f64 / fps, (self.in_file + n) as f64 / fps),
        );
        self.in_file += n;
        self.global += n;
        Ok(())
    }

    fn stats(&self) -> Value {
        let mut stats = serde_json::Map::new();
        stats.insert(STATE.into(), vector_stats(&self.states_all));
        stats.insert(ACTION.into(), vector_stats(&self.actions_all));
        for (cam, s) in &self.cam_stats {
            stats.insert(camera_key(cam), s.to_json());
        }
        for (key, col) in &self.data.all {
            stats.insert(key.to_string(), vector_stats(&col.iter().map(|&x| vec![x]).collect::<Vec<_>>()));
        }
        Value::Object(stats)
    }

    fn finish(mut self) -> Result<ExportSummary, String> {
        self.roll(self.index.episodes.len())?;
        let out = self.out;
        write_episodes(out, &self.eps, self.index.cameras.keys())?;
        write_tasks(out, &self.tasks)?;
        write_segments(out, &self.segs)?;
        let stats = serde_json::to_string_pretty(&self.stats()).expect("plain data");
        crate::util::durable::write(&out.join("meta/stats.json"), stats).map_err(|e| e.to_string())?;
        let episodes = self.index.episodes.len();
        let info = Info {
            codebase_version: "v3.0".into(),
            robot_type: Some(self.o.robot_type.clone()),
            total_episodes: episodes,
            total_frames: self.global as usize,
            total_tasks: self.tasks.len(),
            chunks_size: 1000,
            data_files_size_in_mb: Some(100),
            video_files_size_in_mb: Some(200),
            fps: f64::from(self.fps),
            splits: BTreeMap::from([("train".into(), format!("0:{episodes}"))]),
            data_path: "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet".into(),
            video_path: (!self.index.cameras.is_empty())
                .then(|| "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4".into()),
            features: self.feats.clone(),
        };
        let mut info_json = serde_json::to_value(&info).expect("plain data");
        info_json["fps"] = json!(self.fps); // LeRobot's fps is an integer
        std::fs::write(Info::path(out), serde_json::to_string_pretty(&info_json).expect("plain data")).map_err(|e| e.to_string())?;
        Ok(ExportSummary { episodes, frames: self.global as usize, tasks: self.tasks.len(), fps: self.fps, video_bytes: self.video_bytes })
    }
}

/// Writes the cache at `cache` as a LeRobotDataset v3.0 into `out` (a fresh folder).
pub fn write_lerobot(cache: &Path, out: &Path, o: &ExportOptions) -> Result<ExportSummary, String> {
    let mut x = Exporter::new(cache, out, o)?;
    let names = x.index.episodes.clone();
    let bar = indicatif::ProgressBar::new(names.len() as u64);
    for (e, name) in names.iter().enumerate() {
        x.episode(cache, e, name)?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    x.finish()
}

fn chunk_file_of(episode: usize) -> (usize, usize) {
    ((episode / EPISODES_PER_FILE) / 1000, (episode / EPISODES_PER_FILE) % 1000)
}

fn finish_videos(writers: BTreeMap<String, (VideoWriter, std::path::PathBuf)>) -> Result<u64, String> {
    let mut bytes = 0;
    for (_, (w, path)) in writers {
        w.finish()?;
        bytes += std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    }
    Ok(bytes)
}

/// Imports the rosbag2 dataset of `config` into a scratch cache and writes it as a LeRobotDataset at
/// `out`, which is replaced only when the export is complete.
pub fn export_lerobot(config: &Path, out: &Path, o: &ExportOptions) -> Result<ExportSummary, String> {
    let scratch = crate::util::durable::sibling(out, "cache");
    let _ = std::fs::remove_dir_all(&scratch);
    crate::data::import::import_dataset(config, &scratch).map_err(|e| e.to_string())?;
    let io = |e: std::io::Error| format!("writing {}: {e}", out.display());
    let result = crate::util::durable::replace_dir(out, |fresh| write_lerobot(&scratch, fresh, o), io);
    let _ = std::fs::remove_dir_all(&scratch);
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_takes_the_innermost_segment_and_uncovered_frames_none() {
        let seg = |start, end, i: &str| SegmentSteps { start, end, instruction: i.into() };
        let segs =
            [seg(2, 9, "open the microwave and then move the kettle"), seg(2, 5, "open the microwave"), seg(6, 9, "move the kettle")];
        let t = frame_tasks(11, &segs);
        assert_eq!(t[0], None);
        assert_eq!(t[3], Some("open the microwave"));
        assert_eq!(t[7], Some("move the kettle"));
        assert_eq!(t[10], None);
    }
}
