"""rosbag2 reading: bags written by the Python `rosbags` library (MCAP and sqlite3; raw and compressed
images, joint states, commands) are read by `playfusion dataset inspect` with the right topics, types,
counts, rates, spans and contents; a truncated or foreign file is refused with a message naming it."""

import json

import numpy as np
import pytest
from play_bag import PlayBag
from rosbags.rosbag2 import StoragePlugin

T0 = 1_700_000_000 * 10**9
ARM = [f"fr3_joint{i}" for i in range(1, 8)]


def write_bag(path, plugin):
    """3 s of play: 30 raw images (10 Hz), 30 PNG images, 150 joint states (50 Hz), 30 commands."""
    with PlayBag(path, topics=("camera", "camera_png", "joint_states", "joint_command"), storage=plugin) as bag:
        for k in range(150):
            t = T0 + k * 20_000_000
            bag.joint_state(t, ARM + ["fr3_finger_joint1", "fr3_finger_joint2"], [0.01 * k] + [0.0] * 6 + [0.02, 0.02])
            if k % 5 == 0:
                pixels = np.full((24, 32, 3), k, dtype=np.uint8)
                bag.image(t, pixels, frame_id="")
                bag.png(t, pixels, frame_id="")
                bag.joint_command(t, np.arange(7))


