"""Replay-bag integration tests: a recorded Franka Kitchen play episode (the bundled play data,
tests/data/kitchen_play, held out from training) is published by `replay.py` in place of the robot; the
policy node runs as its own process, started by `launch_scripts/serve.sh` with the demo policy trained on
the rest of the bundle (conftest.kitchen_policy). Everything crosses real DDS between processes.

- open loop: the node's plans follow the held-out recording far better than an untrained policy's;
- the command stream: rate, limits, joint names and order, chunks, status and diagnostics;
- a new instruction mid-replay changes the plan within one inference period, with no jump;
- faults: dropped images, frozen joint states, corrupt messages, the publisher restarted, and the
  replay process killed and started again; the node keeps running and reports each;
- SIGINT (after the replay) and SIGTERM (while it streams) end the node cleanly;
- the demo's robot half (demo_replay.py) writes its plot and summary."""

import json
import signal
import time

import node_process
import numpy as np
import pytest
import yaml
from conftest import BUNDLE, ROOT
from kitchen.world import PANDA_POS
from observer import stamp_s, wait_for
from open_loop import chunk_errors, recorded
from replay_session import ReplaySession

HELD_OUT = "kitchen_0003"
BAG = BUNDLE / HELD_OUT
ARM = [f"panda_joint{i}" for i in range(1, 8)]
# Panda velocity limits (src/control/limits.rs); positions: kitchen.world.PANDA_POS.
PANDA_VEL = [2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61]
PERIOD_S = 0.8  # one inference period of the demo model: action_horizon 8 x dt 0.1 s


def segments():
    segs = yaml.safe_load((BUNDLE / "annotations.yaml").read_text())["segments"]
    return [s for s in segs if s["bag"] == HELD_OUT]


def open_loop_errors(checkpoint, tmp_path, domain):
    """Replays the held-out bag on its own clock into a node serving `checkpoint`; returns the executed
    part's RMS error (rad) of every chunk planned inside a segment for that segment's instruction, and
    the chunks and the node's exit (code, seconds) on SIGINT once the replay has ended."""
    session = ReplaySession(
        checkpoint, ROOT / "config" / "node" / "kitchen_sim.yaml", BAG, domain, tmp_path, annotations=BUNDLE / "annotations.yaml"
    )
    try:
        session.start_node()
        wait_for(session.observer.last_status, 30, "the node's status")
        session.start_replay("--clock", "--rate", "4.0")
        assert session.wait_replay(timeout=90) == 0
        t_rec, q_rec = recorded(BAG, "/playfusion/joint_command")
        chunks = [c for _, c in session.observer.snapshot(session.observer.chunks)]
        errors = chunk_errors(chunks, t_rec, q_rec)
        t_start = t_rec[0]
        scored = [
            e
            for t, text, _, e in errors
            if any(s["instruction"] == text and t_start + s["start"] <= t <= t_start + s["end"] for s in segments())
        ]
        return scored, chunks, session.stop_node(signal.SIGINT)
    finally:
        print(session.node_log_tail())
        session.close()


def test_open_loop_plans_follow_the_held_out_recording(kitchen_policy, tmp_path):
    domain = node_process.fresh_domain()
    trained, chunks, exit_trained = open_loop_errors(kitchen_policy.trained, tmp_path / "trained", domain)
    untrained, _, exit_untrained = open_loop_errors(kitchen_policy.untrained, tmp_path / "untrained", domain)
    assert exit_trained[0] == 0 and exit_untrained[0] == 0 and max(exit_trained[1], exit_untrained[1]) < 10, "SIGINT ends the node cleanly"
    assert len(trained) >= 10 and len(untrained) >= 10, f"chunks planned inside the annotated segments: {len(trained)}, {len(untrained)}"
    assert all(list(c.joint_names) == ARM and c.action_dim == 8 and c.horizon == 16 for c in chunks)
    a, b = float(np.median(trained)), float(np.median(untrained))
    print(
        json.dumps(
            {
                "trained_median_executed_rmse_rad": a,
                "untrained_median_executed_rmse_rad": b,
                "ratio": a / b,
                "chunks": [len(trained), len(untrained)],
            }
        )
    )
    # Measured on exactly this set-up (config/train/demo.yaml, 1200 steps, seed 0, replay at 4x): trained
    # 0.519 rad, untrained 1.451 rad, a ratio of 0.36 over 21 chunks each (0.37 at 2x). The bar, 0.6x,
    # sits between the two with room for the run-to-run spread of which observations each chunk saw.
    assert a < 0.6 * b, f"trained {a:.3f} rad against untrained {b:.3f} rad (ratio {a / b:.2f})"


