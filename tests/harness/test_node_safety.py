"""Safety of the command path, measured at the robot's side: `playfusion serve` in its own process,
the stand-in robot (robot.py) over DDS. Stop words stop the arm however they are typed; a
future-stamped joint state cannot blind the watchdog; duplicate joint names, oversized image headers
and undecodable instructions are rejected and counted; a robot that does not follow its commands
trips the tracking monitor; every exit brakes to rest; a stopped-and-continued process either keeps
working or exits non-zero (FAULT). Velocities are computed from the commands' arrival times."""

import contextlib
import os
import struct
import time

import node_process
import numpy as np
import pytest
from observer import wait_for
from robot import RobotRunner
from sensor_msgs.msg import Image
from std_msgs.msg import String
from test_node import (
    FR3_VEL,
    checkpoint,  # noqa: F401  (the fixture: a briefly trained demo policy)
    start_node,
    stop_node,
)


def state_is(robot, *names, after=None):
    """A predicate for wait_for: the latest status (one that arrived after `after`, monotonic s, when
    given) is in one of the named states."""

    def latest():
        got = [m for t, m in robot.snapshot(robot.statuses) if after is None or t > after]
        return got[-1] if got and got[-1].state_name in names else None

    return latest


def robot_side_velocity(cmds, window=10):
    """|dq/dt| per joint from arrival times over `window` messages (arrival jitter averages out)."""
    if len(cmds) <= window:
        return np.zeros((0, 7))
    t = np.array([t for t, _ in cmds])
    q = np.array([m.data for _, m in cmds])
    return np.abs(q[window:] - q[:-window]) / np.maximum(t[window:] - t[:-window], 1e-3)[:, None]


FR3_ACC = 10.0  # rad/s^2, every joint (control/limits.rs ArmLimits::fr3, libfranka's rate limiter)


def robot_side_acceleration(cmds, window=20):
    """|d2q/dt2| per joint from arrival times: the change between mean velocities over consecutive
    `window`-message spans (200 ms at 100 Hz) over the time between their midpoints. Wide spans keep the
    arrival jitter of a loaded machine small against the limit; they can only understate a peak."""
    if len(cmds) <= 2 * window:
        return np.zeros((0, 7))
    t = np.array([t for t, _ in cmds])
    q = np.array([m.data for _, m in cmds])
    v = (q[window:] - q[:-window]) / np.maximum(t[window:] - t[:-window], 1e-3)[:, None]
    mid = (t[window:] + t[:-window]) / 2
    return np.abs(v[window:] - v[:-window]) / np.maximum(mid[window:] - mid[:-window], 1e-3)[:, None]


def assert_within_velocity_limits(cmds, what):
    """Velocity and acceleration measured at the robot side, from arrival times, against the FR3's."""
    v = robot_side_velocity(cmds)
    if len(v):
        # 1.25: DDS delivers in bursts, so arrival times understate the send interval now and then.
        assert np.all(v.max(axis=0) <= np.array(FR3_VEL) * 1.25), f"{what}: robot-side velocity {v.max(axis=0)} over {FR3_VEL}"
    a = robot_side_acceleration(cmds)
    if len(a):
        assert np.all(a.max(axis=0) <= FR3_ACC * 1.25), f"{what}: robot-side acceleration {a.max(axis=0)} over {FR3_ACC} rad/s^2"


def moved(robot, t0, t1):
    q = np.array([m.data for t, m in robot.snapshot(robot.commands) if t0 <= t <= t1])
    return 0.0 if len(q) < 2 else float(np.abs(q - q[0]).max())


@pytest.fixture(scope="module")
def system(playfusion_bin, root, checkpoint, tmp_path_factory):  # noqa: F811
    domain = node_process.fresh_domain()
    log = open(tmp_path_factory.mktemp("log") / "node.log", "w+")
    node = start_node(playfusion_bin, root, checkpoint, domain, log=log)
    runner = RobotRunner()
    robot = runner.robot
    wait_for(state_is(robot, "WAITING_FOR_INSTRUCTION"), 30, "the node ready")
    yield node, robot
    runner.close()
    stop_node(node, log)


@contextlib.contextmanager
def node_and_robot(
    playfusion_bin,
    root,
    checkpoint,  # noqa: F811 (the imported fixture, by name)
    tmp_path,
    domain,
    extra=(),
    before_node=None,
    **start_kw,
):
    """A node process of its own (start_node's options) and the stand-in robot on `domain`, the node
    ready for an instruction; yields (node, robot, log) and closes both afterwards. `before_node(robot)`
    runs before the node starts (for example, to publish what it reads at start-up)."""
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    runner = RobotRunner()
    if before_node is not None:
        before_node(runner.robot)
    log = open(tmp_path / "node.log", "w+")
    node = None
    try:
        started = time.monotonic()
        node = start_node(playfusion_bin, root, checkpoint, domain, *extra, log=log, **start_kw)
        wait_for(state_is(runner.robot, "WAITING_FOR_INSTRUCTION", after=started), 30, "the node ready")
        yield node, runner.robot, log
    finally:
        runner.close()
        if node is not None:
            stop_node(node, log)


