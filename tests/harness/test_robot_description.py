"""Joint limits from the robot's description (control/robot_description.rs), over real DDS: a URDF in a
params file (`robot_description`, as robot_state_publisher holds it) with a 0.05 rad/s velocity limit on
every arm joint makes the node command nothing faster, measured on the commands the stand-in robot
received, and says at start-up where it narrowed the built-in FR3 table. A description that lacks one
of the arm's joints stops start-up with a message naming it. The same URDF published on the
`robot_description` topic (transient local, as robot_state_publisher does) narrows the limits the same
way, and waiting for it with nothing published stops start-up with what to do."""

import re
import time

import node_process
import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from test_node import checkpoint  # noqa: F401  (the fixture: a briefly trained demo policy)
from test_node_safety import node_and_robot, run_task

FIXTURES = __import__("pathlib").Path(__file__).resolve().parents[1] / "data" / "robot_description"
SLOW = 0.05  # rad/s


def slow_urdf(drop=None):
    urdf = re.sub(r'velocity="[0-9.]+"', f'velocity="{SLOW}"', (FIXTURES / "fr3.urdf").read_text())
    if drop:
        urdf = re.sub(rf'<joint name="{drop}".*?</joint>', "", urdf, flags=re.S)
    return urdf


def slow_fr3(tmp_path, drop=None):
    urdf = slow_urdf(drop)
    body = "\n".join("      " + line for line in urdf.splitlines())
    path = tmp_path / "description.yaml"
    path.write_text(f"/**:\n  ros__parameters:\n    robot_description: |\n{body}\n")
    return path


def publish_description(robot):
    """robot_state_publisher's way: std_msgs/String on /robot_description, reliable, transient local."""
    qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    robot.description_pub = robot.create_publisher(String, "/robot_description", qos)
    robot.description_pub.publish(String(data=slow_urdf()))


@pytest.mark.parametrize("source", ["parameter", "topic"])
def test_a_urdf_velocity_limit_narrows_what_the_node_commands(playfusion_bin, root, checkpoint, tmp_path, source):  # noqa: F811
    if source == "parameter":
        extra, before = ["--ros-args", "--params-file", str(slow_fr3(tmp_path))], None
    else:
        extra, before = ["--ros-args", "-p", "robot_description_wait_s:=20"], publish_description
    with node_and_robot(playfusion_bin, root, checkpoint, tmp_path, node_process.fresh_domain(), extra=extra, before_node=before) as (
        _,
        robot,
        log,
    ):
        t0 = time.monotonic()
        run_task(robot)
        time.sleep(3.0)
        q = np.array([m.data for t, m in robot.snapshot(robot.commands) if t > t0])
        log.flush()
        text = open(log.name).read()
    assert len(q) > 200
    v = np.abs(np.diff(q, axis=0)).max(axis=0) * 100.0  # the FR3 preset's 100 Hz command period
    assert np.all(v <= SLOW * (1 + 1e-6)), f"commanded velocity {v} over the URDF's {SLOW} rad/s"
    assert v.max() > 0.6 * SLOW, f"the policy barely moved ({v}): the limit was not exercised"
    assert "fr3_joint1 velocity: built-in 2.62, robot_description 0.05; using 0.05 (robot_description)" in text, text[-3000:]


def test_a_description_without_an_arm_joint_stops_start_up(run, checkpoint, tmp_path):  # noqa: F811
    params = slow_fr3(tmp_path, drop="fr3_joint4")
    p = run(
        "serve",
        "--config",
        "config/node/franka_fr3.yaml",
        "--checkpoint",
        str(checkpoint),
        "--run-for-s",
        "5",
        "--ros-args",
        "--params-file",
        str(params),
    )
    assert p.returncode != 0 and "no joint fr3_joint4" in p.stderr and "arm_joint_names" in p.stderr, p.stderr[-2000:]
    assert "up on ROS domain" not in p.stderr, "it stops before any ROS entity exists"


def test_waiting_for_a_description_that_never_comes_stops_start_up(run, checkpoint):  # noqa: F811
    p = run(
        "serve",
        "--config",
        "config/node/franka_fr3.yaml",
        "--checkpoint",
        str(checkpoint),
        "--run-for-s",
        "5",
        "--ros-args",
        "-p",
        "robot_description_wait_s:=1",
    )
    assert p.returncode != 0 and "no URDF on /robot_description within robot_description_wait_s 1" in p.stderr, p.stderr[-2000:]
    assert "robot_state_publisher" in p.stderr and "up on ROS domain" not in p.stderr, p.stderr[-2000:]
