"""`serve --lifecycle`: the node as a managed node, driven over real DDS with the lifecycle_msgs services
as `ros2 lifecycle get/set/list` call them. Unconfigured, it refuses instructions and counts them;
configure loads the policy, activate lets it move the arm, deactivate brakes to rest and nothing moves
until activate again; the transition events arrive in order; a configure that cannot load (a checkpoint
for other joints) fails, says why, and leaves the node unconfigured; shutdown ends it with exit 0."""

import signal
import time

import node_process
import numpy as np
import pytest
from lifecycle_msgs.msg import Transition, TransitionEvent
from lifecycle_msgs.srv import ChangeState, GetAvailableStates, GetAvailableTransitions, GetState
from node_topics import NodeTopics
from observer import Observer, Spinner, call_service, wait_for
from robot import RobotRunner
from test_node import FR3_VEL, checkpoint  # noqa: F401  (the fixture: a briefly trained demo policy)

NAME = "/pf_managed"


def call(robot, srv, service, request):
    return call_service(robot, srv, f"{NAME}/{service}", request, timeout=60)


def state(robot):
    return call(robot, GetState, "get_state", GetState.Request()).current_state.label


def change(robot, label):
    return call(robot, ChangeState, "change_state", ChangeState.Request(transition=Transition(label=label))).success


@pytest.fixture
def managed(root, tmp_path, request):
    domain = node_process.fresh_domain()
    log = open(tmp_path / "node.log", "w+")
    ckpt, preset = request.param if hasattr(request, "param") else (None, "config/node/franka_fr3.yaml")
    runner = RobotRunner(topics=NodeTopics(node="pf_managed"))
    events = []
    runner.robot.create_subscription(TransitionEvent, NAME + "/transition_event", events.append, 20)
    yield (
        lambda ckpt: node_process.start_node(
            ckpt, root / preset, "--lifecycle", ros_args=["-r", "__node:=pf_managed"], domain=domain, log=log
        ),
        runner.robot,
        events,
        log,
    )
    runner.close()


def test_a_managed_node_moves_only_while_active(managed, checkpoint):  # noqa: F811
    start, robot, events, log = managed
    node = start(checkpoint)
    try:
        assert state(robot) == "unconfigured"
        labels = [s.label for s in call(robot, GetAvailableStates, "get_available_states", GetAvailableStates.Request()).available_states]
        assert {"unconfigured", "inactive", "active", "finalized", "configuring"} <= set(labels)
        here = call(robot, GetAvailableTransitions, "get_available_transitions", GetAvailableTransitions.Request()).available_transitions
        assert sorted(t.transition.label for t in here) == ["configure", "shutdown"]
        # Unconfigured: an instruction is refused and counted; nothing is commanded.
        wait_for(lambda: (s := robot.last_status()) and s.state_name == "INACTIVE", 30, "INACTIVE status")
        robot.say("open the microwave")
        wait_for(lambda: robot.last_status().rejected_instructions >= 1, 10, "the instruction refused and counted")
        assert "lifecycle set" in robot.last_status().last_error
        assert not robot.snapshot(robot.commands), "an unconfigured node commands nothing"
        assert not change(robot, "activate"), "activate is not a transition from unconfigured"

        assert change(robot, "configure") and state(robot) == "inactive"
        assert change(robot, "activate") and state(robot) == "active"
        t_run = robot.say("open the microwave")
        wait_for(lambda: (s := robot.last_status()) and s.state_name == "RUNNING", 30, "RUNNING once active")
        time.sleep(1.0)
        assert change(robot, "deactivate") and state(robot) == "inactive"
        t_off = time.monotonic()
        time.sleep(2.0)
        after = [c for c in robot.snapshot(robot.commands) if c[0] >= t_off + 1.0]
        assert after, "the stream goes on at rest"
        q = np.array([m.data for _, m in after])
        assert np.abs(q - q[0]).max() < 1e-6, "after deactivate the arm is at rest and stays there"
        # Step by step: the node sends one command per 10 ms period. Arrival times are bunched on a loaded
        # machine, so each step is held to one period at the velocity limit, or to as many periods as
        # its arrival gap spans when a sample was dropped in between.
        run = [(t, m.data) for t, m in robot.snapshot(robot.commands) if t >= t_run]
        q_run, t_arr = np.array([q for _, q in run]), np.array([t for t, _ in run])
        periods = np.maximum(1.0, np.round(np.diff(t_arr) / 0.01))[:, None]
        step = (np.abs(np.diff(q_run, axis=0)) / (np.array(FR3_VEL) * 0.01 * periods)).max()
        assert step <= 1.0 + 1e-6, f"running, then braking on deactivate: a step of {step:.2f}x the velocity limit"
        rejected = robot.last_status().rejected_instructions
        robot.say("move the kettle")
        wait_for(lambda: robot.last_status().rejected_instructions > rejected, 10, "refused while inactive")
        assert change(robot, "activate")
        robot.say("move the kettle")
        wait_for(
            lambda: (s := robot.last_status()) and s.state_name == "RUNNING" and s.instruction == "move the kettle", 30, "RUNNING again"
        )
        assert change(robot, "deactivate") and change(robot, "cleanup") and state(robot) == "unconfigured"
        assert change(robot, "configure"), "configure again after cleanup"
        assert change(robot, "shutdown")
        assert node.wait(timeout=20) == 0, "shutdown ends the node with exit 0"
        log.seek(0)
        assert "braked to rest" in log.read()
        time.sleep(0.5)
        steps = [(e.start_state.label, e.goal_state.label) for e in events]
        expected = [("unconfigured", "configuring"), ("configuring", "inactive"), ("inactive", "activating"), ("activating", "active")]
        expected += [("active", "deactivating"), ("deactivating", "inactive"), ("inactive", "activating"), ("activating", "active")]
        expected += [("active", "deactivating"), ("deactivating", "inactive"), ("inactive", "cleaningup"), ("cleaningup", "unconfigured")]
        expected += [
            ("unconfigured", "configuring"),
            ("configuring", "inactive"),
            ("inactive", "shuttingdown"),
            ("shuttingdown", "finalized"),
        ]
        assert steps == expected, steps
        assert [e.transition.label for e in events[:2]] == ["configure", "transition_success"]
        assert all(a.timestamp <= b.timestamp for a, b in zip(events, events[1:]))
    finally:
        if node.poll() is None:
            node.send_signal(signal.SIGINT)
            node.wait(timeout=10)