@pytest.fixture(scope="module")
def live(kitchen_policy, tmp_path_factory):
    """The trained policy on wall time (config/node/panda.yaml, 100 Hz) fed by the held-out recording,
    restamped and looped; the test sends the instructions."""
    session = ReplaySession(
        kitchen_policy.trained, ROOT / "config" / "node" / "panda.yaml", BAG, node_process.fresh_domain(), tmp_path_factory.mktemp("live")
    )
    session.start_node()
    session.start_replay("--restamp", "--loop")
    wait_for(
        lambda: (s := session.observer.last_status()) and s.state_name == "WAITING_FOR_INSTRUCTION",
        30,
        "fresh observations from the replay",
    )
    yield session
    print(session.node_log_tail())
    session.close()


def since(store, t0):
    return [(t, m) for t, m in store if t >= t0]


def test_stream_rate_limits_names_chunks_status_and_diagnostics(live):
    obs = live.observer
    obs.say("slide the cabinet door to the right")
    wait_for(lambda: len(obs.snapshot(obs.chunks)) >= 3, 30, "three action chunks")
    t0 = time.monotonic()
    time.sleep(3.0)
    cmds = since(obs.snapshot(obs.commands), t0)
    assert 85 <= len(cmds) / 3.0 <= 115, f"command stream at {len(cmds) / 3.0:.0f} Hz, configured 100 Hz"
    q = np.array([m.data for _, m in obs.snapshot(obs.commands)])
    lo, hi = PANDA_POS.T
    assert q.shape[1] == 7 and np.all(q >= lo) and np.all(q <= hi), "every command within the Panda's joint range"
    step = np.abs(np.diff(q, axis=0)).max(axis=0)
    assert np.all(step <= np.array(PANDA_VEL) * 3 / 100), f"per-message steps {step} (3 periods allowed for lost messages)"
    chunk = obs.snapshot(obs.chunks)[-1][1]
    assert (
        list(chunk.joint_names) == ARM and chunk.instruction == "slide the cabinet door to the right" and stamp_s(chunk.inference_time) > 0
    )
    traj = obs.snapshot(obs.trajectories)[-1][1]
    assert list(traj.joint_names) == ARM and traj.points
    status = obs.last_status()
    assert status.state_name == "RUNNING" and status.chunks_planned >= 3 and status.checkpoint
    diag = wait_for(obs.diagnostic_values, 5, "diagnostics")
    assert 8 < float(diag["image_rate_hz/front"]) < 12 and 40 < float(diag["joint_state_rate_hz"]) < 60, diag


def test_new_instruction_mid_replay_changes_the_plan_within_one_period_without_a_jump(live):
    obs = live.observer
    obs.say("push the light switch to the left")
    wait_for(
        lambda: any(c.instruction == "push the light switch to the left" for _, c in obs.snapshot(obs.chunks)),
        10,
        "a plan for the first instruction",
    )
    time.sleep(1.0)
    sent = obs.say("twist the knob of the upper burner")
    first = wait_for(
        lambda: next((t for t, c in obs.snapshot(obs.chunks) if t >= sent and c.instruction == "twist the knob of the upper burner"), None),
        10,
        "a plan for the new one",
    )
    latency = first - sent
    print(f"instruction switch: first new chunk after {latency * 1e3:.0f} ms")
    assert latency < PERIOD_S, f"the plan changed {latency:.3f} s after the new instruction, more than one inference period ({PERIOD_S} s)"
    time.sleep(1.5)
    window = [m.data for t, m in obs.snapshot(obs.commands) if sent - 1.0 <= t <= sent + 1.5]
    step = np.abs(np.diff(np.array(window), axis=0)).max(axis=0)
    assert len(window) > 150 and np.all(step <= np.array(PANDA_VEL) * 3 / 100), f"largest per-message step around the switch {step}"


def next_status(obs, after, state, timeout, what):
    """The first PolicyStatus in `state` that arrived after `after` (monotonic s): (arrival, status)."""
    return wait_for(
        lambda: next(((t, s) for t, s in obs.snapshot(obs.statuses) if t > after and s.state_name == state), None), timeout, what
    )


