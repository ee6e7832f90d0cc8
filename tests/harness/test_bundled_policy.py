"""The guard on the bundled kitchen policy (config/policies/kitchen.safetensors): served by the node in
closed loop with the simulator as the robot, its most reliable task (named in config/policies/kitchen.json,
from the evaluation that chose the checkpoint) completes from held-out instructions in at least 2 of 3
seeded episodes. A change to the sampler, the normaliser, the checkpoint format, the scheduler or the
node that silently breaks a trained policy fails here."""

import json
import os
import pathlib
import subprocess
import sys

import node_process
import pytest
import yaml

HARNESS = pathlib.Path(__file__).resolve().parent
ROOT = HARNESS.parents[1]
POLICY = ROOT / "config" / "policies" / "kitchen.safetensors"
CARD = ROOT / "config" / "policies" / "kitchen.json"
DETECTOR = ROOT / "config" / "policies" / "kitchen.completion.safetensors"


def test_the_bundled_policy_checkpoint_loads_and_names_its_provenance(run):
    card = json.loads(CARD.read_text())
    p = run("inspect-checkpoint", str(POLICY))
    assert p.returncode == 0, p.stderr
    assert card["guard_task"] in card["evaluation"]["single"]["per_task"], card
    assert {"train_config", "data"} <= set(card), card


def test_the_bundled_policy_does_its_most_reliable_task_in_closed_loop(tmp_path):
    card = json.loads(CARD.read_text())
    task = card["guard_task"]
    r = node_process.guard_eval(POLICY, ROOT / card["data"]["eval_instructions"], task, tmp_path / "eval", card.get("guard_timeout_s", 30))
    done = [e["completed"] for e in r["episodes"]]
    if r["summary"]["successes"] < 2:
        pytest.fail(
            f"the bundled policy completed '{task}' in {r['summary']['successes']}/3 episodes (completed: {done}); "
            f"it did so in {card['evaluation']['single']['per_task'][task]} when it was bundled"
        )
    for e in r["episodes"]:
        assert e["sim_counts"]["rejected_out_of_limits"] == 0 and e["sim_counts"]["rejected_not_finite"] == 0
        # The robot's own audit: velocity, acceleration and jerk of the targets it applied, per sim tick.
        assert e["sim_counts"]["limit_violations"] == 0, e["sim_counts"]


def test_the_bundled_detector_runs_a_compound_instruction_one_step_at_a_time(tmp_path):
    """The bundled policy with its completion detector (config/policies/kitchen.completion.safetensors),
    on sequences that start with the card's guard task ("A, then B" from held-out phrases), one seeded
    episode at a time: the node plans two steps in every episode, and within 6 episodes one has both
    tasks complete in order with the move to the second step coming only after the sim reported the first
    done. (The card records 5 of 6 sequences from the bottom burner completing with
    this detector; the detector can move on early, so the rule is checked on the good episode, not on all.
    At a per-episode rate near 1/2, six misses in a row happen about once in 64 runs.)"""
    card = json.loads(CARD.read_text())
    first = card["completion_detector"]["guard_first_task"]
    items = [it for it in yaml.safe_load((ROOT / card["data"]["eval_instructions"]).read_text())["sequence"] if it["tasks"][0] == first]

    def episode(i):
        e, _, _ = node_process.sequence_episode(POLICY, DETECTOR, items[i % len(items)], 6000 + i, tmp_path / f"episode_{i}")
        assert e["steps"] == 2, e
        assert e["sim_counts"]["limit_violations"] == 0, e["sim_counts"]
        return e

    def stepped_in_order(e):
        done_first = [t for t, task in e["completions_s"] if task == e["tasks"][0]]
        return e["success"] and bool(e["step_switches"]) and all(s["t_obs_s"] >= done_first[0] - 0.2 for s in e["step_switches"])

    tried = []
    for i in range(6):
        tried.append(episode(i))
        if stepped_in_order(tried[-1]):
            return
    pytest.fail(
        f"no sequence completed in order with the step switch after the first task: {[(e['tasks'], e['completions_s'], e['step_switches']) for e in tried]}"
    )


def test_the_closed_loop_demo_writes_its_video_plot_and_summary(tmp_path):
    """demo.sh's main mode (demo_closed_loop.py), with one instruction of the guard task."""
    from PIL import Image

    card = json.loads(CARD.read_text())
    env = dict(os.environ, ROS_DOMAIN_ID=str(node_process.fresh_domain()))
    text = {
        "kettle": "nudge the kettle toward the back",
        "top burner": "fire up the top burner",
        "slide cabinet": "slide the cupboard door aside",
    }
    task = card["guard_task"]
    proc = subprocess.run(
        [
            sys.executable,
            str(HARNESS / "demo_closed_loop.py"),
            "--checkpoint",
            str(POLICY),
            "--out",
            str(tmp_path),
            "--timeout-s",
            "20",
            "--instruction",
            task,
            text.get(task, "nudge the kettle toward the back"),
        ],
        cwd=HARNESS,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "[sim " in proc.stdout, "the live line is printed"
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["node_exit_code"] == 0 and summary["chunks"] > 0 and summary["asked"] == 1
    assert summary["sim_counts"]["rejected_out_of_limits"] == 0 and summary["sim_counts"]["limit_violations"] == 0, summary["sim_counts"]
    gif = Image.open(tmp_path / "rollout.gif")
    assert gif.size == (256, 256) and gif.n_frames >= 20, (gif.size, gif.n_frames)
    assert (tmp_path / "commanded_vs_measured.png").stat().st_size > 10_000
