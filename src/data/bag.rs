//! Reading rosbag2 recordings: a bag folder (metadata.yaml plus its storage files) or a single
//! `.mcap` / `.db3` file. MCAP goes through the `mcap` crate, sqlite3 through `rusqlite`; messages come
//! back in log-time order with their topic and type, still CDR-serialised (see cdr.rs).

use memmap2::Mmap;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("cannot read bag {path}: {reason}")]
    Read { path: PathBuf, reason: String },
    #[error("{path} is not a rosbag2 recording: {reason}")]
    NotABag { path: PathBuf, reason: String },
    #[error("bag {path} is truncated or corrupt: {reason}. Re-copy it, or re-index an MCAP with `mcap recover`")]
    Corrupt { path: PathBuf, reason: String },
}

/// One recorded message, still serialised.
#[derive(Debug, Clone)]
pub struct RawMessage {
    pub topic: String,
    pub type_name: String,
    /// Receive time in the recording, ns since the Unix epoch.
    pub log_time_ns: i64,
    pub data: Vec<u8>,
}

/// A topic of the recording and how many messages it holds.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct TopicInfo {
    pub name: String,
    pub type_name: String,
    pub count: usize,
}

pub struct Bag {
    pub path: PathBuf,
    pub messages: Vec<RawMessage>,
}

#[derive(serde::Deserialize)]
struct Metadata {
    rosbag2_bagfile_information: Info,
}

#[derive(serde::Deserialize)]
struct Info {
    storage_identifier: String,
    relative_file_paths: Vec<String>,
}

impl Bag {
    /// Opens a bag folder or a single storage file and reads every message.
    pub fn open(path: &Path) -> Result<Self, BagError> {
        let files: Vec<(PathBuf, String)> = if path.is_dir() {
            let meta_path = path.join("metadata.yaml");
            let text = std::fs::read_to_string(&meta_path)
                .map_err(|e| BagError::NotABag { path: path.into(), reason: format!("no readable metadata.yaml ({e})") })?;
            let meta: Metadata =
                serde_yaml::from_str(&text).map_err(|e| BagError::NotABag { path: meta_path.clone(), reason: e.to_string() })?;
            let info = meta.rosbag2_bagfile_information;
            // A storage file lives in the bag's folder: a path that leaves it is refused, not read.
            if let Some(f) = info
                .relative_file_paths
                .iter()
                .find(|f| Path::new(f).is_absolute() || Path::new(f).components().any(|c| c == std::path::Component::ParentDir))
            {
                return Err(BagError::NotABag {
                    path: meta_path,
                    reason: format!("it names the storage file '{f}', outside the bag's folder"),
                });
            }
            info.relative_file_paths.iter().map(|f| (path.join(f), info.storage_identifier.clone())).collect()
        } else {
            let kind = match path.extension().and_then(|e| e.to_str()) {
                Some("mcap") => "mcap",
                Some("db3") => "sqlite3",
                _ => return Err(BagError::NotABag { path: path.into(), reason: "expected a bag folder, a .mcap or a .db3 file".into() }),
            };
            vec![(path.to_path_buf(), kind.to_string())]
        };
        let mut messages = Vec::new();
        for (file, kind) in &files {
            match kind.as_str() {
                "mcap" => read_mcap(file, &mut messages)?,
                "sqlite3" => read_sqlite(file, &mut messages)?,
                other => {
                    return Err(BagError::NotABag {
                        path: file.clone(),
                        reason: format!("storage '{other}' is not supported (mcap, sqlite3)"),
                    })
                }
            }
        }
        messages.sort_by_key(|m| m.log_time_ns);
        Ok(Self { path: path.into(), messages })
    }

    pub fn topics(&self) -> Vec<TopicInfo> {
        let mut map: BTreeMap<&str, (&str, usize)> = BTreeMap::new();
        for m in &self.messages {
            map.entry(&m.topic).or_insert((&m.type_name, 0)).1 += 1;
        }
        map.into_iter().map(|(name, (t, count))| TopicInfo { name: name.into(), type_name: t.into(), count }).collect()
    }

    /// First and last log time, s.
    pub fn span_s(&self) -> Option<(f64, f64)> {
        Some((self.messages.first()?.log_time_ns as f64 * 1e-9, self.messages.last()?.log_time_ns as f64 * 1e-9))
    }
}

fn read_mcap(file: &Path, out: &mut Vec<RawMessage>) -> Result<(), BagError> {
    let f = std::fs::File::open(file).map_err(|e| BagError::Read { path: file.into(), reason: e.to_string() })?;
    // SAFETY: the file is opened read-only; a bag being rewritten while read is reported as corrupt.
    let map = unsafe { Mmap::map(&f) }.map_err(|e| BagError::Read { path: file.into(), reason: e.to_string() })?;
    let stream = mcap::MessageStream::new(&map).map_err(|e| BagError::Corrupt { path: file.into(), reason: e.to_string() })?;
    for m in stream {
        let m = m.map_err(|e| BagError::Corrupt { path: file.into(), reason: e.to_string() })?;
        let type_name = m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
        out.push(RawMessage { topic: m.channel.topic.clone(), type_name, log_time_ns: m.log_time as i64, data: m.data.into_owned() });
    }
    Ok(())
}

fn read_sqlite(file: &Path, out: &mut Vec<RawMessage>) -> Result<(), BagError> {
    let corrupt = |e: rusqlite::Error| BagError::Corrupt { path: file.into(), reason: e.to_string() };
    if !file.is_file() {
        return Err(BagError::Read { path: file.into(), reason: "no such file".into() });
    }
    let db = rusqlite::Connection::open_with_flags(file, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY).map_err(corrupt)?;
    let mut topics: BTreeMap<i64, (String, String)> = BTreeMap::new();
    let mut stmt = db.prepare("SELECT id, name, type FROM topics").map_err(corrupt)?;
    let rows = stmt.query_map([], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, String>(1)?, r.get::<_, String>(2)?))).map_err(corrupt)?;
    for row in rows {
        let (id, name, t) = row.map_err(corrupt)?;
        topics.insert(id, (name, t));
    }
    let mut stmt = db.prepare("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp").map_err(corrupt)?;
    let rows = stmt.query_map([], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, i64>(1)?, r.get::<_, Vec<u8>>(2)?))).map_err(corrupt)?;
    for row in rows {
        let (topic_id, t, data) = row.map_err(corrupt)?;
        let (topic, type_name) = topics
            .get(&topic_id)
            .cloned()
            .ok_or_else(|| BagError::Corrupt { path: file.into(), reason: format!("message on unknown topic id {topic_id}") })?;
        out.push(RawMessage { topic, type_name, log_time_ns: t, data });
    }
    Ok(())
}
