"""Leaving and output paths of the node, measured at the robot's side (robot.py over DDS), each with a
node process of its own: every exit (SIGINT, SIGTERM) brakes the stream to rest within the limits; a
stopped-and-continued process (SIGSTOP/SIGCONT, 10 ms to 2 s) streams again; a dead middleware is a
FAULT that brakes and exits non-zero; `output: both` sends trajectories that keep the limits and a braking trajectory on a hold."""

import re
import signal
import time

import node_process
import numpy as np
from observer import wait_for
from robot import RobotRunner
from test_node import (
    FR3_VEL,
    checkpoint,  # noqa: F401  (the fixture: a briefly trained demo policy)
    start_node,
)
from test_node_safety import assert_within_velocity_limits, node_and_robot, run_task, state_is


def test_every_exit_brakes_to_rest(playfusion_bin, root, checkpoint, tmp_path):  # noqa: F811
    domain = node_process.fresh_domain()
    runner = RobotRunner()
    robot = runner.robot
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            log = open(tmp_path / f"node_{int(sig)}.log", "w+")
            started = time.monotonic()
            node = start_node(playfusion_bin, root, checkpoint, domain, log=log)
            wait_for(state_is(robot, "WAITING_FOR_INSTRUCTION", after=started), 30, "the node ready")
            run_task(robot)
            time.sleep(1.0)
            t_sig = time.monotonic()
            node.send_signal(sig)
            assert node.wait(timeout=10) == 0
            exit_s = time.monotonic() - t_sig
            log.seek(0)
            text = log.read()
            assert re.search(r"braked to rest in \d+ ticks", text), text[-2000:]
            # A normal exit tears DDS down in order: no "Cannot remove Reader/Writer" errors from RustDDS.
            assert "Cannot remove" not in text, text[-2000:]
            after = [c for c in robot.snapshot(robot.commands) if c[0] >= t_sig]
            assert after and exit_s < 2.0 + 3.0, f"exit took {exit_s:.1f} s"
            assert_within_velocity_limits(after, f"braking on {sig.name}")
            q = np.array([m.data for _, m in after[-3:]])
            assert np.abs(np.diff(q, axis=0)).max() < 1e-6, "the last commands are at rest"
            assert wait_for(lambda: [m for t, m in robot.snapshot(robot.statuses) if t >= t_sig], 2, "the last status")  # noqa: B023 (called in this iteration)[-1].state_name == "HOLDING"
            with robot.lock:
                robot.commands.clear()
                robot.command_sim_s.clear()
    finally:
        runner.close()


def test_a_dead_inference_thread_is_a_fault_that_brakes_and_exits_non_zero(playfusion_bin, root, checkpoint, tmp_path):  # noqa: F811
    """The inference thread panics mid-task (PLAYFUSION_FAILPOINT, as a libtorch error escaping the
    sampler would): the node reports FAULT with the reason, brakes the stream to rest within the limits
    (measured at the robot) and exits non-zero for a supervisor to restart it."""
    failpoint = {"PLAYFUSION_FAILPOINT": "inference_panic_after=3"}
    with node_and_robot(playfusion_bin, root, checkpoint, tmp_path, node_process.fresh_domain(), env_extra=failpoint) as (node, robot, log):
        t_task = time.monotonic()
        robot.say("open the microwave")
        assert node.wait(timeout=20) != 0, "a dead inference thread must end the node with a non-zero status"
        log.seek(0)
        text = log.read()
        assert "the inference thread stopped" in text and "PLAYFUSION_FAILPOINT" in text, text[-3000:]
        assert re.search(r"braked to rest in \d+ ticks", text), text[-3000:]
        faults = [s for t, s in robot.snapshot(robot.statuses) if t >= t_task and s.state_name == "FAULT"]
        assert faults and "inference thread" in faults[-1].last_error, "status FAULT with the reason"
        after = [c for c in robot.snapshot(robot.commands) if c[0] >= t_task]
        assert len(after) > 10, "the node streamed before the fault"
        assert_within_velocity_limits(after, "streaming, then braking after the inference thread died")
        q = np.array([m.data for _, m in after[-3:]])
        assert np.abs(np.diff(q, axis=0)).max() < 1e-6, "the last commands are at rest"


