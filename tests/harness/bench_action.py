"""Benchmark of the ExecuteInstruction action (not a test; launch_scripts/bench.sh runs it): the kitchen
sim (lockstep, real-time factor 3) and the node with the bundled policy and completion detector. Each
round sends a goal, waits for the arm to move, cancels it 1 s later and waits for the result. Reports the
medians over the rounds of: goal accepted to the first command, to the first command that moves the arm,
the first chunk's inference time (the reference the target is stated against: inference + 2 control
periods), and cancel to the arm at rest (joint states within 5e-4 rad for 0.5 s), all in wall time, with
the sim's own limit audit at the end.

  python tests/harness/bench_action.py [--rounds 8] > .cache/bench/action.md"""

import argparse
import math
import pathlib
import statistics
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import kitchen_action  # noqa: E402
from action_msgs.msg import GoalStatus  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
REST_TOL = 5e-4  # rad: the sim's joints settle on their actuators to within this
TASKS = ["open the microwave", "move the kettle", "open the hinge cabinet", "slide the cabinet open"]


def one_round(listener, robot, client, text):
    listener.reset()
    t0 = time.monotonic()
    handle, done = kitchen_action.send(listener, client, text)
    accepted = time.monotonic()
    ours = lambda: [c for c in listener.chunks if c["instruction"] == text]  # noqa: E731
    if not listener.spin_until(lambda: ours() and not math.isnan(kitchen_action.first_moving_command(robot, accepted)[1]), 30):
        raise RuntimeError(f"{text!r}: the arm did not move within 30 s")
    listener.spin(1.0)
    first, moving = kitchen_action.first_moving_command(robot, accepted)
    inference_ms = ours()[0]["inference_ms"]
    t_cancel = time.monotonic()
    cancel = handle.cancel_goal_async()
    listener.spin_until(cancel.done, 10)
    r = kitchen_action.result(listener, done, 20)
    listener.spin(3.0)
    rest = robot.at_rest_after(t_cancel, tol=REST_TOL)
    return {
        "task": text,
        "status": r.status,
        "send_ms": 1e3 * (accepted - t0),
        "first_ms": 1e3 * (first - accepted),
        "moving_ms": 1e3 * (moving - accepted),
        "inference_ms": inference_ms,
        "rest_ms": 1e3 * (rest - t_cancel),
    }


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rounds", type=int, default=8)
    a = p.parse_args()
    with tempfile.TemporaryDirectory() as out:
        sim, node, listener, robot, client = kitchen_action.start(ROOT, pathlib.Path(out))
        try:
            rounds = [one_round(listener, robot, client, TASKS[i % len(TASKS)]) for i in range(a.rounds)]
            listener.spin(1.0)
            audit = dict(robot.audit)
        finally:
            kitchen_action.stop(sim, node, listener)
    med = {k: statistics.median(r[k] for r in rounds) for k in ("send_ms", "first_ms", "moving_ms", "inference_ms", "rest_ms")}
    canceled = sum(r["status"] == GoalStatus.STATUS_CANCELED for r in rounds)
    print(f"ExecuteInstruction, {a.rounds} goals (kitchen sim lockstep, real-time factor 3, 50 Hz control), medians in wall ms:\n")
    print(
        "| goal sent to accepted | accepted to first command | to first moving command | first chunk's inference | moving - inference | cancel to rest | canceled | sim limit violations |"
    )
    print("|---|---|---|---|---|---|---|---|")
    print(
        f"| {med['send_ms']:.0f} | {med['first_ms']:.0f} | {med['moving_ms']:.0f} | {med['inference_ms']:.0f} | "
        f"{med['moving_ms'] - med['inference_ms']:.0f} | {med['rest_ms']:.0f} | {canceled}/{a.rounds} | {audit.get('limit_violations')} |"
    )
    print(
        "\nper goal (moving, inference, rest ms): "
        + "; ".join(f"{r['moving_ms']:.0f}, {r['inference_ms']:.0f}, {r['rest_ms']:.0f}" for r in rounds)
    )


if __name__ == "__main__":
    main()
