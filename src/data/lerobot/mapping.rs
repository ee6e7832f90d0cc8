//! How a LeRobotDataset's features become the model's inputs (config/dataset/lerobot*.yaml): which
//! vector features are the state and the action, which of their entries are the arm joints and which
//! sum to the gripper width, which camera features to take at what size, and the policy period.
//! Every field has a default, so `playfusion dataset import --lerobot DIR` needs no config at all for
//! a dataset with `observation.state`, `action` and its cameras.

use super::info::{Feature, Info};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LeRobotMapping {
    /// The state vector feature.
    #[serde(default = "default_state")]
    pub state_feature: String,
    /// The action vector feature (the commanded targets).
    #[serde(default = "default_action")]
    pub action_feature: String,
    /// Entries of the state and action that are the arm joints, in the model's order. Default: every
    /// entry but the last.
    #[serde(default)]
    pub arm_joint_names: Option<Vec<String>>,
    /// Entries summed into the gripper width (two finger joints, say). Default: the last entry.
    #[serde(default)]
    pub gripper_joint_names: Option<Vec<String>>,
    /// Model camera name -> feature and the model's image size. Default: every camera feature at its
    /// own size, named by the last part of its key (`observation.images.front` -> `front`).
    #[serde(default)]
    pub cameras: Option<BTreeMap<String, CameraFeature>>,
    /// Policy period, s. Default 1 / fps. A multiple of 1 / fps takes every n-th frame; any other
    /// period is refused.
    #[serde(default)]
    pub dt_s: Option<f64>,
    /// Tasks that mark unlabelled play rather than an instruction: their frames get no segment.
    #[serde(default)]
    pub unlabelled_tasks: Vec<String>,
}

fn default_state() -> String {
    "observation.state".into()
}

fn default_action() -> String {
    "action".into()
}

