//! The dataset cache read back through memory maps, and the training windows indexed from it.

use playfusion::data::cache::{DatasetIndex, Episode, EpisodeWriter, SegmentSteps};
use playfusion::data::config::{CameraStream, DatasetConfig};
use playfusion::data::windows::{action_steps, enumerate, observation_steps};
use std::collections::BTreeMap;

#[test]
fn cache_round_trip_and_windows() {
    let dir = tempfile::tempdir().unwrap();
    let config = DatasetConfig {
        bags: vec!["b".into()],
        annotations: "a.yaml".into(),
        cameras: BTreeMap::from([("front".to_string(), CameraStream { topic: "/c".into(), height: 2, width: 2 })]),
        joint_states_topic: "/j".into(),
        command_topic: "/cmd".into(),
        gripper_command_topic: None,
        arm_joint_names: vec!["a".into()],
        gripper_joint_names: vec![],
        dt_s: 0.1,
    };
    let states: Vec<Vec<f64>> = (0..10).map(|k| vec![k as f64, 0.5]).collect();
    let actions: Vec<Vec<f64>> = (0..10).map(|k| vec![k as f64 + 0.25, 0.5]).collect();
    let images = BTreeMap::from([("front".to_string(), (0..10).map(|k| vec![k as u8; 12]).collect::<Vec<_>>())]);
    let segments = vec![
        SegmentSteps { start: 2, end: 4, instruction: "open".into() },
        SegmentSteps { start: 4, end: 5, instruction: "open and close".into() },
    ];
    let mut w = EpisodeWriter::new(dir.path()).unwrap();
    w.write("b", &(&config).into(), &states, &actions, &images, &segments, 100.0).unwrap();
    w.finish().unwrap();
    let index = DatasetIndex::open(dir.path()).unwrap();
    assert_eq!(index.episodes, vec!["b".to_string()]);
    let ep = Episode::open(&index, dir.path(), "b").unwrap();
    assert_eq!(ep.state(3), vec![3.0, 0.5]);
    assert_eq!(ep.action(9), vec![9.25, 0.5]);
    assert_eq!(ep.image("front", 7, 12), &[7u8; 12][..]);
    // A truncated file is refused when the episode opens, naming it and what to do.
    let cut = dir.path().join("b").join("actions.f32");
    let bytes = std::fs::read(&cut).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() - 4]).unwrap();
    let err = Episode::open(&index, dir.path(), "b").err().expect("a short actions.f32 is refused").to_string();
    assert!(err.contains("actions.f32") && err.contains("import the dataset again"), "{err}");
    std::fs::write(&cut, &bytes).unwrap();
    let windows = enumerate(0, &ep);
    assert_eq!(windows.len(), 5, "3 steps of one segment + 2 of the overlapping one");
    assert_eq!(windows.iter().filter(|w| w.step == 4).count(), 2, "an overlapped step carries both instructions");
    assert!(windows.iter().all(|w| (2..=5).contains(&w.step)), "unannotated play gives no windows");
    assert_eq!(observation_steps(2, 2), vec![1, 2]);
    assert_eq!(action_steps(8, 4, ep.index.steps), vec![8, 9, 9, 9]);
}
