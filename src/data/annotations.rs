//! Hindsight language annotations: a sidecar YAML per dataset listing segments
//! `{bag, start, end, instruction}` (seconds from the bag's first message). Segments may overlap; time
//! no segment covers is still play. Checked against the bags' spans with errors that name the file,
//! the segment and the rule.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segment {
    /// Bag folder or file name, relative to the annotations file.
    pub bag: String,
    pub start: f64,
    pub end: f64,
    pub instruction: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Annotations {
    pub segments: Vec<Segment>,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum AnnotationError {
    #[error("cannot read annotations {path}: {reason}")]
    Read { path: PathBuf, reason: String },
    #[error("{path} segment {index}: {reason}")]
    Segment { path: PathBuf, index: usize, reason: String },
}

impl Annotations {
    pub fn from_yaml_file(path: &Path) -> Result<Self, AnnotationError> {
        let text = std::fs::read_to_string(path).map_err(|e| AnnotationError::Read { path: path.into(), reason: e.to_string() })?;
        serde_yaml::from_str(&text).map_err(|e| AnnotationError::Read { path: path.into(), reason: e.to_string() })
    }

    /// Checks every segment; `durations_s` maps a bag name to its length in seconds.
    pub fn validate(&self, path: &Path, durations_s: &BTreeMap<String, f64>) -> Result<(), AnnotationError> {
        let err = |index: usize, reason: String| AnnotationError::Segment { path: path.into(), index, reason };
        for (i, s) in self.segments.iter().enumerate() {
            if s.instruction.trim().is_empty() {
                return Err(err(i, "has an empty instruction".into()));
            }
            if !(s.start.is_finite() && s.end.is_finite()) || s.start < 0.0 || s.end <= s.start {
                return Err(err(i, format!("spans {} s to {} s: need 0 <= start < end", s.start, s.end)));
            }
            let Some(&d) = durations_s.get(&s.bag) else {
                return Err(err(
                    i,
                    format!("names bag '{}', which is not in the dataset ({:?})", s.bag, durations_s.keys().collect::<Vec<_>>()),
                ));
            };
            if s.end > d + 1e-6 {
                return Err(err(i, format!("ends at {:.1} s, after the end of bag '{}' at {d:.1} s", s.end, s.bag)));
            }
        }
        Ok(())
    }

    /// Instructions of the segments covering time `t` of `bag`.
    pub fn at<'a>(&'a self, bag: &'a str, t: f64) -> impl Iterator<Item = &'a str> + 'a {
        self.segments.iter().filter(move |s| s.bag == bag && s.start <= t && t <= s.end).map(|s| s.instruction.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg(bag: &str, start: f64, end: f64, instruction: &str) -> Segment {
        Segment { bag: bag.into(), start, end, instruction: instruction.into() }
    }

    #[test]
    fn bad_segments_are_named() {
        let durations = BTreeMap::from([("play_0".to_string(), 30.0)]);
        let p = Path::new("annotations.yaml");
        let a =
            Annotations { segments: vec![seg("play_0", 0.0, 10.0, "open the microwave"), seg("play_0", 25.0, 31.2, "turn on the light")] };
        assert_eq!(
            a.validate(p, &durations).unwrap_err().to_string(),
            "annotations.yaml segment 1: ends at 31.2 s, after the end of bag 'play_0' at 30.0 s"
        );
        let a = Annotations { segments: vec![seg("play_0", 1.0, 2.0, "  ")] };
        assert!(a.validate(p, &durations).unwrap_err().to_string().contains("segment 0: has an empty instruction"));
        let a = Annotations { segments: vec![seg("play_9", 1.0, 2.0, "x")] };
        assert!(a.validate(p, &durations).unwrap_err().to_string().contains("not in the dataset"));
        let a = Annotations { segments: vec![seg("play_0", 5.0, 2.0, "x")] };
        assert!(a.validate(p, &durations).unwrap_err().to_string().contains("need 0 <= start < end"));
    }

    #[test]
    fn overlapping_segments_both_cover_a_time() {
        let a = Annotations {
            segments: vec![
                seg("b", 0.0, 10.0, "open the microwave"),
                seg("b", 5.0, 20.0, "open the microwave and then switch on the light"),
            ],
        };
        assert_eq!(a.at("b", 7.0).count(), 2);
        assert_eq!(a.at("b", 15.0).collect::<Vec<_>>(), vec!["open the microwave and then switch on the light"]);
        assert_eq!(a.at("b", 25.0).count(), 0, "uncovered time is still play");
    }
}
