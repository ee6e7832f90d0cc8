//! Where each episode of a LeRobotDataset lives (its rows' data file, and each video's file and start
//! time), and the task (and subtask) strings frames point at. v3.0 reads `meta/episodes/*/*.parquet`
//! and `meta/tasks.parquet`; v2.1 reads `meta/episodes.jsonl` and `meta/tasks.jsonl`, one data and one
//! video file per episode.

use super::info::{fill, Info, Version};
use super::table::Table;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, PartialEq)]
pub struct VideoSpan {
    pub file: PathBuf,
    /// Time in the file of the episode's frame 0, s.
    pub from_s: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeMeta {
    pub index: i64,
    pub length: usize,
    pub data_file: PathBuf,
    /// Video camera key -> its file and start time.
    pub videos: BTreeMap<String, VideoSpan>,
}

/// Every episode, in data-file order (so each data and video file is read front to back once).
pub fn episodes(root: &Path, info: &Info, version: Version) -> Result<Vec<EpisodeMeta>, String> {
    let video_keys: Vec<&String> = info.features.iter().filter(|(_, f)| f.dtype == "video").map(|(k, _)| k).collect();
    let mut out = match version {
        Version::V30 => v30(root, info, &video_keys)?,
        Version::V21 => v21(root, info, &video_keys)?,
    };
    out.sort_by(|a, b| (a.data_file.as_path(), a.index).cmp(&(b.data_file.as_path(), b.index)));
    if out.len() != info.total_episodes {
        return Err(format!(
            "{}: total_episodes is {}, but the episodes metadata lists {}; the dataset is incomplete",
            Info::path(root).display(),
            info.total_episodes,
            out.len()
        ));
    }
    Ok(out)
}

/// One video key's chunk_index, file_index and from_timestamp columns of the episodes table.
type VideoColumns = (Vec<i64>, Vec<i64>, Vec<f64>);

fn v30(root: &Path, info: &Info, video_keys: &[&String]) -> Result<Vec<EpisodeMeta>, String> {
    let mut files: Vec<PathBuf> = Vec::new();
    let dir = root.join("meta/episodes");
    for chunk in std::fs::read_dir(&dir).map_err(|e| format!("{}: {e}; a v3.0 dataset lists its episodes there", dir.display()))? {
        let chunk = chunk.map_err(|e| e.to_string())?.path();
        for f in std::fs::read_dir(&chunk).map_err(|e| format!("{}: {e}", chunk.display()))? {
            let f = f.map_err(|e| e.to_string())?.path();
            if f.extension().is_some_and(|x| x == "parquet") {
                files.push(f);
            }
        }
    }
    files.sort();
    let mut out = Vec::new();
    for f in files {
        let mut cols = vec!["episode_index", "length", "data/chunk_index", "data/file_index"];
        let owned: Vec<String> =
            video_keys.iter().flat_map(|k| ["chunk_index", "file_index", "from_timestamp"].map(|c| format!("videos/{k}/{c}"))).collect();
        cols.extend(owned.iter().map(String::as_str));
        let t = Table::read(&f, Some(&cols))?;
        let (idx, len, dc, df) = (t.ints("episode_index")?, t.ints("length")?, t.ints("data/chunk_index")?, t.ints("data/file_index")?);
        let mut videos: BTreeMap<&String, VideoColumns> = BTreeMap::new();
        for k in video_keys {
            let c = |n: &str| format!("videos/{k}/{n}");
            videos.insert(k, (t.ints(&c("chunk_index"))?, t.ints(&c("file_index"))?, t.floats(&c("from_timestamp"))?));
        }
        for r in 0..t.rows {
            let data = fill(&info.data_path, &[], &[("chunk_index", dc[r] as usize), ("file_index", df[r] as usize)]);
            let mut spans = BTreeMap::new();
            for (k, (vc, vf, from)) in &videos {
                let template = info
                    .video_path
                    .as_deref()
                    .ok_or_else(|| format!("{}: has video features but no video_path", Info::path(root).display()))?;
                let file = fill(template, &[("video_key", k)], &[("chunk_index", vc[r] as usize), ("file_index", vf[r] as usize)]);
                spans.insert((*k).clone(), VideoSpan { file: root.join(file), from_s: from[r] });
            }
            out.push(EpisodeMeta { index: idx[r], length: len[r].max(0) as usize, data_file: root.join(data), videos: spans });
        }
    }
    Ok(out)
}

fn jsonl(path: &Path) -> Result<Vec<serde_json::Value>, String> {
    let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| serde_json::from_str(l).map_err(|e| format!("{} line {}: {e}", path.display(), i + 1)))
        .collect()
}

