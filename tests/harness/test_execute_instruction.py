"""The ExecuteInstruction action over real DDS: an rclpy ActionClient against the node serving the
bundled kitchen policy with its completion detector, the Franka Kitchen sim as the robot. A goal gets
feedback and SUCCEEDED when the detector confirms the task (which the sim saw done; up to three tries); a second goal
preempts the first (ABORTED: preempted); a cancel brakes the arm to a hold (CANCELED), audited at the
robot's side; a request far from every training instruction is ABORTED at once with the reason."""

import math
import time

import kitchen_action
import pytest
from action_msgs.msg import GoalStatus
from kitchen_action import result, send


@pytest.fixture(scope="module")
def kitchen(root, tmp_path_factory):
    out = tmp_path_factory.mktemp("execute_instruction")
    sim, node, listener, robot, client = kitchen_action.start(root, out)
    yield listener, robot, client, out
    kitchen_action.stop(sim, node, listener)


def test_a_goal_gets_feedback_and_succeeds_when_the_task_is_done(kitchen):
    listener, robot, client, out = kitchen
    listener.reset()
    # The policy does a single task in about 9 of 10 episodes (docs/results.md), and one that fails can
    # leave the arm where the same task keeps failing: up to three goals, each a different task from
    # where the last left the arm; the first that succeeds, as the sim sees it, is checked. The detector
    # can also confirm a half-done attempt (docs/known-limits.md "The completion rule trades early moves
    # for missed ones"): a goal SUCCEEDED that the sim never saw done is such a failed try, printed and
    # counted, and at least one of the three must succeed for real.
    early_confirmations = []
    for text, task in [("open the microwave", "microwave"), ("move the kettle", "kettle"), ("turn on the light switch", "light switch")]:  # noqa: B007
        listener.reset()
        feedback = []
        t_sent = time.monotonic()
        _, done = send(listener, client, text, budget_s=60.0, feedback=lambda m: feedback.append(m.feedback))  # noqa: B023
        t_accepted = time.monotonic()
        r = result(listener, done, 300)
        if r.status == GoalStatus.STATUS_SUCCEEDED:
            # The detector may confirm a moment before the sim counts the task.
            if listener.spin_until(lambda: any(done_task == task for _, done_task in listener.completed), 10):  # noqa: B023
                break
            early_confirmations.append(text)
            print(f"{text!r}: SUCCEEDED, but the sim saw {listener.completed}")
            continue
        assert r.status == GoalStatus.STATUS_ABORTED, (r.status, r.result.reason)
        print(f"{text!r}: {r.result.reason}")
    sim_saw = any(done_task == task for _, done_task in listener.completed)
    assert r.status == GoalStatus.STATUS_SUCCEEDED and sim_saw, (
        f"{r.status}: {r.result.reason}; confirmed early: {early_confirmations}; the sim saw {listener.completed}\n"
        f"{(out / 'node_000.log').read_text()[-3000:]}"
    )
    assert r.result.steps_completed == r.result.steps == 1 and r.result.chunks_executed >= 1, r.result
    assert len(feedback) >= 3 and {f.state_name for f in feedback} >= {"RUNNING"}, feedback[-3:]
    assert any(math.isfinite(f.done_probability) and f.step_instruction == text for f in feedback)
    assert feedback[-1].elapsed_s <= r.result.elapsed_s + 1e-6
    # The stream starts at rest at once; the first planned chunk moves the arm after one inference.
    first, moving = kitchen_action.first_moving_command(robot, t_accepted)
    inference_ms = listener.chunks[0]["inference_ms"] if listener.chunks else float("nan")
    print(
        f"goal sent->accepted {1e3 * (t_accepted - t_sent):.0f} ms, accepted->first command {1e3 * (first - t_accepted):.0f} ms, "
        f"->first moving command {1e3 * (moving - t_accepted):.0f} ms, first chunk inference {inference_ms:.0f} ms"
    )
    # Success holds the arm, as a stop word does.
    assert listener.spin_until(lambda: listener.node_state == "HOLDING", 10), listener.node_state


def test_a_second_goal_preempts_and_a_cancel_holds_the_arm_within_the_limits(kitchen):
    listener, robot, client, _ = kitchen
    listener.reset()
    first_feedback = []
    _, first = send(listener, client, "move the kettle", feedback=lambda m: first_feedback.append(m.feedback))
    assert listener.spin_until(lambda: any(f.state_name == "RUNNING" for f in first_feedback), 60), first_feedback[-1:]
    listener.spin(1.0)
    second_feedback = []
    second, second_done = send(listener, client, "open the hinge cabinet", feedback=lambda m: second_feedback.append(m.feedback))
    r = result(listener, first, 10)
    assert r.status == GoalStatus.STATUS_ABORTED and r.result.reason.startswith("preempted"), (r.status, r.result.reason)
    # Cancelled while it moves, well before the task is done.
    assert listener.spin_until(lambda: any(f.chunks_executed >= 2 for f in second_feedback), 30), second_feedback[-1:]
    t_cancel = time.monotonic()
    cancel = second.cancel_goal_async()
    assert listener.spin_until(cancel.done, 10) and len(cancel.result().goals_canceling) == 1
    r = result(listener, second_done, 10)
    assert r.status == GoalStatus.STATUS_CANCELED, (r.status, r.result.reason)
    assert r.result.state_name == "HOLDING", r.result
    # Braking ends within a second; after it the node commands the same pose (contact may still nudge the
    # sim's joints by a few mrad).
    listener.spin(3.0)
    held = [q for t, q in robot.commands if t_cancel + 1.5 <= t <= t_cancel + 3.0]
    assert held and max(max(abs(a - b) for a, b in zip(q, held[0])) for q in held) < 1e-6, "the commands still move after the cancel"
    print(
        f"cancel -> the arm at rest (joint states still within 1e-4 rad for 0.5 s): {1e3 * (robot.at_rest_after(t_cancel) - t_cancel):.0f} ms wall"
    )
    assert robot.audit.get("limit_violations") == 0, f"the sim's limit audit: {robot.audit}"


def test_a_request_it_cannot_do_is_aborted_at_once_with_the_reason(kitchen):
    listener, _, client, _ = kitchen
    t0 = time.monotonic()
    _, done = send(listener, client, "make me a cup of coffee")
    r = result(listener, done, 10)
    assert r.status == GoalStatus.STATUS_ABORTED and 'coffee" refused: ' in r.result.reason, (r.status, r.result.reason)
    assert time.monotonic() - t0 < 5.0, "refused at once"
    _, done = send(listener, client, "   ")
    r = result(listener, done, 10)
    assert r.status == GoalStatus.STATUS_ABORTED and "empty" in r.result.reason, r.result.reason