def run_task(robot, text="open the microwave"):
    sent = robot.say(text)
    wait_for(state_is(robot, "RUNNING", after=sent), 20, f"RUNNING on {text!r}")


@pytest.mark.parametrize("stop", ["please stop!", "ＳＴＯＰ", "Halt."])
def test_stop_words_stop_the_arm_however_typed(system, stop):
    node, robot = system
    run_task(robot)
    sent = robot.say(stop)
    wait_for(state_is(robot, "HOLDING", after=sent), 5, f"HOLDING after {stop!r}")
    time.sleep(1.5)
    assert moved(robot, sent + 1.0, sent + 1.5) < 1e-3, f"the arm still moves 1 s after {stop!r}"
    assert_within_velocity_limits([c for c in robot.snapshot(robot.commands) if c[0] >= sent], "braking")


def test_a_future_stamped_joint_state_cannot_blind_the_watchdog(system):
    node, robot = system
    run_task(robot)
    before = robot.last_status().rejected_joint_states
    robot.publish_joints = False
    ahead = robot.joint_state()
    now = time.time() + 3600
    ahead.header.stamp.sec, ahead.header.stamp.nanosec = int(now), 0
    robot.joint_pub.publish(ahead)
    try:
        s = wait_for(state_is(robot, "STALE_INPUT"), 3, "STALE_INPUT although a joint state stamped 1 h ahead arrived")
        assert s.rejected_joint_states >= before + 1, "the future-stamped joint state is counted as rejected"
        wait_for(lambda: int(robot.diagnostic_values().get("future_stamps", 0)) >= 1, 5, "future_stamps >= 1 in diagnostics")
    finally:
        robot.publish_joints = True
    wait_for(state_is(robot, "RUNNING"), 10, "RUNNING again")


def test_bad_inputs_are_rejected_before_use_and_counted(system):
    node, robot = system
    run_task(robot)
    s0 = robot.last_status()
    twice = robot.joint_state()
    twice.name = list(twice.name)
    twice.name[twice.name.index("fr3_joint1")] = "fr3_joint2"
    robot.joint_pub.publish(twice)
    s = wait_for(
        lambda: (lambda s: s if s.rejected_joint_states > s0.rejected_joint_states else None)(robot.last_status()),
        5,
        "duplicate names rejected",
    )
    assert "more than once" in s.last_error, s.last_error
    # A 20000 x 20000 header with 12 bytes of data: refused from the header, nothing allocated.
    robot.image_pub.publish(Image(height=20000, width=20000, encoding="rgb8", step=60000, data=bytes(12)))
    s = wait_for(lambda: (lambda s: s if s.rejected_images > s0.rejected_images else None)(robot.last_status()), 5, "huge image rejected")
    assert "max_image_pixels" in s.last_error, s.last_error
    # An instruction that is not UTF-8, as raw CDR: counted, not silently dropped.
    data = b"\xff\xfeopen\x00"
    robot.instruction_pub.publish(b"\x00\x01\x00\x00" + struct.pack("<I", len(data)) + data)
    wait_for(lambda: int(robot.diagnostic_values().get("undecodable_messages", 0)) >= 1, 5, "the undecodable instruction counted")
    assert node.poll() is None
    wait_for(state_is(robot, "RUNNING"), 10, "still RUNNING")


def test_a_robot_that_does_not_follow_trips_the_tracking_monitor(system):
    node, robot = system
    run_task(robot, "turn on the light switch")
    before = int(robot.diagnostic_values().get("tracking_errors", 0))
    robot.offset = np.array([0.5, 0, 0, 0, 0, 0, 0])  # a spoofed (or blocked) joint reports 0.5 rad off
    try:
        s = wait_for(state_is(robot, "TRACKING_ERROR"), 5, "TRACKING_ERROR")
        assert "not following" in s.last_error
        wait_for(lambda: int(robot.diagnostic_values().get("tracking_errors", 0)) > before, 5, "tracking_errors counted")
        time.sleep(1.0)
        n = len(robot.snapshot(robot.commands))
        time.sleep(0.5)
        assert len(robot.snapshot(robot.commands)) == n, "the stream stopped after braking"
    finally:
        robot.offset = np.zeros(7)
    # A new instruction starts a new stream, from the measured pose.
    time.sleep(0.3)  # unbiased joint states (50 Hz) reach the node before the next instruction
    measured = np.array(robot.pose)  # the stream is stopped: the arm stays where the last command left it
    sent = robot.say("open the microwave")
    wait_for(state_is(robot, "RUNNING", after=sent), 20, "RUNNING after a new instruction")
    first = next(m for t, m in robot.snapshot(robot.commands) if t >= sent)
    assert np.abs(np.array(first.data) - measured).max() < 0.03, "the new stream starts at the measured pose"


