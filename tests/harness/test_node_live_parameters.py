"""Parameters that change while the node runs (src/ros/live_parameters.rs), through the standard
SetParameters service as `ros2 param set` calls it: `max_obs_age_ms` takes effect at once (1 ms makes
every observation stale, so the watchdog holds the arm; 500 lets it run again), a new blend mode applies
from the next chunk on, each change is announced on /parameter_events, and a value out of range is
refused with the reason and changes nothing."""
import os
import time

from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from observer import wait_for
from test_node import checkpoint  # noqa: F401  (the fixture: a briefly trained demo policy)
from test_node_safety import node_and_robot, run_task, state_is


def set_parameter(robot, name, value):
    pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value)) if not isinstance(value, str) else \
        ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    client = robot.create_client(SetParameters, "/playfusion/set_parameters")
    assert client.wait_for_service(timeout_sec=10)
    future = client.call_async(SetParameters.Request(parameters=[Parameter(name=name, value=pv)]))
    deadline = time.monotonic() + 10
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.05)
    return future.result().results[0]


def test_the_watchdog_age_and_the_blend_change_while_running(playfusion_bin, root, checkpoint, tmp_path):  # noqa: F811
    params = ["--ros-args", "-p", "inference_delay_ms:=200"]  # inpaint then freezes >= 2 steps of every later chunk
    with node_and_robot(playfusion_bin, root, checkpoint, tmp_path, 190 + os.getpid() % 20, extra=params) as (_, robot, _):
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