def test_a_stopped_and_continued_node_goes_on_streaming(playfusion_bin, root, checkpoint, tmp_path):  # noqa: F811
    """SIGSTOP/SIGCONT of 10 ms to 2 s while streaming (Ctrl-Z then fg, a debugger, a stalled VM): the
    same node streams again each time, from where the arm is and within the limits at the robot's side,
    its status arrives again, and it is still running 10 s after the last stop."""
    domain = node_process.fresh_domain()
    runner = RobotRunner()
    robot = runner.robot
    log = open(tmp_path / "node.log", "w+")
    started = time.monotonic()
    node = start_node(playfusion_bin, root, checkpoint, domain, log=log)
    step = np.array(FR3_VEL) * 0.01 * 1.25  # one 100 Hz control period at the velocity limit
    try:
        wait_for(state_is(robot, "WAITING_FOR_INSTRUCTION", after=started), 30, "the node ready")
        for i, pause in enumerate([0.01, 0.06, 0.3, 2.0]):
            run_task(robot, ["open the microwave", "move the kettle"][i % 2])
            node.send_signal(signal.SIGSTOP)
            time.sleep(pause)
            node.send_signal(signal.SIGCONT)
            t_cont = time.monotonic()

            def streaming():  # waited on within this iteration, so t_cont is current
                assert node.poll() is None, f"the node exited ({node.returncode}) after a {pause} s stop"  # noqa: B023
                fresh = [s for t, s in robot.snapshot(robot.statuses) if t > t_cont + 0.5 and s.state_name == "RUNNING"]  # noqa: B023
                return len(fresh) >= 3

            wait_for(streaming, 10, f"the node to stream again after a {pause} s stop")
            commands = robot.snapshot(robot.commands)
            first = next((i for i, c in enumerate(commands) if c[0] >= t_cont), None)
            assert first, f"no command after a {pause} s stop"
            # The arm follows its commands, so the last one before the resume is its measured pose.
            jump = np.abs(np.array(commands[first][1].data) - np.array(commands[first - 1][1].data))
            assert np.all(jump <= step + 1e-9), f"after a {pause} s stop the stream jumped {jump} from the arm's pose"
            assert_within_velocity_limits([c for c in robot.snapshot(robot.commands) if c[0] >= t_cont - pause], f"after a {pause} s stop")
            with robot.lock:
                robot.commands.clear()
                robot.command_sim_s.clear()
        time.sleep(10)
        assert node.poll() is None, "the node still runs 10 s after the last stop"
        log.seek(0)
        assert "DDS stopped delivering" not in log.read()
    finally:
        if node.poll() is None:
            node.send_signal(signal.SIGINT)
            node.wait(timeout=10)
        runner.close()


def test_a_dead_middleware_is_a_fault_that_brakes_and_exits_non_zero(playfusion_bin, root, checkpoint, tmp_path):  # noqa: F811
    """The middleware really dies (its epoll descriptors closed, so both RustDDS loops end on EBADF):
    the node no longer hears its own status, brakes and exits 1 with the reason for a supervisor."""
    with node_and_robot(playfusion_bin, root, checkpoint, tmp_path, node_process.fresh_domain()) as (node, robot, log):
        run_task(robot)
        t_attach = time.monotonic()
        node_process.close_event_polls(node.pid)
        t_kill = time.monotonic()  # gdb's attach takes seconds on a loaded machine: timed from its end
        assert node.wait(timeout=30) == 1, "a node whose middleware died exits 1"
        exit_s = time.monotonic() - t_kill
        log.seek(0)
        text = log.read()
        assert "DDS stopped delivering" in text and re.search(r"braked to rest in \d+ ticks", text), text[-3000:]
        assert exit_s < 15, f"the fault took {exit_s:.1f} s"
        assert_within_velocity_limits([c for c in robot.snapshot(robot.commands) if c[0] >= t_attach - 1], "until the middleware died")


def test_trajectory_output_keeps_the_limits_and_ends_in_a_hold(playfusion_bin, root, checkpoint, tmp_path):  # noqa: F811
    """output: both. Each JointTrajectory is the limit-filtered stream the node would command: it starts
    at the current command, its points' positions, velocities and time_from_start agree with the
    velocity limits, and a stop is followed by a braking trajectory that ends at rest."""
    domain = node_process.fresh_domain()
    started = time.monotonic()
    node = start_node(playfusion_bin, root, checkpoint, domain, "--ros-args", "-p", "output:=both")
    runner = RobotRunner()
    robot = runner.robot
    try:
        wait_for(state_is(robot, "WAITING_FOR_INSTRUCTION", after=started), 30, "the node ready")
        run_task(robot)
        time.sleep(2.0)
        trajs = [m for _, m in robot.snapshot(robot.trajectories)]
        assert len(trajs) >= 2
        for traj in trajs:
            t = np.array([p.time_from_start.sec + p.time_from_start.nanosec * 1e-9 for p in traj.points])
            q = np.array([p.positions for p in traj.points])
            v = np.array([p.velocities for p in traj.points])
            assert q.shape[1] == 7 and v.shape == q.shape and np.all(np.diff(t) > 0)
            assert np.all(np.abs(v) <= np.array(FR3_VEL) * (1 + 1e-9)), "point velocities within the limits"
            assert np.all(np.abs(np.diff(q, axis=0)) / np.diff(t)[:, None] <= np.array(FR3_VEL) * (1 + 1e-6)), (
                "point-to-point velocities within the limits"
            )
        sent = robot.say("stop")
        wait_for(state_is(robot, "HOLDING", after=sent), 5, "HOLDING")
        hold = wait_for(lambda: [m for t, m in robot.snapshot(robot.trajectories) if t >= sent], 5, "a hold trajectory")[-1]
        assert np.abs(np.array(hold.points[-1].velocities)).max() < 1e-6, "the hold trajectory ends at rest"
    finally:
        node.send_signal(signal.SIGINT)
        node.wait(timeout=10)
        runner.close()
