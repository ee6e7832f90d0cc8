//! The imported-dataset cache: one folder per episode with flat little-endian arrays
//! (`states.f32` [T, state_dim], `actions.f32` [T, action_dim], `camera_<name>.u8` [T, H, W, 3]) and an
//! `index.json`, plus `dataset.json` at the top. Episodes are memory-mapped when read, so a dataset far
//! larger than RAM trains without being loaded whole.

use super::config::DatasetConfig;
use memmap2::Mmap;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// An annotated segment in grid steps, inclusive.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SegmentSteps {
    pub start: usize,
    pub end: usize,
    pub instruction: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeIndex {
    pub steps: usize,
    /// Time of step 0 (the recording's clock), s.
    pub t0_s: f64,
    pub segments: Vec<SegmentSteps>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetIndex {
    pub episodes: Vec<String>,
    pub dt_s: f64,
    pub arm_joint_names: Vec<String>,
    /// Camera name -> [height, width].
    pub cameras: BTreeMap<String, [u32; 2]>,
    pub state_dim: usize,
    pub action_dim: usize,
}

pub struct EpisodeWriter {
    dir: PathBuf,
    index: Option<DatasetIndex>,
}

/// What every episode of a cache shares: the policy period, the arm's joints and the cameras' sizes.
#[derive(Debug, Clone, PartialEq)]
pub struct CacheLayout {
    pub dt_s: f64,
    pub arm_joint_names: Vec<String>,
    /// Camera name -> [height, width].
    pub cameras: BTreeMap<String, [u32; 2]>,
}

impl From<&DatasetConfig> for CacheLayout {
    fn from(c: &DatasetConfig) -> Self {
        Self {
            dt_s: c.dt_s,
            arm_joint_names: c.arm_joint_names.clone(),
            cameras: c.cameras.iter().map(|(k, c)| (k.clone(), [c.height, c.width])).collect(),
        }
    }
}

fn write_f32(path: &Path, rows: &[Vec<f64>]) -> std::io::Result<()> {
    let bytes: Vec<u8> = rows.iter().flatten().flat_map(|&x| (x as f32).to_le_bytes()).collect();
    std::fs::write(path, bytes)
}

impl EpisodeWriter {
    pub fn new(dir: &Path) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        Ok(Self { dir: dir.into(), index: None })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    #[allow(clippy::too_many_arguments)]
    pub fn write(
        &mut self,
        name: &str,
        layout: &CacheLayout,
        states: &[Vec<f64>],
        actions: &[Vec<f64>],
        images: &BTreeMap<String, Vec<Vec<u8>>>,
        segments: &[SegmentSteps],
        t0_s: f64,
    ) -> Result<(), String> {
        let ep = self.dir.join(name);
        let io = |e: std::io::Error| format!("{}: {e}", ep.display());
        std::fs::create_dir_all(&ep).map_err(io)?;
        write_f32(&ep.join("states.f32"), states).map_err(io)?;
        write_f32(&ep.join("actions.f32"), actions).map_err(io)?;
        for (cam, frames) in images {
            std::fs::write(ep.join(format!("camera_{cam}.u8")), frames.concat()).map_err(io)?;
        }
        let index = EpisodeIndex { steps: states.len(), t0_s, segments: segments.to_vec() };
        std::fs::write(ep.join("index.json"), serde_json::to_string_pretty(&index).expect("plain data")).map_err(io)?;
        let d = self.index.get_or_insert_with(|| DatasetIndex {
            episodes: Vec::new(),
            dt_s: layout.dt_s,
            arm_joint_names: layout.arm_joint_names.clone(),
            cameras: layout.cameras.clone(),
            state_dim: states.first().map_or(0, Vec::len),
            action_dim: actions.first().map_or(0, Vec::len),
        });
        d.episodes.push(name.into());
        Ok(())
    }

    /// Writes dataset.json.
    pub fn finish(self) -> std::io::Result<()> {
        if let Some(index) = &self.index {
            std::fs::write(self.dir.join("dataset.json"), serde_json::to_string_pretty(index).expect("plain data"))?;
        }
        Ok(())
    }
}

/// One memory-mapped episode.
pub struct Episode {
    pub index: EpisodeIndex,
    states: Mmap,
    actions: Mmap,
    cameras: BTreeMap<String, Mmap>,
    state_dim: usize,
    action_dim: usize,
}

fn map(path: &Path) -> std::io::Result<Mmap> {
    let f = std::fs::File::open(path)?;
    // SAFETY: cache files are written once by the importer and only read afterwards.
    unsafe { Mmap::map(&f) }
}

impl Episode {
    pub fn open(dataset: &DatasetIndex, dir: &Path, name: &str) -> std::io::Result<Self> {
        let ep = dir.join(name);
        let index: EpisodeIndex = serde_json::from_str(&std::fs::read_to_string(ep.join("index.json"))?).map_err(std::io::Error::other)?;
        // Every file's length against index.json, so a truncated cache is refused here, with what to
        // do, instead of panicking mid-training on a short read.
        let sized = |file: String, need: usize| -> std::io::Result<Mmap> {
            let m = map(&ep.join(&file))?;
            if m.len() != need {
                return Err(std::io::Error::new(
                    std::io::ErrorKind::InvalidData,
                    format!(
                        "{}: {} bytes, but index.json's {} steps need {need}; the cache is damaged: import the dataset again",
                        ep.join(&file).display(),
                        m.len(),
                        index.steps
                    ),
                ));
            }
            Ok(m)
        };
        let mut cameras = BTreeMap::new();
        for (cam, [h, w]) in &dataset.cameras {
            cameras.insert(cam.clone(), sized(format!("camera_{cam}.u8"), index.steps * *h as usize * *w as usize * 3)?);
        }
        let states = sized("states.f32".into(), index.steps * dataset.state_dim * 4)?;
        let actions = sized("actions.f32".into(), index.steps * dataset.action_dim * 4)?;
        Ok(Self { index, states, actions, cameras, state_dim: dataset.state_dim, action_dim: dataset.action_dim })
    }

    fn row(bytes: &[u8], k: usize, width: usize) -> Vec<f32> {
        bytes[k * width * 4..(k + 1) * width * 4].chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
    }

    pub fn state(&self, k: usize) -> Vec<f32> {
        Self::row(&self.states, k, self.state_dim)
    }

    pub fn action(&self, k: usize) -> Vec<f32> {
        Self::row(&self.actions, k, self.action_dim)
    }

    /// RGB frame `k` of camera `cam` ([H, W, 3] bytes).
    pub fn image(&self, cam: &str, k: usize, frame_bytes: usize) -> &[u8] {
        &self.cameras[cam][k * frame_bytes..(k + 1) * frame_bytes]
    }
}

impl DatasetIndex {
    pub fn open(dir: &Path) -> std::io::Result<Self> {
        serde_json::from_str(&std::fs::read_to_string(dir.join("dataset.json"))?).map_err(std::io::Error::other)
    }
}