@pytest.mark.parametrize("managed", [("config/policies/kitchen.safetensors", "config/node/franka_fr3.yaml")], indirect=True)
def test_a_configure_that_cannot_load_says_why_and_stays_unconfigured(managed, root):
    start, robot, events, log = managed
    node = start(root / "config/policies/kitchen.safetensors")
    try:
        assert state(robot) == "unconfigured"
        asked = time.monotonic()
        assert not change(robot, "configure"), "the kitchen policy drives Panda joints, the preset names FR3 ones"
        assert state(robot) == "unconfigured"
        # Any status since the request: a later error may already be the latest.
        status = wait_for(
            lambda: next((m for t, m in robot.snapshot(robot.statuses) if t > asked and "configure failed" in m.last_error), None),
            10,
            "the reason in the status",
        )
        assert "arm_joint_names" in status.last_error, status.last_error
        time.sleep(0.3)
        assert [(e.transition.label, e.goal_state.label) for e in events] == [
            ("configure", "configuring"),
            ("transition_failure", "unconfigured"),
        ]
        assert node.poll() is None, "a failed configure does not end the node"
        assert change(robot, "shutdown") and node.wait(timeout=20) == 0
    finally:
        if node.poll() is None:
            node.send_signal(signal.SIGINT)
            node.wait(timeout=10)


def test_a_node_with_no_observations_says_what_it_waits_for(root, checkpoint):  # noqa: F811
    """Nobody publishes joint states or images: the status is WAITING_FOR_OBSERVATIONS and its
    last_error is the watchdog's reason, not empty."""
    domain = node_process.fresh_domain()
    spinner = Spinner(Observer)
    node = node_process.start_node(checkpoint, root / "config/node/franka_fr3.yaml", domain=domain)
    try:
        status = wait_for(lambda: spinner.node.last_status(), 30, "a status")
        assert status.state_name == "WAITING_FOR_OBSERVATIONS", status.state_name
        assert status.last_error.startswith("watchdog:") and "joint state" in status.last_error, status.last_error
    finally:
        node_process.stop_node(node)
        spinner.close()
