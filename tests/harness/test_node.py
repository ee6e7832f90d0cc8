"""The policy node for real: `playfusion serve` in its own process, a stand-in robot (robot.py) over DDS.
Checks what a user relies on: nothing is sent before an instruction, then the command stream at its
rate within the FR3 limits, chunks, trajectories, status and diagnostics with the right names and types;
bad messages are counted, not fatal; the watchdog holds on frozen joint states; clean shutdown."""

import signal
import subprocess
import time

import node_process
import numpy as np
import pytest
from node_topics import NodeTopics
from observer import wait_for
from robot import ARM, HOME, RobotRunner
from sensor_msgs.msg import Image
from std_msgs.msg import String

FR3_POS = [
    (-2.7437, 2.7437),
    (-1.7837, 1.7837),
    (-2.9007, 2.9007),
    (-3.0421, -0.1518),
    (-2.8065, 2.8065),
    (0.5445, 4.5169),
    (-3.0159, 3.0159),
]
FR3_VEL = [2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26]


@pytest.fixture(scope="module")
def checkpoint(run, tmp_path_factory):
    out = tmp_path_factory.mktemp("policy")
    proc = run("demo", "--model", "tests/data/tiny_model.yaml", "--steps", "40", "--batch", "8", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    return out / "demo_policy.safetensors"


def start_node(playfusion_bin, root, checkpoint, domain, *extra, log=None, config="config/node/franka_fr3.yaml", env_extra=None):
    """node_process.start_node with this file's defaults: `extra` is serve options and `--ros-args ...`."""
    del playfusion_bin  # serve.sh runs the same release build (conftest.playfusion_bin checks it exists)
    args = list(map(str, extra))
    ros = args[args.index("--ros-args") + 1 :] if "--ros-args" in args else []
    serve = args[: args.index("--ros-args")] if "--ros-args" in args else args
    return node_process.start_node(checkpoint, root / config, *serve, ros_args=ros, domain=domain, log=log, env_extra=env_extra)


@pytest.fixture(scope="module")
def system(playfusion_bin, root, checkpoint, tmp_path_factory):
    domain = node_process.fresh_domain()
    log = open(tmp_path_factory.mktemp("log") / "node.log", "w+")
    # The stand-in robot reports its last command as its pose from a Python thread, which a loaded machine
    # can starve for a few hundred ms: past the FR3 preset's 300 ms tracking window, the node rightly
    # stops the arm with TRACKING_ERROR. This module checks the stream; test_node_safety.py checks tracking.
    tolerant = ["-p", "tracking.max_duration_ms:=2000"]
    node = start_node(playfusion_bin, root, checkpoint, domain, "--ros-args", "-r", "__node:=pf_under_test", *tolerant, log=log)
    runner = RobotRunner(topics=NodeTopics(node="pf_under_test"))
    yield node, runner.robot
    runner.close()
    stop_node(node, log)


def stop_node(node, log):
    """SIGINT (if still running), then the tail of its log for a failing test's report."""
    node_process.stop_node(node, timeout=10)
    log.seek(0)
    print(log.read()[-4000:])


def test_waits_for_an_instruction_then_streams_within_limits(system):
    node, robot = system
    wait_for(lambda: robot.last_status(), 30, "PolicyStatus")
    wait_for(lambda: robot.last_status().state_name == "WAITING_FOR_INSTRUCTION", 15, "fresh observations")
    assert robot.snapshot(robot.commands) == [], "nothing is commanded before an instruction"
    robot.say("open the microwave")
    wait_for(lambda: len(robot.snapshot(robot.chunks)) >= 2, 30, "two action chunks")
    t0 = time.monotonic()
    time.sleep(3.0)
    arrivals = [t - t0 for t, _ in robot.snapshot(robot.commands) if t >= t0]
    # The command topic keeps only the last sample (reliable, keep last 1), so a receiver starved of CPU
    # for a moment on a loaded machine loses the commands of that moment. The node's rate is the
    # receiver's in its best second of three; a node that streamed slow would be slow in every second.
    per_second = [sum(1 for t in arrivals if s <= t < s + 1) for s in range(3)]
    assert 80 <= max(per_second) <= 120, f"command stream at {per_second} messages in three seconds, configured 100 Hz"
    q = np.array([m.data for _, m in robot.snapshot(robot.commands)])
    assert q.shape[1] == 7
    for j, (lo, hi) in enumerate(FR3_POS):
        assert q[:, j].min() >= lo and q[:, j].max() <= hi
    # Consecutive received commands (some may be lost in transport) never move faster than the limit.
    step = np.abs(np.diff(q, axis=0)).max(axis=0)
    assert np.all(step <= np.array(FR3_VEL) * 3 / 100), f"per-message steps {step}"
    first = q[0]
    assert np.abs(first - np.array(HOME)).max() < 0.03, "the first command starts at the measured pose"
    chunk = robot.snapshot(robot.chunks)[-1][1]
    assert chunk.instruction == "open the microwave" and list(chunk.joint_names) == ARM
    assert chunk.horizon == 16 and chunk.action_dim == 8 and len(chunk.actions) == 16 * 8
    dims = [(d.label, d.size, d.stride) for d in chunk.actions_layout.dim]
    assert dims == [("step", 16, 128), ("action", 8, 8)], "actions carry their row-major layout"
    assert robot.last_status().header.stamp.sec > 0, "PolicyStatus has a std_msgs/Header"
    assert 0 <= chunk.language_code < 32 and len(chunk.unet_codes) == 4 and chunk.inference_time.sec + chunk.inference_time.nanosec > 0
    assert robot.snapshot(robot.trajectories) == [], "output: stream sends no trajectory (test_node_safety covers output: both)"
    status = robot.last_status()
    assert status.state_name == "RUNNING" and status.chunks_planned >= 2 and status.instruction == "open the microwave"
    diag = wait_for(lambda: robot.snapshot(robot.diagnostics), 5, "diagnostics")[-1][1]
    assert diag.status[0].name == "playfusion: policy"
    assert {kv.key for kv in diag.status[0].values} >= {"chunks_planned", "rejected_images", "watchdog_holds", "checkpoint"}
    assert diag.status[0].hardware_id == "fr3 arm via /pf_under_test", "the robot and the node, not a file path"
    assert robot.snapshot(robot.gripper), "gripper command published"


def test_bad_messages_are_counted_and_the_node_keeps_running(system):
    node, robot = system
    robot.say("turn on the light switch")
    before = robot.last_status()
    bad = Image(height=4, width=4, encoding="rgba16", step=32, data=bytes(128))
    robot.image_pub.publish(bad)
    truncated = Image(height=48, width=64, encoding="rgb8", step=192, data=bytes(100))
    robot.image_pub.publish(truncated)
    missing = robot.joint_state()
    missing.name = list(missing.name)[:-4] + ["x", "y", "z", "w"]
    robot.joint_pub.publish(missing)
    nan = robot.joint_state(positions=[float("nan")] + HOME[1:])
    robot.joint_pub.publish(nan)
    short = robot.joint_state()
    short.position = list(short.position)[:-1]
    robot.joint_pub.publish(short)
    robot.instruction_pub.publish(String(data="open\x1b[31m the door"))
    robot.instruction_pub.publish(String(data="x" * 1_000_000))
    s = wait_for(
        lambda: (
            lambda s: (
                s
                if s.rejected_images >= before.rejected_images + 2
                and s.rejected_joint_states >= before.rejected_joint_states + 3
                and s.rejected_instructions >= before.rejected_instructions + 2
                else None
            )
        )(robot.last_status()),
        10,
        "rejections counted",
    )
    assert s.last_error, "the last error is reported"
    # A burst of 1000 instructions in a second: the node stays up and follows the last one.
    for i in range(1000):
        robot.instruction_pub.publish(String(data=f"move the kettle {i % 7}"))
        time.sleep(0.001)
    robot.say("move the kettle")
    wait_for(lambda: (robot.last_status().instruction == "move the kettle") or None, 10, "the last instruction")
    wait_for(lambda: any(m.instruction == "move the kettle" for _, m in robot.snapshot(robot.chunks)), 10, "a chunk for it")
    assert node.poll() is None, "node still running"
    n = len(robot.snapshot(robot.commands))
    time.sleep(0.5)
    assert len(robot.snapshot(robot.commands)) > n + 30, "command stream continues"


def test_watchdog_holds_on_frozen_joint_states_and_resumes(system):
    node, robot = system
    robot.say("slide the cabinet open")
    before = robot.last_status().watchdog_holds
    robot.publish_joints = False
    s = wait_for(lambda: (lambda s: s if s.state_name == "STALE_INPUT" else None)(robot.last_status()), 5, "STALE_INPUT")
    assert s.watchdog_holds >= before + 1
    time.sleep(1.0)
    q = np.array([m.data for _, m in robot.snapshot(robot.commands)[-20:]])
    assert np.abs(np.diff(q, axis=0)).max() < 1e-3, "held at rest while inputs are stale"
    robot.publish_joints = True
    wait_for(lambda: robot.last_status().state_name == "RUNNING" or None, 10, "RUNNING again")


def test_a_publisher_that_vanishes_and_returns(system, root):
    """The sensors move to another process, which is killed (SIGKILL) and restarted: the node holds on
    stale input, counts it, keeps running, and resumes on the new publisher's data."""
    import sys

    node, robot = system
    robot.say("open the microwave")
    robot.publish_joints = robot.publish_images = False
    start = lambda: subprocess.Popen([sys.executable, str(root / "tests" / "harness" / "sensor_process.py")], cwd=root)
    sensors = start()
    try:
        wait_for(lambda: robot.last_status().state_name == "RUNNING" or None, 20, "RUNNING on the other process's data")
        before = robot.last_status().watchdog_holds
        sensors.kill()
        sensors.wait(timeout=10)
        s = wait_for(lambda: (lambda s: s if s.state_name == "STALE_INPUT" else None)(robot.last_status()), 5, "STALE_INPUT")
        assert s.watchdog_holds >= before + 1
        sensors = start()
        wait_for(lambda: robot.last_status().state_name == "RUNNING" or None, 20, "RUNNING after the restart")
        assert node.poll() is None, "the node kept running"
    finally:
        sensors.kill()
        sensors.wait(timeout=10)
        robot.publish_joints = robot.publish_images = True
    wait_for(lambda: robot.last_status().state_name == "RUNNING" or None, 10, "RUNNING on the in-process robot again")


def test_stop_holds_position(system):
    node, robot = system
    robot.say("stop")
    wait_for(lambda: robot.last_status().state_name == "HOLDING" or None, 5, "HOLDING")
    time.sleep(1.0)
    q = np.array([m.data for _, m in robot.snapshot(robot.commands)[-20:]])
    assert np.abs(np.diff(q, axis=0)).max() < 1e-3


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_clean_shutdown_on_signals(playfusion_bin, root, checkpoint, sig, tmp_path):
    log = open(tmp_path / "node.log", "w+")
    node = start_node(playfusion_bin, root, checkpoint, 90 + int(sig), log=log)
    # The signal handlers are installed once the node is up (a signal before that ends start-up at once).
    wait_for(lambda: "up on ROS domain" in (tmp_path / "node.log").read_text() or node.poll() is not None, 60, "the node to come up")
    time.sleep(1)
    assert node.poll() is None, (tmp_path / "node.log").read_text()[-2000:]
    node.send_signal(sig)
    assert node.wait(timeout=10) == 0, (tmp_path / "node.log").read_text()[-2000:]


def test_bad_checkpoint_or_config_stops_before_ros(run, tmp_path, checkpoint):
    cut = tmp_path / "cut.safetensors"
    cut.write_bytes(checkpoint.read_bytes()[:1000])
    p = run("serve", "--config", "config/node/franka_fr3.yaml", "--checkpoint", str(cut), "--run-for-s", "5")
    assert p.returncode != 0 and "cut.safetensors" in p.stderr
    bad = tmp_path / "node.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    control_rate_hz: 5000\n")
    p = run("serve", "--config", str(bad), "--checkpoint", str(checkpoint), "--run-for-s", "5")
    assert p.returncode != 0 and "control_rate_hz" in p.stderr and "1..=1000" in p.stderr
    # An FR3-trained checkpoint on the Panda preset: refused at start-up with both joint lists.
    p = run("serve", "--config", "config/node/panda.yaml", "--checkpoint", str(checkpoint), "--run-for-s", "5")
    assert p.returncode != 0 and "fr3_joint1" in p.stderr and "panda_joint1" in p.stderr and "same order" in p.stderr, p.stderr[-2000:]
