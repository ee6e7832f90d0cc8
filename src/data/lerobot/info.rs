//! A LeRobotDataset's `meta/info.json`: its version, frame rate, features and file layout. Versions
//! v3.0 (episodes concatenated into chunked files) and v2.1 (one file per episode) are read; v3.0 is
//! written.

use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The two layouts playfusion reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Version {
    V21,
    V30,
}

/// One feature of `info.json`: `dtype` is `float32`, `int64`, `image`, `video`, ...
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Feature {
    pub dtype: String,
    pub shape: Vec<usize>,
    #[serde(default)]
    pub names: Value,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub info: Option<Value>,
}

impl Feature {
    /// The entry names of a vector feature (a list, or LeRobot's older `{"motors": [...]}`), if any.
    pub fn entry_names(&self) -> Option<Vec<String>> {
        let list = match &self.names {
            Value::Array(a) => a.clone(),
            Value::Object(o) if o.len() == 1 => o.values().next()?.as_array()?.clone(),
            _ => return None,
        };
        list.iter().map(|v| v.as_str().map(String::from)).collect()
    }

    pub fn is_camera(&self) -> bool {
        self.dtype == "video" || self.dtype == "image"
    }
}

/// `meta/info.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Info {
    pub codebase_version: String,
    #[serde(default)]
    pub robot_type: Option<String>,
    pub total_episodes: usize,
    pub total_frames: usize,
    pub total_tasks: usize,
    #[serde(default = "default_chunks_size")]
    pub chunks_size: usize,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub data_files_size_in_mb: Option<u64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub video_files_size_in_mb: Option<u64>,
    pub fps: f64,
    #[serde(default)]
    pub splits: BTreeMap<String, String>,
    pub data_path: String,
    #[serde(default)]
    pub video_path: Option<String>,
    pub features: BTreeMap<String, Feature>,
}

fn default_chunks_size() -> usize {
    1000
}

#[derive(Debug, thiserror::Error)]
pub enum InfoError {
    #[error("{path}: {reason}")]
    Read { path: PathBuf, reason: String },
    #[error(
        "{path}: codebase_version '{found}' is not one playfusion reads (v2.1 or v3.0); convert it with LeRobot's own \
         converters (lerobot.datasets.v30.convert_dataset_v21_to_v30 for v2.1, its v2 converter before that)"
    )]
    Version { path: PathBuf, found: String },
}

impl Info {
    pub fn path(root: &Path) -> PathBuf {
        root.join("meta").join("info.json")
    }

    /// Reads and version-checks `ROOT/meta/info.json`.
    pub fn read(root: &Path) -> Result<(Self, Version), InfoError> {
        let path = Self::path(root);
        let err = |reason: String| InfoError::Read { path: path.clone(), reason };
        let text = std::fs::read_to_string(&path)
            .map_err(|e| err(format!("{e}; a LeRobotDataset folder has meta/info.json (is {} the dataset's root?)", root.display())))?;
        let raw: Value = serde_json::from_str(&text).map_err(|e| err(e.to_string()))?;
        let found = match raw.get("codebase_version") {
            Some(Value::String(s)) => s.clone(),
            Some(other) => return Err(err(format!("codebase_version is {other}, not a string like \"v3.0\""))),
            None => return Err(err("has no codebase_version: cannot tell which LeRobotDataset layout it is (v2.1 or v3.0)".into())),
        };
        let version = match found.as_str() {
            "v3.0" => Version::V30,
            "v2.1" => Version::V21,
            _ => return Err(InfoError::Version { path, found }),
        };
        let info: Info = serde_json::from_value(raw).map_err(|e| err(e.to_string()))?;
        if !(info.fps > 0.0 && info.fps.is_finite()) {
            return Err(err(format!("fps = {} must be a positive number", info.fps)));
        }
        Ok((info, version))
    }

    /// The feature `name`, or an error listing the features the dataset has.
    pub fn feature(&self, name: &str, root: &Path) -> Result<&Feature, InfoError> {
        self.features.get(name).ok_or_else(|| InfoError::Read {
            path: Self::path(root),
            reason: format!(
                "has no feature '{name}' (it has {:?}); name one of these in the import config",
                self.features.keys().collect::<Vec<_>>()
            ),
        })
    }

    /// Camera features (video or image), by name.
    pub fn cameras(&self) -> impl Iterator<Item = (&String, &Feature)> {
        self.features.iter().filter(|(_, f)| f.is_camera())
    }
}

/// Fills LeRobot's path templates: `{name}` and `{name:03d}` for the keys given.
pub fn fill(template: &str, keys: &[(&str, &str)], numbers: &[(&str, usize)]) -> String {
    let mut out = template.to_string();
    for (k, v) in keys {
        out = out.replace(&format!("{{{k}}}"), v);
    }
    for (k, n) in numbers {
        out = out.replace(&format!("{{{k}}}"), &n.to_string());
        for width in 1..=9 {
            out = out.replace(&format!("{{{k}:0{width}d}}"), &format!("{n:0width$}"));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn templates_of_both_versions_fill() {
        let v3 = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4";
        assert_eq!(
            fill(v3, &[("video_key", "observation.images.front")], &[("chunk_index", 0), ("file_index", 12)]),
            "videos/observation.images.front/chunk-000/file-012.mp4"
        );
        let v21 = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet";
        assert_eq!(fill(v21, &[], &[("episode_chunk", 1), ("episode_index", 1042)]), "data/chunk-001/episode_001042.parquet");
    }

    #[test]
    fn unknown_and_missing_versions_are_refused_with_what_to_do() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir_all(dir.path().join("meta")).unwrap();
        let write = |text: &str| std::fs::write(Info::path(dir.path()), text).unwrap();
        write(r#"{"codebase_version": "v1.6", "fps": 10}"#);
        let e = Info::read(dir.path()).unwrap_err().to_string();
        assert!(e.contains("'v1.6'") && e.contains("convert"), "{e}");
        write(r#"{"fps": 10}"#);
        let e = Info::read(dir.path()).unwrap_err().to_string();
        assert!(e.contains("has no codebase_version"), "{e}");
        let e = Info::read(&dir.path().join("nowhere")).unwrap_err().to_string();
        assert!(e.contains("meta/info.json"), "{e}");
    }
}
