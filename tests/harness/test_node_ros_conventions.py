"""ROS conventions of the node: parameters readable through the standard parameter services (all of
them in one request, as `ros2 param dump` asks, and replies of 64 kB), and use_sim_time (the node
follows /clock: with simulated stamps it runs only if it uses simulated time)."""

import signal
import time

import node_process
import pytest
from node_topics import NodeTopics
from observer import call_service
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters
from robot import RobotRunner
from test_node import checkpoint, start_node, wait_for  # noqa: F401  (fixture re-use)


@pytest.fixture(scope="module")
def sim_system(playfusion_bin, root, checkpoint):  # noqa: F811
    domain = node_process.fresh_domain()
    node = start_node(
        playfusion_bin, root, checkpoint, domain, "--ros-args", "-r", "__node:=pf_sim", "-r", "__ns:=/lab", "-p", "use_sim_time:=true"
    )
    runner = RobotRunner(sim_time_start=1000.0, topics=NodeTopics(namespace="/lab", node="pf_sim"))
    yield node, runner.robot
    runner.close()
    node.send_signal(signal.SIGINT)
    node.wait(timeout=10)


def test_follows_sim_time_and_exposes_parameters(sim_system):
    node, robot = sim_system
    wait_for(lambda: robot.last_status(), 30, "PolicyStatus")
    robot.say("open the microwave")
    status = wait_for(lambda: (lambda s: s if s and s.state_name == "RUNNING" else None)(robot.last_status()), 30, "RUNNING on sim time")
    assert 1000 <= status.header.stamp.sec < 1100, f"status stamped in simulated time, got {status.header.stamp.sec}"
    client = robot.create_client(GetParameters, "/lab/pf_sim/get_parameters")
    assert client.wait_for_service(timeout_sec=10), "parameter services of the remapped node /lab/pf_sim"
    future = client.call_async(
        GetParameters.Request(names=["control_rate_hz", "sampler", "use_sim_time", "scheduler.tracking_bandwidth_hz"])
    )
    deadline = time.monotonic() + 10
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.05)
    values = future.result().values
    assert values[0].double_value == 100.0
    assert values[1].string_value == "ddim"
    assert values[2].bool_value is True
    assert values[3].double_value == 4.0
    # The node reads its configuration at start-up: `ros2 param set` is refused, with the reason.
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    setter = robot.create_client(SetParameters, "/lab/pf_sim/set_parameters")
    assert setter.wait_for_service(timeout_sec=10)
    future = setter.call_async(
        SetParameters.Request(
            parameters=[Parameter(name="control_rate_hz", value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=500.0))]
        )
    )
    deadline = time.monotonic() + 10
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.05)
    result = future.result().results[0]
    assert not result.successful and "read-only" in result.reason, result
    future = client.call_async(GetParameters.Request(names=["control_rate_hz"]))
    deadline = time.monotonic() + 10
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert future.result().values[0].double_value == 100.0, "unchanged"


def test_every_parameter_at_once_and_a_64_kb_reply_arrive(sim_system):
    """`ros2 param dump` lists the parameters, then gets all of them in one request: its reply is
    fragmented (over one datagram, about 1.3 kB), as is a DescribeParameters of all of them. A
    request naming every parameter 12 times gives a reply over 64 kB; it arrives too, intact."""
    _, robot = sim_system
    names = call_service(robot, ListParameters, "/lab/pf_sim/list_parameters", ListParameters.Request()).result.names
    assert len(names) >= 40 and "workspace.keep_out_planes" in names, names
    values = call_service(robot, GetParameters, "/lab/pf_sim/get_parameters", GetParameters.Request(names=names)).values
    assert len(values) == len(names)
    by_name = dict(zip(names, values))
    assert by_name["control_rate_hz"].double_value == 100.0
    assert by_name["workspace.enabled"].bool_value is False, "the preset's workspace block, as parameters"
    described = call_service(
        robot, DescribeParameters, "/lab/pf_sim/describe_parameters", DescribeParameters.Request(names=names)
    ).descriptors
    assert [d.name for d in described] == list(names)
    assert all(d.description for d in described), [d.name for d in described if not d.description]
    many = list(names) * 12
    big = call_service(robot, DescribeParameters, "/lab/pf_sim/describe_parameters", DescribeParameters.Request(names=many)).descriptors
    size = sum(len(d.name) + len(d.description) + len(d.additional_constraints) + 40 for d in big)
    assert size > 64_000, f"the reply is {size} bytes: ask for more names"
    assert [d.name for d in big] == many and all(d.description == by_name_d.description for d, by_name_d in zip(big, described * 12))