def test_faults_are_reported_and_the_node_keeps_running(live):
    obs = live.observer
    obs.say("turn the upper stove knob")
    wait_for(lambda: obs.last_status().state_name == "RUNNING", 10, "RUNNING")
    t_clean = time.monotonic()
    before = obs.last_status()
    # Rates are counted over each 1 s diagnostics interval: take one that lies wholly in clean replay.
    clean_rate = float(wait_for(lambda: obs.diagnostic_values(after=t_clean + 1.1), 5, "diagnostics")["image_rate_hz/front"])
    # The replay process killed outright (SIGKILL): inputs go stale, the arm holds.
    live.kill_replay()
    t, _ = next_status(obs, time.monotonic(), "STALE_INPUT", 10, "STALE_INPUT after the replay was killed")
    # A new replay process with faults: dropped and corrupt messages, joint states frozen for 1.5 s at
    # 2 s into the recording, and the publisher destroyed for 1.5 s at 6 s and created anew.
    live.start_replay(
        "--restamp",
        "--loop",
        "--drop-images",
        "0.25",
        "--corrupt",
        "0.1",
        "--freeze-joints",
        "2",
        "1.5",
        "--restart",
        "6",
        "1.5",
        "--seed",
        "3",
    )
    t, _ = next_status(obs, t, "RUNNING", 20, "RUNNING on the new replay process")
    t_frozen, frozen = next_status(obs, t, "STALE_INPUT", 10, "STALE_INPUT while joint states are frozen")
    assert frozen.watchdog_holds >= before.watchdog_holds + 2 and "joint state" in frozen.last_error, frozen.last_error
    t, _ = next_status(obs, t_frozen, "RUNNING", 10, "RUNNING once joint states return")
    # The hold first brakes within the acceleration limits (a fraction of a second), then stays put.
    held = [m.data for tc, m in obs.snapshot(obs.commands) if t_frozen + 0.4 <= tc <= t - 0.2]
    assert len(held) > 15 and np.abs(np.diff(np.array(held), axis=0)).max() < 1e-3, "the arm holds while the joint states are frozen"
    t_gone, gone = next_status(obs, t, "STALE_INPUT", 15, "STALE_INPUT while the publisher is gone")
    assert gone.watchdog_holds >= frozen.watchdog_holds + 1
    t, _ = next_status(obs, t_gone, "RUNNING", 15, "RUNNING on the restarted publisher")
    s = obs.last_status()
    assert s.rejected_images > before.rejected_images and s.rejected_joint_states > before.rejected_joint_states, (
        "corrupt messages are counted"
    )
    t_faulty = time.monotonic()
    # One diagnostics interval counts about 10 frames, too few to tell a quarter dropped from none reliably
    # (binomial noise of about 15 %; a CI run read 8.9 against 9.9 Hz): average four intervals.
    rates = []
    for k in range(4):
        after = t_faulty + 1.1 + k
        rates.append(float(wait_for(lambda a=after: obs.diagnostic_values(after=a), 5, "diagnostics")["image_rate_hz/front"]))
    rate = sum(rates) / len(rates)
    assert rate < 0.85 * clean_rate, f"diagnostics show the dropped images: {rates} Hz accepted now, {clean_rate} Hz before"
    assert live.node.poll() is None, "the node kept running through every fault"


def test_sigterm_during_replay_ends_the_node_cleanly(live):
    assert live.replay.poll() is None, "the replay is streaming"
    code, seconds = live.stop_node(signal.SIGTERM)
    assert code == 0 and seconds < 10, f"exit {code} after {seconds:.1f} s"


def test_the_demo_replay_writes_its_plot_and_summary(kitchen_policy, tmp_path):
    """The demo's robot half (demo.sh step 4) on the test policy, at 4x: PNG, summary, clean exit."""
    import subprocess
    import sys

    out = tmp_path / "demo"
    proc = subprocess.run(
        [
            sys.executable,
            str(ROOT / "tests" / "harness" / "demo_replay.py"),
            "--checkpoint",
            str(kitchen_policy.trained),
            "--out",
            str(out),
            "--rate",
            "4",
            "--domain",
            str(node_process.fresh_domain()),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "-> instruction at" in proc.stdout and "RUNNING" in proc.stdout, "the live summary shows instructions and the node's state"
    assert (out / "commanded_vs_recorded.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["node_exit_code"] == 0 and summary["chunks"] >= 5 and summary["commands"] > 100
    assert set(summary["instructions_planned"]) <= {s["instruction"] for s in segments()}
