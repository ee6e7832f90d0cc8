"""ROS 2 names and parameters the standard way: two nodes under their own namespaces side by side on
one domain, each with its own stand-in robot on relative topics, each following only its own
instruction topic; a params file entry for one node's full name, and `-p` overrides, reach that node's
parameters (read back through the standard parameter service)."""

import signal
import time

import node_process
from node_topics import NodeTopics
from observer import Spinner, wait_for
from rcl_interfaces.srv import GetParameters
from robot import FakeRobot
from test_node import checkpoint, start_node  # noqa: F401  (fixture re-use)
from test_node_safety import state_is


def get_parameters(client_node, fqn, names):
    client = client_node.create_client(GetParameters, f"{fqn}/get_parameters")
    assert client.wait_for_service(timeout_sec=15), f"parameter services of {fqn}"
    future = client.call_async(GetParameters.Request(names=names))
    deadline = time.monotonic() + 10
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.05)
    return future.result().values


def test_two_namespaced_nodes_each_follow_their_own_instruction_topic(playfusion_bin, root, checkpoint, tmp_path):  # noqa: F811
    domain = node_process.fresh_domain()
    params = tmp_path / "arm2.yaml"
    params.write_text(
        "/arm2/playfusion:\n  ros__parameters:\n    status_rate_hz: 5.0\n    control_rate_hz: 200\n/arm1/playfusion:\n"
        "  ros__parameters:\n    status_rate_hz: 20.0\n"
    )
    nodes = [
        start_node(
            playfusion_bin,
            root,
            checkpoint,
            domain,
            "--ros-args",
            "-r",
            f"__ns:=/{arm}",
            "--params-file",
            str(params),
            *(["-p", "control_rate_hz:=50"] if arm == "arm2" else []),
        )
        for arm in ("arm1", "arm2")
    ]
    spin = Spinner(
        lambda: FakeRobot("robot_arm1", topics=NodeTopics(namespace="/arm1")),
        lambda: FakeRobot("robot_arm2", topics=NodeTopics(namespace="/arm2")),
    )
    arm1, arm2 = spin.node, spin.others[0]
    try:
        started = time.monotonic()
        for robot in (arm1, arm2):
            wait_for(state_is(robot, "WAITING_FOR_INSTRUCTION", after=started), 40, f"{robot.topics.node} ready on its own topics")
        sent = arm1.say("open the microwave")
        wait_for(state_is(arm1, "RUNNING", after=sent), 20, "arm1 RUNNING")
        time.sleep(1.5)
        assert len([1 for t, _ in arm1.snapshot(arm1.commands) if t > sent]) > 20, "arm1 streams on /arm1/playfusion/joint_command"
        assert state_is(arm2, "WAITING_FOR_INSTRUCTION")(), "arm2 did not take arm1's instruction"
        assert not [1 for t, _ in arm2.snapshot(arm2.chunks) if t > sent], "arm2 planned nothing"
        v1 = get_parameters(arm1, "/arm1/playfusion", ["status_rate_hz", "control_rate_hz"])
        v2 = get_parameters(arm2, "/arm2/playfusion", ["status_rate_hz", "control_rate_hz"])
        assert (v1[0].double_value, v1[1].double_value) == (20.0, 100.0), "arm1: its file entry, the FR3 default rate"
        assert (v2[0].double_value, v2[1].double_value) == (5.0, 50.0), "arm2: its file entry, then -p"
    finally:
        spin.close()
        for n in nodes:
            n.send_signal(signal.SIGINT)
            n.wait(timeout=15)
