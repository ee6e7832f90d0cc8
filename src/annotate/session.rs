//! The annotations file being edited: opened (an existing file is continued), checked with the rules
//! `dataset import` applies plus the annotator's warnings, and saved atomically (a temporary file,
//! then a rename) on every change, so killing the server loses nothing that was saved.

use crate::data::annotations::{Annotations, Segment};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// One finding of the check panel, linked to its segment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Finding {
    pub segment: usize,
    /// "error": `dataset import` refuses the file; "warning": it imports, but check it.
    pub level: &'static str,
    pub message: String,
}

pub struct Session {
    pub path: PathBuf,
    pub annotations: Annotations,
    /// Recording name -> its length, s.
    durations: BTreeMap<String, f64>,
    /// Segments shorter than the model's horizon give no training window, s.
    pub horizon_s: f64,
}

impl Session {
    /// Opens `path`, continuing it when it exists.
    pub fn open(path: &Path, durations: BTreeMap<String, f64>, horizon_s: f64) -> Result<Self, String> {
        let annotations = if path.exists() {
            Annotations::from_yaml_file(path).map_err(|e| format!("{e}; fix or move the file, then start again"))?
        } else {
            Annotations { segments: Vec::new() }
        };
        Ok(Self { path: path.into(), annotations, durations, horizon_s })
    }

    /// Every problem of the current segments, errors first.
    pub fn check(&self) -> Vec<Finding> {
        let mut out = Vec::new();
        let segs = &self.annotations.segments;
        for (i, s) in segs.iter().enumerate() {
            let mut err = |level, message: String| out.push(Finding { segment: i, level, message });
            if s.instruction.trim().is_empty() {
                err("error", "has no instruction".into());
            }
            if !(s.start.is_finite() && s.end.is_finite()) || s.start < 0.0 || s.end <= s.start {
                err("error", format!("spans {:.2} s to {:.2} s: the start must come before the end", s.start, s.end));
            }
            match self.durations.get(&s.bag) {
                None => err("error", format!("names recording '{}', which is not open", s.bag)),
                Some(&d) if s.end > d + 1e-6 => err("error", format!("ends at {:.2} s, after the recording ends at {d:.2} s", s.end)),
                _ => {}
            }
            if s.end - s.start < self.horizon_s {
                err(
                    "warning",
                    format!(
                        "lasts {:.2} s, under the model's horizon of {:.2} s: it gives no training window",
                        s.end - s.start,
                        self.horizon_s
                    ),
                );
            }
            for (j, o) in segs.iter().enumerate().filter(|(j, o)| *j != i && o.bag == s.bag) {
                let overlap = s.start < o.end && o.start < s.end;
                let nested = (s.start >= o.start && s.end <= o.end) || (o.start >= s.start && o.end <= s.end);
                if overlap && !nested && i < j {
                    err("warning", format!("overlaps segment {j} ('{}') without containing it or lying inside it", o.instruction));
                }
            }
        }
        out.sort_by_key(|f| (f.level != "error", f.segment));
        out
    }

    /// Replaces the segments and saves the file atomically.
    pub fn replace(&mut self, segments: Vec<Segment>) -> Result<(), String> {
        self.annotations.segments = segments;
        let text = serde_yaml::to_string(&self.annotations).map_err(|e| e.to_string())?;
        crate::util::durable::write(&self.path, text).map_err(|e| format!("saving {}: {e}", self.path.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg(start: f64, end: f64, text: &str) -> Segment {
        Segment { bag: "play".into(), start, end, instruction: text.into() }
    }

    #[test]
    fn saving_continues_and_checks_name_each_problem() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("a.yaml");
        let durations = BTreeMap::from([("play".to_string(), 30.0)]);
        let mut s = Session::open(&path, durations.clone(), 1.6).unwrap();
        s.replace(vec![seg(1.0, 5.0, "open the microwave"), seg(4.0, 9.0, "move the kettle"), seg(10.0, 10.5, ""), seg(28.0, 31.0, "x")])
            .unwrap();
        let again = Session::open(&path, durations, 1.6).unwrap();
        assert_eq!(again.annotations.segments.len(), 4, "an existing file is continued");
        let f = again.check();
        let has = |i: usize, level: &str, text: &str| f.iter().any(|x| x.segment == i && x.level == level && x.message.contains(text));
        assert!(has(2, "error", "no instruction"), "{f:?}");
        assert!(has(3, "error", "after the recording ends"), "{f:?}");
        assert!(has(2, "warning", "under the model's horizon"), "{f:?}");
        assert!(has(0, "warning", "overlaps segment 1"), "{f:?}");
        assert_eq!(f[0].level, "error");
    }
}