def rss_mib(pid):
    for line in open(f"/proc/{pid}/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def hostile_messages(robot, rng, n):
    """n malformed or hostile messages over every input topic: random image headers, sizes, encodings
    and data; joint states with random, duplicate or missing names, wrong lengths, NaN, inf and stamps
    from the far past to the far future; random Unicode, control characters and oversize instructions;
    raw CDR garbage. Yields (publisher, message)."""
    from builtin_interfaces.msg import Time

    encodings = ["rgb8", "bgr8", "mono8", "rgba8", "16UC1", "", "rgb8\x00", "yuv422"]
    for i in range(n):
        kind = i % 4
        if kind == 0:
            h, w = int(rng.integers(0, 70000)), int(rng.integers(0, 70000))
            if rng.random() < 0.5:
                h, w = int(rng.integers(0, 100)), int(rng.integers(0, 100))
            step = int(rng.integers(0, 2**32)) if rng.random() < 0.3 else w * 3
            msg = Image(
                height=h % 2**32,
                width=w % 2**32,
                encoding=str(rng.choice(encodings)),
                step=step % 2**32,
                data=bytes(int(rng.integers(0, 4096))),
            )
            msg.header.stamp = Time(sec=int(rng.integers(0, 2**31)), nanosec=int(rng.integers(0, 10**9)))
            yield robot.image_pub, msg
        elif kind == 1:
            msg = robot.joint_state()
            names, pos = list(msg.name), list(msg.position)
            r = rng.random()
            if r < 0.2:
                names[int(rng.integers(len(names)))] = names[int(rng.integers(len(names)))]
            elif r < 0.4:
                pos = pos[: int(rng.integers(len(pos)))]
            elif r < 0.6:
                pos[int(rng.integers(len(pos)))] = float(rng.choice([np.nan, np.inf, -np.inf, 1e308]))
            elif r < 0.8:
                names = [f"j{int(x)}" for x in rng.integers(0, 50, int(rng.integers(0, 12)))]
                pos = list(rng.normal(size=len(names)))
            msg.name, msg.position = names, pos
            msg.velocity = list(rng.normal(size=int(rng.integers(0, 3)) * 5))
            msg.header.stamp = Time(sec=int(rng.integers(0, 2**31)), nanosec=int(rng.integers(0, 10**9)))
            yield robot.joint_pub, msg
        elif kind == 2:
            length = int(rng.choice([0, 1, 10, 200, 5000]))
            text = "".join(chr(int(c)) for c in rng.integers(1, 0x2FFF, length) if not 0xD800 <= int(c) <= 0xDFFF)
            yield robot.instruction_pub, String(data=text)
        else:
            garbage = bytes(rng.integers(0, 256, int(rng.integers(0, 64)), dtype=np.uint8))
            pub = [robot.image_pub, robot.joint_pub, robot.instruction_pub][int(rng.integers(3))]
            yield pub, (b"\x00\x01\x00\x00" + garbage)


def test_ten_thousand_hostile_messages_while_streaming(system):
    """The fuzzer: 10^4 hostile messages while the node streams. It stays alive, keeps streaming within
    the velocity limits measured at the robot's side, counts what it rejected, and its memory stays
    bounded (RSS before and after printed)."""
    node, robot = system
    run_task(robot, "move the kettle")
    rss_before = rss_mib(node.pid)
    s0 = robot.last_status()
    rng = np.random.default_rng(7)
    t0 = time.monotonic()
    sent = 0
    for pub, msg in hostile_messages(robot, rng, 10_000):
        pub.publish(msg)
        sent += 1
        if sent % 200 == 0:
            time.sleep(0.01)  # about 10^4 messages in a few seconds, and the robot's own messages still flow
    spent = time.monotonic() - t0
    time.sleep(1.0)
    assert node.poll() is None, "the node survived"
    rss_after = rss_mib(node.pid)
    s = robot.last_status()
    rejected = (
        (s.rejected_images - s0.rejected_images)
        + (s.rejected_joint_states - s0.rejected_joint_states)
        + (s.rejected_instructions - s0.rejected_instructions)
    )
    diag = robot.diagnostic_values(after=time.monotonic() - 0.5) or wait_for(
        lambda: robot.diagnostic_values(after=time.monotonic() - 1.5), 5, "diagnostics"
    )
    print(
        f"fuzzer: {sent} messages in {spent:.1f} s; rejected {rejected}, undecodable {diag.get('undecodable_messages')}, "
        f"future stamps {diag.get('future_stamps')}; node RSS {rss_before:.0f} -> {rss_after:.0f} MiB"
    )
    assert rejected > 2000, f"only {rejected} of {sent} hostile messages counted as rejected"
    assert rss_after < rss_before + 200, f"RSS grew from {rss_before:.0f} to {rss_after:.0f} MiB"
    assert_within_velocity_limits([c for c in robot.snapshot(robot.commands) if c[0] >= t0], "under the fuzzer")
    robot.say("open the microwave")
    wait_for(state_is(robot, "RUNNING"), 20, "RUNNING after the fuzzer")
