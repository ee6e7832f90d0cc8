"""Parameters that change while the node runs (src/ros/live_parameters.rs), through the standard
SetParameters service as `ros2 param set` calls it: `max_obs_age_ms` takes effect at once (1 ms makes
every observation stale, so the watchdog holds the arm; 500 lets it run again), a new blend mode applies
from the next chunk on, each change is announced on /parameter_events, and a value out of range is
refused with the reason and changes nothing. `ros2 param describe`, `list` and `get` (the same
services, called as ros2cli calls them) show each parameter's type, description, range and read-only
flag."""

import time

import node_process
from observer import wait_for
from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters, SetParametersAtomically
from test_node import checkpoint  # noqa: F401  (the fixture: a briefly trained demo policy)
from test_node_safety import node_and_robot, run_task, state_is


def call(robot, service_type, name, request):
    """One call of the node's service `name`, as ros2cli makes it (the robot's executor spins)."""
    client = robot.create_client(service_type, f"/playfusion/{name}")
    assert client.wait_for_service(timeout_sec=10), f"/playfusion/{name} is offered"
    future = client.call_async(request)
    deadline = time.monotonic() + 10
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert future.done(), f"/playfusion/{name} answered within 10 s"
    return future.result()


def value(v):
    return (
        ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(v))
        if not isinstance(v, str)
        else ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=v)
    )


def set_parameter(robot, name, v):
    return call(robot, SetParameters, "set_parameters", SetParameters.Request(parameters=[Parameter(name=name, value=value(v))])).results[0]


def test_the_watchdog_age_and_the_blend_change_while_running(playfusion_bin, root, checkpoint, tmp_path):  # noqa: F811
    # inference_delay_ms: inpaint then freezes >= 2 steps of every later chunk. The tracking monitor is off:
    # this test is about the live parameters, and a stand-in robot lagging its command on a loaded machine
    # would end the stream (TRACKING_ERROR) just when the test waits for the watchdog's hold.
    params = ["--ros-args", "-p", "inference_delay_ms:=200", "-p", "tracking.enabled:=false"]
    with node_and_robot(playfusion_bin, root, checkpoint, tmp_path, node_process.fresh_domain(), extra=params) as (_, robot, _):
        events = []
        robot.create_subscription(ParameterEvent, "/parameter_events", events.append, 10)
        run_task(robot)
        t = time.monotonic()
        wait_for(lambda: len([m for s, m in robot.snapshot(robot.chunks) if s > t]) >= 3, 20, "chunks under inpaint")
        assert max(m.frozen_steps for s, m in robot.snapshot(robot.chunks) if s > t) >= 2

        r = set_parameter(robot, "max_obs_age_ms", 0.0)
        assert not r.successful and "1..=60000" in r.reason, r
        r = set_parameter(robot, "max_obs_age_ms", 1.0)
        assert r.successful, r.reason
        wait_for(state_is(robot, "HOLDING", "STALE_INPUT", after=time.monotonic()), 10, "the watchdog holding at 1 ms")
        assert set_parameter(robot, "max_obs_age_ms", 500.0).successful
        wait_for(state_is(robot, "RUNNING", after=time.monotonic()), 15, "running again at 500 ms")

        r = set_parameter(robot, "scheduler.blend.mode", "linear")
        assert r.successful, r.reason
        t = time.monotonic() + 0.5  # the chunk planned before the change may still arrive
        wait_for(lambda: len([m for s, m in robot.snapshot(robot.chunks) if s > t]) >= 3, 20, "chunks under linear")
        assert all(m.frozen_steps == 0 for s, m in robot.snapshot(robot.chunks) if s > t), "linear freezes nothing"
        changed = {p.name for e in events for p in e.changed_parameters if e.node == "/playfusion"}
        assert {"max_obs_age_ms", "scheduler.blend.mode"} <= changed, changed
        r = set_parameter(robot, "control_rate_hz", 500.0)
        assert not r.successful and "read-only" in r.reason


def test_describe_list_and_get_show_types_ranges_descriptions_and_read_only(playfusion_bin, root, checkpoint, tmp_path):  # noqa: F811
    with node_and_robot(playfusion_bin, root, checkpoint, tmp_path, node_process.fresh_domain()) as (_, robot, _):
        names = ["control_rate_hz", "realtime_priority", "max_obs_age_ms", "scheduler.blend.mode", "robot", "no_such_parameter"]
        # A few names per call: a reply over about 1.3 kB does not reach rclpy from RustDDS (docs/known-limits.md "Known limits").
        d = {
            x.name: x
            for part in (names[:3], names[3:])
            for x in call(robot, DescribeParameters, "describe_parameters", DescribeParameters.Request(names=part)).descriptors
        }
        rate = d["control_rate_hz"]
        assert rate.type == ParameterType.PARAMETER_DOUBLE and rate.read_only and "rate" in rate.description, rate
        assert (rate.floating_point_range[0].from_value, rate.floating_point_range[0].to_value) == (1.0, 1000.0), rate
        assert "restart" in rate.additional_constraints, rate
        prio = d["realtime_priority"]
        assert prio.type == ParameterType.PARAMETER_INTEGER and (prio.integer_range[0].from_value, prio.integer_range[0].to_value) == (
            0,
            99,
        ), prio
        assert not d["max_obs_age_ms"].read_only and "while the node runs" in d["max_obs_age_ms"].additional_constraints
        assert not d["scheduler.blend.mode"].read_only and "inpaint" in d["scheduler.blend.mode"].description
        assert d["robot"].type == ParameterType.PARAMETER_STRING and "fr3" in d["robot"].description
        assert d["no_such_parameter"].type == ParameterType.PARAMETER_NOT_SET

        listed = call(robot, ListParameters, "list_parameters", ListParameters.Request()).result
        assert {"control_rate_hz", "tracking.max_error_rad", "scheduler.blend.mode", "use_sim_time"} <= set(listed.names), listed.names
        assert {"tracking", "scheduler.blend"} <= set(listed.prefixes), listed.prefixes
        # rclcpp's rule: the depth counts the separator after the prefix, so 2 lists direct children.
        under = call(robot, ListParameters, "list_parameters", ListParameters.Request(prefixes=["tracking"], depth=2)).result
        assert "tracking.lag_ms" in under.names and all(n.startswith("tracking.") for n in under.names), under.names
        got = call(robot, GetParameters, "get_parameters", GetParameters.Request(names=["control_rate_hz", "scheduler.blend.mode"])).values
        assert got[0].type == ParameterType.PARAMETER_DOUBLE and got[0].double_value >= 1.0, got
        assert got[1].type == ParameterType.PARAMETER_STRING and got[1].string_value in ("none", "linear", "ensemble", "inpaint"), got

        # All or nothing: one refused parameter leaves the other unchanged.
        before = call(robot, GetParameters, "get_parameters", GetParameters.Request(names=["max_obs_age_ms"])).values[0].double_value
        atomic = SetParametersAtomically.Request(
            parameters=[Parameter(name="max_obs_age_ms", value=value(250.0)), Parameter(name="control_rate_hz", value=value(50.0))]
        )
        r = call(robot, SetParametersAtomically, "set_parameters_atomically", atomic).result
        assert not r.successful and "read-only" in r.reason, r
        age = call(robot, GetParameters, "get_parameters", GetParameters.Request(names=["max_obs_age_ms"])).values[0]
        assert age.double_value == before != 250.0, (age, before)
