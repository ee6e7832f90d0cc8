//! The tables of a LeRobotDataset v3.0 export: `info.json`'s features, the data rows, the episodes,
//! tasks and segments tables, with the schema notes (Hugging Face's `huggingface`, pandas' `pandas`)
//! that LeRobot's loaders read.

use super::import::SEGMENTS_PATH;
use super::info::{fill, Feature};
use super::table;
use super::video::VideoCodec;
use crate::data::cache::{DatasetIndex, SegmentSteps};
use arrow_array::builder::{ListBuilder, StringBuilder};
use arrow_array::{ArrayRef, FixedSizeListArray, Float32Array, Float64Array, Int64Array, RecordBatch, StringArray};
use arrow_schema::{DataType, Field};
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Arc;

pub(super) const EPISODES_PER_FILE: usize = 1000;
pub(super) const STATE: &str = "observation.state";
pub(super) const ACTION: &str = "action";

pub(super) fn camera_key(cam: &str) -> String {
    format!("observation.images.{cam}")
}

fn vector_column(rows: &[Vec<f32>], dim: usize) -> Result<ArrayRef, String> {
    let values: Vec<f32> = rows.iter().flatten().copied().collect();
    let field = Arc::new(Field::new("element", DataType::Float32, true));
    FixedSizeListArray::try_new(field, dim as i32, Arc::new(Float32Array::from(values)), None)
        .map(|a| Arc::new(a) as ArrayRef)
        .map_err(|e| e.to_string())
}

fn batch(columns: Vec<(&str, ArrayRef)>) -> Result<RecordBatch, String> {
    RecordBatch::try_from_iter(columns.into_iter().map(|(n, c)| (n.to_string(), c))).map_err(|e| e.to_string())
}

fn ints(v: impl IntoIterator<Item = i64>) -> ArrayRef {
    Arc::new(Int64Array::from_iter_values(v))
}

/// The `features` of info.json for a cache of these dimensions and cameras.
pub(super) fn features(index: &DatasetIndex, fps: u32, codec: VideoCodec) -> BTreeMap<String, Feature> {
    let mut names: Vec<String> = index.arm_joint_names.clone();
    names.push("gripper_width".into());
    let vector = |dim: usize| Feature {
        dtype: "float32".into(),
        shape: vec![dim],
        names: if dim == names.len() { json!(names) } else { Value::Null },
        info: None,
    };
    let scalar = |dtype: &str| Feature { dtype: dtype.into(), shape: vec![1], names: Value::Null, info: None };
    let mut f = BTreeMap::from([
        (STATE.to_string(), vector(index.state_dim)),
        (ACTION.to_string(), vector(index.action_dim)),
        ("timestamp".into(), scalar("float32")),
        ("frame_index".into(), scalar("int64")),
        ("episode_index".into(), scalar("int64")),
        ("index".into(), scalar("int64")),
        ("task_index".into(), scalar("int64")),
    ]);
    for (cam, [h, w]) in &index.cameras {
        let info = json!({"video.height": h, "video.width": w, "video.codec": codec.lerobot_name(), "video.pix_fmt": "yuv420p",
            "video.is_depth_map": false, "video.fps": fps, "video.channels": 3, "has_audio": false});
        f.insert(
            camera_key(cam),
            Feature {
                dtype: "video".into(),
                shape: vec![*h as usize, *w as usize, 3],
                names: json!(["height", "width", "channels"]),
                info: Some(info),
            },
        );
    }
    f
}

/// Hugging Face datasets' schema note for the data files (the `huggingface` parquet metadata).
fn hf_metadata(features: &BTreeMap<String, Feature>) -> String {
    let mut out = serde_json::Map::new();
    for (k, f) in features.iter().filter(|(_, f)| f.dtype != "video") {
        let value = json!({"dtype": f.dtype, "_type": "Value"});
        out.insert(k.clone(), if f.shape == [1] { value } else { json!({"feature": value, "length": f.shape[0], "_type": "List"}) });
    }
    json!({"info": {"features": out}}).to_string()
}

