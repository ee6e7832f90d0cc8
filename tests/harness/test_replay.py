"""Replay in place of hardware (issue 7, first part): `replay.py` plays a recorded bag's camera and
joint-state topics with their timing and publishes each annotated segment's instruction at its start;
the policy node (`playfusion serve`, its own process) plans from it and streams commands within the FR3
limits, and injected faults (dropped and corrupted messages) are counted while it keeps running."""
import os
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

import synthetic_play
from robot import RobotRunner
from test_node import FR3_POS, start_node, wait_for

HARNESS = os.path.dirname(os.path.abspath(__file__))


@pytest.fixture(scope="module")
def recorded(run, tmp_path_factory):
    """Two synthetic play bags and a briefly trained policy on them (FR3 joints, 16x16 camera)."""
    out = tmp_path_factory.mktemp("replay")
    cfg = synthetic_play.generate(out / "bags", episodes=2, image_size=16, seed=11)
    assert run("dataset", "import", "--config", str(cfg), "--out", str(out / "cache")).returncode == 0
    model = os.path.join(HARNESS, "..", "data", "tiny_play_model.yaml")
    (out / "train.yaml").write_text(yaml.safe_dump({"model": model, "dataset": str(out / "cache"), "out_dir": str(out / "run"), "steps": 20, "batch_size": 16,
                                                    "validation": {"fraction": 0.5, "every_steps": 20, "windows": 4}}))
    proc = run("train", "--config", str(out / "train.yaml"))
    assert proc.returncode == 0, proc.stderr
    return out


def test_replayed_play_drives_the_node(playfusion_bin, root, recorded, tmp_path):
    domain = 10 + os.getpid() % 30
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    log = open(tmp_path / "node.log", "w+")
    node = start_node(playfusion_bin, root, recorded / "run" / "checkpoints" / "last.safetensors", domain, log=log)
    runner = RobotRunner(name="replay_observer")
    robot = runner.robot
    robot.publish_joints = robot.publish_images = False  # the replay is the robot
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    bag = recorded / "bags" / "play_000"
    segments = [s for s in yaml.safe_load((recorded / "bags" / "annotations.yaml").read_text())["segments"] if s["bag"] == "play_000"]
    replay = subprocess.Popen([sys.executable, os.path.join(HARNESS, "replay.py"), "--bag", str(bag), "--annotations", str(recorded / "bags" / "annotations.yaml"),
                               "--restamp", "--loop", "--drop-images", "0.2", "--corrupt", "0.15"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        chunks = wait_for(lambda: robot.snapshot(robot.chunks), 40, "a chunk planned from the replay")
        assert chunks[0][1].instruction in {s["instruction"] for s in segments}
        time.sleep(3.0)
        cmds = robot.snapshot(robot.commands)
        t = np.array([c[0] for c in cmds[-200:]])
        q = np.array([c[1].data for c in cmds[-200:]])
        assert 80 < 1 / np.median(np.diff(t)) < 120, "the command stream runs at its 100 Hz"
        lo, hi = np.array(FR3_POS).T
        assert np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9)
        status = robot.snapshot(robot.statuses)[-1][1]
        assert status.rejected_images > 0 and status.rejected_joint_states > 0, "corrupted messages are counted"
        assert node.poll() is None
    finally:
        replay.terminate()
        replay.wait(timeout=10)
        runner.close()
        if node.poll() is None:
            node.send_signal(2)
            node.wait(timeout=15)
        log.seek(0)
        print(log.read()[-3000:])