impl Default for LeRobotMapping {
    fn default() -> Self {
        Self {
            state_feature: default_state(),
            action_feature: default_action(),
            arm_joint_names: None,
            gripper_joint_names: None,
            cameras: None,
            dt_s: None,
            unlabelled_tasks: Vec::new(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraFeature {
    pub feature: String,
    pub height: u32,
    pub width: u32,
}

/// Which entries of a vector feature are the arm joints and which sum to the gripper width.
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    pub arm: Vec<usize>,
    pub gripper: Vec<usize>,
}

impl Selection {
    /// The model's vector (arm joints, then the gripper width) out of a feature's row.
    pub fn apply(&self, row: &[f64]) -> Vec<f64> {
        let mut v: Vec<f64> = self.arm.iter().map(|&i| row[i]).collect();
        v.push(self.gripper.iter().map(|&i| row[i]).sum());
        v
    }
}

impl LeRobotMapping {
    pub fn from_yaml_file(path: &Path) -> Result<Self, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        serde_yaml::from_str(&text).map_err(|e| format!("{}: {e}", path.display()))
    }

    /// The entries of `feature` the mapping names, as indices, or an error naming what is missing.
    pub fn select(&self, key: &str, feature: &Feature) -> Result<Selection, String> {
        let width = feature.shape.iter().product::<usize>();
        if feature.shape.len() != 1 || width < 2 {
            return Err(format!("feature '{key}' has shape {:?}: need a vector of the arm joints and the gripper", feature.shape));
        }
        let names = feature.entry_names();
        if let Some(n) = names.as_ref().filter(|n| n.len() != width) {
            return Err(format!("feature '{key}' has shape [{width}] but {} entry names: meta/info.json is inconsistent", n.len()));
        }
        let find = |wanted: &[String]| -> Result<Vec<usize>, String> {
            let Some(names) = &names else {
                return Err(format!("feature '{key}' has no entry names, so the mapping's names cannot be found in it: drop arm_joint_names and gripper_joint_names to take every entry but the last as the arm"));
            };
            wanted
                .iter()
                .map(|w| names.iter().position(|n| n == w).ok_or_else(|| format!("feature '{key}' has no entry '{w}' (it has {names:?})")))
                .collect()
        };
        let arm = match &self.arm_joint_names {
            Some(a) => find(a)?,
            None => (0..width - 1).collect(),
        };
        let gripper = match &self.gripper_joint_names {
            Some(g) => find(g)?,
            None => vec![width - 1],
        };
        Ok(Selection { arm, gripper })
    }

    /// The arm joint names the cache records.
    pub fn arm_names(&self, feature: &Feature, selection: &Selection) -> Vec<String> {
        let names = feature.entry_names();
        selection.arm.iter().map(|&i| names.as_ref().and_then(|n| n.get(i).cloned()).unwrap_or_else(|| format!("joint_{i}"))).collect()
    }

    /// The cameras to import: as configured, or every camera feature of the dataset at its own size.
    pub fn cameras(&self, info: &Info, root: &Path) -> Result<BTreeMap<String, CameraFeature>, String> {
        if let Some(c) = &self.cameras {
            for cam in c.values() {
                let f = info.feature(&cam.feature, root).map_err(|e| e.to_string())?;
                if !f.is_camera() {
                    return Err(format!("feature '{}' is {}, not an image or video camera", cam.feature, f.dtype));
                }
            }
            return Ok(c.clone());
        }
        info.cameras()
            .map(|(key, f)| {
                let (h, w) = hw(f).ok_or_else(|| format!("camera feature '{key}' has shape {:?}, not [height, width, 3]", f.shape))?;
                let name = key.rsplit('.').next().unwrap_or(key).to_string();
                Ok((name, CameraFeature { feature: key.clone(), height: h, width: w }))
            })
            .collect()
    }
}

/// A camera feature's (height, width), from its `names` ("height", "width", "channels") or [H, W, C].
pub fn hw(f: &Feature) -> Option<(u32, u32)> {
    if f.shape.len() != 3 {
        return None;
    }
    let names = f.entry_names().unwrap_or_default();
    let at = |n: &str| names.iter().position(|x| x == n).map(|i| f.shape[i] as u32);
    match (at("height"), at("width")) {
        (Some(h), Some(w)) => Some((h, w)),
        _ if f.shape[2] == 3 => Some((f.shape[0] as u32, f.shape[1] as u32)),
        _ => Some((f.shape[1] as u32, f.shape[2] as u32)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vector(names: Option<&[&str]>) -> Feature {
        let n = names.map_or(serde_json::Value::Null, |n| serde_json::json!(n));
        Feature { dtype: "float32".into(), shape: vec![names.map_or(8, |n| n.len())], names: n, info: None }
    }

    #[test]
    fn defaults_take_every_entry_but_the_last_as_the_arm() {
        let s = LeRobotMapping::default().select("observation.state", &vector(None)).unwrap();
        assert_eq!(s, Selection { arm: (0..7).collect(), gripper: vec![7] });
        assert_eq!(s.apply(&[1., 2., 3., 4., 5., 6., 7., 0.04]), vec![1., 2., 3., 4., 5., 6., 7., 0.04]);
    }

    #[test]
    fn named_entries_are_picked_and_fingers_summed() {
        let m = LeRobotMapping {
            arm_joint_names: Some(vec!["j2".into(), "j1".into()]),
            gripper_joint_names: Some(vec!["f1".into(), "f2".into()]),
            ..Default::default()
        };
        let s = m.select("observation.state", &vector(Some(&["j1", "j2", "f1", "f2"]))).unwrap();
        assert_eq!(s.apply(&[0.1, 0.2, 0.01, 0.02]), vec![0.2, 0.1, 0.03]);
        let e = m.select("observation.state", &vector(Some(&["j1", "j2", "f1"]))).unwrap_err();
        assert!(e.contains("has no entry 'f2'"), "{e}");
        let e = m.select("action", &vector(None)).unwrap_err();
        assert!(e.contains("no entry names"), "{e}");
    }
}