@pytest.mark.parametrize("plugin", [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_inspect_reads_both_storage_formats(run, tmp_path, plugin):
    bag = tmp_path / f"play_{plugin.name.lower()}"
    write_bag(bag, plugin)
    proc = run("dataset", "inspect", "--json", str(bag))
    assert proc.returncode == 0, proc.stderr
    report = json.loads(proc.stdout)[0]
    topics = {t["name"]: t for t in report["topics"]}
    assert abs(report["duration_s"] - 2.98) < 1e-6
    js = topics["/joint_states"]
    assert js["type_name"] == "sensor_msgs/msg/JointState" and js["count"] == 150 and js["undecodable"] == 0
    assert abs(js["rate_hz"] - 50.0) < 1e-6
    assert js["detail"] == ",".join(ARM + ["fr3_finger_joint1", "fr3_finger_joint2"])
    raw = topics["/camera/image_raw"]
    assert raw["count"] == 30 and raw["detail"] == "32x24 rgb8" and abs(raw["rate_hz"] - 10.0) < 1e-6
    assert topics["/camera/image_raw/compressed"]["detail"] == "png"
    assert topics["/playfusion/joint_command"]["detail"] == "7 values"
    # The single storage file works too.
    single = next(bag.glob("*.mcap")) if plugin == StoragePlugin.MCAP else next(bag.glob("*.db3"))
    proc = run("dataset", "inspect", "--json", str(single))
    assert proc.returncode == 0, proc.stderr
    assert sum(t["count"] for t in json.loads(proc.stdout)[0]["topics"]) == 240


def test_truncated_and_foreign_files_are_refused_with_their_name(run, tmp_path):
    bag = tmp_path / "play"
    write_bag(bag, StoragePlugin.MCAP)
    mcap = next(bag.glob("*.mcap"))
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    proc = run("dataset", "inspect", str(cut))
    assert proc.returncode != 0 and "cut.mcap" in proc.stderr and "truncated or corrupt" in proc.stderr
    foreign = tmp_path / "notes.txt"
    foreign.write_text("hello")
    proc = run("dataset", "inspect", str(foreign))
    assert proc.returncode != 0 and "notes.txt" in proc.stderr and "not a rosbag2 recording" in proc.stderr
    empty_dir = tmp_path / "empty"
    empty_dir.mkdir()
    proc = run("dataset", "inspect", str(empty_dir))
    assert proc.returncode != 0 and "metadata.yaml" in proc.stderr


def test_annotations_are_checked_against_the_bags(run, tmp_path):
    bag = tmp_path / "play_0"
    write_bag(bag, StoragePlugin.MCAP)
    good = tmp_path / "annotations.yaml"
    good.write_text(
        "segments:\n  - {bag: play_0, start: 0.0, end: 1.5, instruction: open the microwave}\n"
        "  - {bag: play_0, start: 1.0, end: 2.9, instruction: open the microwave and then switch on the light}\n"
    )
    proc = run("dataset", "inspect", str(bag), "--annotations", str(good))
    assert proc.returncode == 0, proc.stderr
    assert "2 segments, 2 distinct instructions" in proc.stderr
    bad = tmp_path / "late.yaml"
    bad.write_text("segments:\n  - {bag: play_0, start: 2.0, end: 31.2, instruction: turn on the light}\n")
    proc = run("dataset", "inspect", str(bag), "--annotations", str(bad))
    assert proc.returncode != 0 and "late.yaml segment 0: ends at 31.2 s, after the end of bag 'play_0' at 3.0 s" in proc.stderr
    empty = tmp_path / "empty.yaml"
    empty.write_text("segments:\n  - {bag: play_0, start: 0.0, end: 1.0, instruction: ''}\n")
    proc = run("dataset", "inspect", str(bag), "--annotations", str(empty))
    assert proc.returncode != 0 and "empty instruction" in proc.stderr


def dataset_config(tmp_path, bag_name="play_0", **overrides):
    cfg = {
        "bags": [bag_name],
        "annotations": "annotations.yaml",
        "cameras": {"front": {"topic": "/camera/image_raw", "height": 12, "width": 16}},
        "joint_states_topic": "/joint_states",
        "command_topic": "/playfusion/joint_command",
        "gripper_command_topic": None,
        "arm_joint_names": ARM,
        "gripper_joint_names": ["fr3_finger_joint1", "fr3_finger_joint2"],
        "dt_s": 0.1,
    }
    cfg.update(overrides)
    (tmp_path / "annotations.yaml").write_text(
        f"segments:\n  - {{bag: {bag_name}, start: 0.5, end: 1.5, instruction: open the microwave}}\n"
    )
    path = tmp_path / "dataset.yaml"
    path.write_text(json.dumps(cfg))  # JSON is YAML
    return path


@pytest.mark.parametrize("plugin", [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_import_aligns_resamples_and_caches_exactly(run, tmp_path, plugin):
    write_bag(tmp_path / "play_0", plugin)
    out = tmp_path / "cache"
    proc = run("dataset", "import", "--config", str(dataset_config(tmp_path)), "--out", str(out), "--json")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)[0]
    assert summary["steps"] == 30 and summary["segments"] == 1
    assert abs(summary["rates_hz"]["/joint_states"] - 50.0) < 1e-6
    index = json.loads((out / "dataset.json").read_text())
    assert index["episodes"] == ["play_0"] and index["state_dim"] == 8 and index["action_dim"] == 8
    states = np.fromfile(out / "play_0" / "states.f32", dtype="<f4").reshape(30, 8)
    # joint 1 moves 0.01 rad per 20 ms joint state: 0.05 rad per 0.1 s step; fingers sum to 0.04 m.
    np.testing.assert_allclose(states[:, 0], 0.05 * np.arange(30), atol=1e-6)
    np.testing.assert_allclose(states[:, 7], 0.04, atol=1e-7)
    actions = np.fromfile(out / "play_0" / "actions.f32", dtype="<f4").reshape(30, 8)
    np.testing.assert_allclose(actions[:, :7], np.tile(np.arange(7), (30, 1)))
    np.testing.assert_allclose(actions[:, 7], 0.04, atol=1e-7)  # no gripper command: measured width
    frames = np.fromfile(out / "play_0" / "camera_front.u8", dtype=np.uint8).reshape(30, 12, 16, 3)
    # frame k (pixel value 5k) is the newest at or before step k; resizing a flat image keeps its value.
    assert [int(f[0, 0, 0]) for f in frames] == [5 * k for k in range(30)]
    ep = json.loads((out / "play_0" / "index.json").read_text())
    assert ep["segments"] == [{"start": 5, "end": 15, "instruction": "open the microwave"}]


def test_import_refuses_bad_inputs_with_bag_topic_and_time(run, tmp_path):
    write_bag(tmp_path / "play_0", StoragePlugin.MCAP)
    out = tmp_path / "cache"
    cfg = dataset_config(tmp_path, cameras={"front": {"topic": "/camera/missing", "height": 12, "width": 16}})
    proc = run("dataset", "import", "--config", str(cfg), "--out", str(out))
    assert proc.returncode != 0 and "bag play_0: topic /camera/missing is missing" in proc.stderr
    cfg = dataset_config(tmp_path, arm_joint_names=ARM[:6] + ["panda_joint7"])
    proc = run("dataset", "import", "--config", str(cfg), "--out", str(out))
    assert (
        proc.returncode != 0 and "bag play_0 topic /joint_states at 0.000 s" in proc.stderr and "lacks joint 'panda_joint7'" in proc.stderr
    )
    cfg = dataset_config(tmp_path, cameras={"front": {"topic": "/camera/image_raw/compressed", "height": 12, "width": 16}})
    proc = run("dataset", "import", "--config", str(cfg), "--out", str(out))
    assert proc.returncode == 0, "compressed PNG frames decode: " + proc.stderr
    cfg = dataset_config(tmp_path)
    (tmp_path / "annotations.yaml").write_text("segments:\n  - {bag: play_0, start: 1.0, end: 31.2, instruction: turn on the light}\n")
    proc = run("dataset", "import", "--config", str(cfg), "--out", str(out))
    assert proc.returncode != 0 and "annotations.yaml segment 0: ends at 31.2 s, after the end of bag 'play_0' at 3.0 s" in proc.stderr
    # An image whose size changes mid-recording.
    bag = tmp_path / "resized"
    with PlayBag(bag, topics=("camera", "joint_states", "joint_command")) as w:
        for k, (h, wd) in enumerate([(24, 32), (24, 32), (48, 64)]):
            w.image(T0 + k * 100_000_000, np.zeros((h, wd, 3), dtype=np.uint8), frame_id="")
        for k in range(3):
            w.joint_state(T0 + k * 100_000_000, ARM + ["fr3_finger_joint1", "fr3_finger_joint2"], np.zeros(9))
            w.joint_command(T0 + k * 100_000_000, np.zeros(7))
    cfg = dataset_config(tmp_path, bag_name="resized", bags=["resized"])
    (tmp_path / "annotations.yaml").write_text("segments:\n  - {bag: resized, start: 0.0, end: 0.1, instruction: x}\n")
    proc = run("dataset", "import", "--config", str(cfg), "--out", str(out))
    assert proc.returncode != 0 and "at 0.200 s: image size changed from 32x24 to 64x48" in proc.stderr, proc.stderr