/// pandas' note that the task strings are the frame's index (LeRobot looks tasks up by it).
fn pandas_tasks_metadata() -> String {
    json!({"index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": null, "field_name": null, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64", "metadata": null},
            {"name": null, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object", "metadata": null}],
        "attributes": {}, "creator": {"library": "playfusion", "version": env!("CARGO_PKG_VERSION")}, "pandas_version": "2.2.0"})
    .to_string()
}

/// Rows of the episodes table, column by column.
#[derive(Default)]
pub(super) struct EpisodeRows {
    index: Vec<i64>,
    tasks: Vec<Vec<String>>,
    length: Vec<i64>,
    chunk: Vec<i64>,
    file: Vec<i64>,
    from: Vec<i64>,
    to: Vec<i64>,
    video_from: Vec<f64>,
    video_to: Vec<f64>,
}

impl EpisodeRows {
    /// One episode: its tasks, length, data file, rows [from, to) and video span [from_s, to_s).
    pub(super) fn push(
        &mut self,
        e: usize,
        tasks: Vec<String>,
        n: i64,
        (chunk, file): (usize, usize),
        rows: (i64, i64),
        video: (f64, f64),
    ) {
        self.index.push(e as i64);
        self.tasks.push(tasks);
        self.length.push(n);
        self.chunk.push(chunk as i64);
        self.file.push(file as i64);
        self.from.push(rows.0);
        self.to.push(rows.1);
        self.video_from.push(video.0);
        self.video_to.push(video.1);
    }
}

/// playfusion's segments, exactly (meta/playfusion_segments.parquet).
#[derive(Default)]
pub(super) struct SegmentRows {
    episode: Vec<i64>,
    from: Vec<i64>,
    to: Vec<i64>,
    text: Vec<String>,
}

impl SegmentRows {
    pub(super) fn push(&mut self, e: usize, segments: &[SegmentSteps]) {
        for s in segments {
            self.episode.push(e as i64);
            self.from.push(s.start as i64);
            self.to.push(s.end as i64);
            self.text.push(s.instruction.clone());
        }
    }
}

/// The data rows of the file being filled.
#[derive(Default)]
pub(super) struct DataRows {
    states: Vec<Vec<f32>>,
    actions: Vec<Vec<f32>>,
    timestamp: Vec<f32>,
    frame_index: Vec<i64>,
    episode_index: Vec<i64>,
    index: Vec<i64>,
    task_index: Vec<i64>,
    /// Every file's integer columns, for stats.json.
    pub(super) all: BTreeMap<&'static str, Vec<f64>>,
}

impl DataRows {
    #[allow(clippy::too_many_arguments)]
    pub(super) fn push(&mut self, s: Vec<f32>, a: Vec<f32>, k: usize, e: usize, global: i64, task: i64, fps: u32) {
        let t = (k as f64 / f64::from(fps)) as f32;
        self.states.push(s);
        self.actions.push(a);
        self.timestamp.push(t);
        self.frame_index.push(k as i64);
        self.episode_index.push(e as i64);
        self.index.push(global);
        self.task_index.push(task);
        for (key, v) in [
            ("timestamp", f64::from(t)),
            ("frame_index", k as f64),
            ("episode_index", e as f64),
            ("index", global as f64),
            ("task_index", task as f64),
        ] {
            self.all.entry(key).or_default().push(v);
        }
    }

    pub(super) fn flush(
        &mut self,
        out: &Path,
        index: &DatasetIndex,
        (chunk, file): (usize, usize),
        feats: &BTreeMap<String, Feature>,
    ) -> Result<(), String> {
        if self.states.is_empty() {
            return Ok(());
        }
        let b = batch(vec![
            (STATE, vector_column(&self.states, index.state_dim)?),
            (ACTION, vector_column(&self.actions, index.action_dim)?),
            ("timestamp", Arc::new(Float32Array::from(std::mem::take(&mut self.timestamp)))),
            ("frame_index", ints(std::mem::take(&mut self.frame_index))),
            ("episode_index", ints(std::mem::take(&mut self.episode_index))),
            ("index", ints(std::mem::take(&mut self.index))),
            ("task_index", ints(std::mem::take(&mut self.task_index))),
        ])?;
        self.states.clear();
        self.actions.clear();
        let rel = fill("data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet", &[], &[("chunk_index", chunk), ("file_index", file)]);
        table::write(&out.join(rel), b, &[("huggingface", hf_metadata(feats))])
    }
}

pub(super) fn write_episodes<'a>(out: &Path, e: &EpisodeRows, cameras: impl Iterator<Item = &'a String>) -> Result<(), String> {
    let mut tasks = ListBuilder::new(StringBuilder::new());
    for t in &e.tasks {
        for s in t {
            tasks.values().append_value(s);
        }
        tasks.append(true);
    }
    let zeros = || ints(e.index.iter().map(|_| 0));
    let mut cols: Vec<(String, ArrayRef)> = vec![
        ("episode_index".into(), ints(e.index.clone())),
        ("tasks".into(), Arc::new(tasks.finish())),
        ("length".into(), ints(e.length.clone())),
        ("data/chunk_index".into(), ints(e.chunk.clone())),
        ("data/file_index".into(), ints(e.file.clone())),
        ("dataset_from_index".into(), ints(e.from.clone())),
        ("dataset_to_index".into(), ints(e.to.clone())),
    ];
    for cam in cameras {
        let k = camera_key(cam);
        cols.push((format!("videos/{k}/chunk_index"), ints(e.chunk.clone())));
        cols.push((format!("videos/{k}/file_index"), ints(e.file.clone())));
        cols.push((format!("videos/{k}/from_timestamp"), Arc::new(Float64Array::from(e.video_from.clone()))));
        cols.push((format!("videos/{k}/to_timestamp"), Arc::new(Float64Array::from(e.video_to.clone()))));
    }
    cols.push(("meta/episodes/chunk_index".into(), zeros()));
    cols.push(("meta/episodes/file_index".into(), zeros()));
    let b = RecordBatch::try_from_iter(cols).map_err(|x| x.to_string())?;
    table::write(&out.join("meta/episodes/chunk-000/file-000.parquet"), b, &[])
}

pub(super) fn write_tasks(out: &Path, tasks: &[String]) -> Result<(), String> {
    let b =
        batch(vec![("task_index", ints(0..tasks.len() as i64)), ("__index_level_0__", Arc::new(StringArray::from_iter_values(tasks)))])?;
    table::write(&out.join("meta/tasks.parquet"), b, &[("pandas", pandas_tasks_metadata())])
}

pub(super) fn write_segments(out: &Path, s: &SegmentRows) -> Result<(), String> {
    let b = batch(vec![
        ("episode_index", ints(s.episode.clone())),
        ("from_frame", ints(s.from.clone())),
        ("to_frame", ints(s.to.clone())),
        ("instruction", Arc::new(StringArray::from_iter_values(&s.text))),
    ])?;
    table::write(&out.join(SEGMENTS_PATH), b, &[])
}