fn v21(root: &Path, info: &Info, video_keys: &[&String]) -> Result<Vec<EpisodeMeta>, String> {
    let path = root.join("meta/episodes.jsonl");
    let mut out = Vec::new();
    for (line, v) in jsonl(&path)?.into_iter().enumerate() {
        let field =
            |k: &str| v.get(k).and_then(|x| x.as_i64()).ok_or_else(|| format!("{} line {}: no integer '{k}'", path.display(), line + 1));
        let (index, length) = (field("episode_index")?, field("length")?);
        let chunk = index as usize / info.chunks_size.max(1);
        let nums = [("episode_chunk", chunk), ("episode_index", index as usize)];
        let mut videos = BTreeMap::new();
        for k in video_keys {
            let template = info
                .video_path
                .as_deref()
                .ok_or_else(|| format!("{}: has video features but no video_path", Info::path(root).display()))?;
            videos.insert((*k).clone(), VideoSpan { file: root.join(fill(template, &[("video_key", k)], &nums)), from_s: 0.0 });
        }
        out.push(EpisodeMeta { index, length: length.max(0) as usize, data_file: root.join(fill(&info.data_path, &[], &nums)), videos });
    }
    Ok(out)
}

/// task_index -> task string (v3.0: `meta/tasks.parquet`, the task as the pandas index; v2.1: `meta/tasks.jsonl`).
pub fn tasks(root: &Path, version: Version) -> Result<BTreeMap<i64, String>, String> {
    match version {
        Version::V30 => indexed_strings(&root.join("meta/tasks.parquet"), "task_index", "task").map(|t| t.unwrap_or_default()),
        Version::V21 => {
            let path = root.join("meta/tasks.jsonl");
            jsonl(&path)?
                .into_iter()
                .enumerate()
                .map(|(i, v)| {
                    let idx = v.get("task_index").and_then(|x| x.as_i64());
                    let task = v.get("task").and_then(|x| x.as_str());
                    match (idx, task) {
                        (Some(i), Some(t)) => Ok((i, t.to_string())),
                        _ => Err(format!("{} line {}: need task_index and task", path.display(), i + 1)),
                    }
                })
                .collect()
        }
    }
}

/// subtask_index -> subtask string, when the dataset has `meta/subtasks.parquet` (v3.0).
pub fn subtasks(root: &Path) -> Result<Option<BTreeMap<i64, String>>, String> {
    indexed_strings(&root.join("meta/subtasks.parquet"), "subtask_index", "subtask")
}

/// A table of strings keyed by an index column, stored by pandas with the strings as the frame's
/// index (`__index_level_0__`) or as a named column. None when the file does not exist.
fn indexed_strings(path: &Path, index: &str, name: &str) -> Result<Option<BTreeMap<i64, String>>, String> {
    if !path.exists() {
        return Ok(None);
    }
    let t = Table::read(path, None)?;
    let strings = [name, "__index_level_0__"]
        .into_iter()
        .find(|c| t.has(c))
        .ok_or_else(|| format!("{}: has no '{name}' or pandas index column of strings", path.display()))?;
    Ok(Some(t.ints(index)?.into_iter().zip(t.strings(strings)?).collect()))
}
