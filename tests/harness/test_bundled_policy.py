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

import pytest

HARNESS = pathlib.Path(__file__).resolve().parent
ROOT = HARNESS.parents[1]
POLICY = ROOT / "config" / "policies" / "kitchen.safetensors"
CARD = ROOT / "config" / "policies" / "kitchen.json"


def test_the_bundled_policy_checkpoint_loads_and_names_its_provenance(run):
    card = json.loads(CARD.read_text())
    p = run("inspect-checkpoint", str(POLICY))
    assert p.returncode == 0, p.stderr
    assert card["guard_task"] in card["evaluation"]["single"]["per_task"], card
    assert {"train_config", "data"} <= set(card), card


def test_the_bundled_policy_does_its_most_reliable_task_in_closed_loop(tmp_path):
    card = json.loads(CARD.read_text())
    task = card["guard_task"]
    env = dict(os.environ, ROS_DOMAIN_ID=str(60 + os.getpid() % 20))
    proc = subprocess.run([sys.executable, "-m", "kitchen", "eval", "--checkpoint", str(POLICY), "--instructions", str(ROOT / card["data"]["eval_instructions"]),
                           "--tasks", task, "--episodes", "3", "--seed", "5000", "--timeout-s", str(card.get("guard_timeout_s", 30)), "--image-size", "32",
                           "--out", str(tmp_path / "eval")], cwd=HARNESS, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    r = json.loads((tmp_path / "eval" / "results.json").read_text())
    done = [e["completed"] for e in r["episodes"]]
    if r["summary"]["successes"] < 2:
        pytest.fail(f"the bundled policy completed '{task}' in {r['summary']['successes']}/3 episodes (completed: {done}); "
                    f"it did so in {card['evaluation']['single']['per_task'][task]} when it was bundled")
    for e in r["episodes"]:
        assert e["sim_counts"]["rejected_out_of_limits"] == 0 and e["sim_counts"]["rejected_not_finite"] == 0
