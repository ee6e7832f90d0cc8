"""The paper's baselines through the same commands as PlayFusion: `playfusion train` fits C-BeT and
Play-LMP (`policy: cbet | play_lmp`) from the same config as PlayFusion and GCBC, `inspect-checkpoint`
names the policy from the file alone, and `playfusion serve` serves each checkpoint to a stand-in robot
over DDS: chunks planned, a command stream within the FR3 limits measured at the robot's side."""

import time

import node_process
import numpy as np
import pytest
from node_topics import NodeTopics
from observer import wait_for
from robot import HOME, RobotRunner
from test_node import FR3_POS, FR3_VEL
from test_train import metrics, play_cache, train_config  # noqa: F401 (play_cache is a fixture)

BASELINES = {"cbet": ("C-BeT", ["focal", "offset"]), "play_lmp": ("Play-LMP", ["reconstruction", "kl"])}


@pytest.fixture(scope="module")
def baselines(run, tmp_path_factory, play_cache):  # noqa: F811
    out = tmp_path_factory.mktemp("baselines")
    small = {
        "cbet": {"bins": 8, "width": 32, "layers": 1, "heads": 2},
        "play_lmp": {"latent_dim": 8, "hidden_dim": 64, "recognition_dim": 16},
    }
    runs = {}
    for policy in BASELINES:
        cfg = train_config(out / f"{policy}.yaml", play_cache, out / policy, policy=policy, steps=20, **{policy: small[policy]})
        proc = run("train", "--config", str(cfg), "--json")
        assert proc.returncode == 0, proc.stderr[-3000:]
        runs[policy] = out / policy
    return runs


@pytest.mark.parametrize("policy", list(BASELINES))
def test_a_baseline_trains_and_its_checkpoint_names_it(run, baselines, policy):
    name, _ = BASELINES[policy]
    rows = [r for r in metrics(baselines[policy]) if r["loss"] is not None]
    assert rows and all(np.isfinite(r["loss"]) and r["unet_perplexity"] is None for r in rows)
    assert rows[-1]["language_perplexity"] is not None, "the same quantised language goal as PlayFusion"
    out = run("inspect-checkpoint", str(baselines[policy] / "checkpoints" / "last.safetensors"))
    assert out.returncode == 0, out.stderr
    assert f"{name} policy" in out.stdout and f"  {name}:" in out.stdout, out.stdout


def test_bad_baseline_settings_are_refused_with_the_field(run, tmp_path, play_cache):  # noqa: F811
    cfg = train_config(tmp_path / "bad.yaml", play_cache, tmp_path / "bad", policy="cbet", cbet={"bins": 1})
    proc = run("train", "--config", str(cfg))
    assert proc.returncode != 0 and "cbet.bins" in proc.stderr and "at least 2 bins" in proc.stderr, proc.stderr
    cfg = train_config(tmp_path / "typo.yaml", play_cache, tmp_path / "typo", policy="play_lmp", play_lmp={"betta": 0.1})
    proc = run("train", "--config", str(cfg))
    assert proc.returncode != 0 and "betta" in proc.stderr, proc.stderr


@pytest.mark.parametrize("policy", list(BASELINES))
def test_the_node_serves_a_baseline_from_its_checkpoint_alone(baselines, policy, tmp_path, ros_domain):
    node_name = f"pf_{policy}"
    log = open(tmp_path / "node.log", "w+")
    node = node_process.start_node(
        baselines[policy] / "checkpoints" / "last.safetensors", ros_args=["-r", f"__node:={node_name}"], domain=ros_domain, log=log
    )
    runner = RobotRunner(topics=NodeTopics(node=node_name))
    robot = runner.robot
    try:
        wait_for(
            lambda: (s := robot.last_status()) and s.state_name == "WAITING_FOR_INSTRUCTION", 45, "the node waiting for an instruction"
        )
        robot.say("raise the arm and close the gripper")  # a synthetic play instruction: far ones are refused
        wait_for(lambda: len(robot.snapshot(robot.chunks)) >= 2, 30, "two action chunks")
        t0 = time.monotonic()
        time.sleep(1.5)
        assert robot.last_status().state_name == "RUNNING"
        cmds = [m for t, m in robot.snapshot(robot.commands) if t >= t0]
        assert len(cmds) >= 100, f"{len(cmds)} commands in 1.5 s at 100 Hz"
        q = np.array([m.data for _, m in robot.snapshot(robot.commands)])
        for j, (lo, hi) in enumerate(FR3_POS):
            assert lo <= q[:, j].min() and q[:, j].max() <= hi, f"joint {j + 1} within its position limits"
        step = np.abs(np.diff(q, axis=0)).max(axis=0)
        assert np.all(step <= np.array(FR3_VEL) * 3 / 100), f"per-message steps {step}"
        assert np.abs(q[0] - np.array(HOME)).max() < 0.03, "the first command starts at the measured pose"
        chunk = robot.snapshot(robot.chunks)[-1][1]
        assert chunk.horizon == 16 and len(chunk.actions) == 16 * 8 and chunk.language_code == -1
    finally:
        runner.close()
        node_process.stop_node(node, timeout=10)
        log.seek(0)
        print(log.read()[-3000:])
