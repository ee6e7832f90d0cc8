"""The completion detector through the CLI: `playfusion train-completion` trains one from the hindsight
annotations and scores it on held-out recordings; the bundled detector tells done from not done in a
recording it never trained on, where an untrained one cannot; a saved detector scores the same when
reloaded; and bad set-ups are refused with messages that say what to do: a policy
given where a detector belongs, a detector beside a policy that sees other observations, a threshold
that is not a probability."""

import json
import os
import subprocess

import node_process
import pytest
from test_node import checkpoint  # noqa: F401  (the fixture: a briefly trained tiny policy)


@pytest.fixture(scope="module")
def detector(run, tmp_path_factory, kitchen_policy):
    out = tmp_path_factory.mktemp("completion") / "detector.safetensors"
    proc = run(
        "--threads",
        "2",
        "train-completion",
        "--checkpoint",
        str(kitchen_policy.trained),
        "--dataset",
        str(kitchen_policy.cache),
        "--out",
        str(out),
        "--steps",
        "400",
        "--batch",
        "32",
        "--json",
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out, json.loads(proc.stdout[proc.stdout.index("{") :])


def test_training_a_detector_reports_its_pairs_and_held_out_scores(detector):
    _, r = detector
    assert (
        r["training_pairs_done"] > 100
        and r["training_pairs_not_done"] > 100
        and 0 < r["training_pairs_hard"] < r["training_pairs_not_done"]
    )
    assert r["warm_started_tensors"] > 0, "the detector starts from what the policy learned to see"
    assert r["held_out_pairs"]["pairs"] > 50
    s = r["held_out_segments"]
    assert s["segments"] >= 1 and s["on_time"] + s["early"] + s["missed"] == s["segments"]
    assert len(r["held_out_sweep"]) == 15 and len(r["held_out_traces"]) == s["segments"]


def test_the_bundled_detector_sees_when_a_task_is_done_in_a_recording_it_never_trained_on(run, root, kitchen_policy):
    """kitchen_0007 of the bundled play is one of the recordings the bundled detector (and policy) held
    out; scored there, the trained detector separates done from not done and fires on time, where the
    same network untrained (warm-started vision, random head) does not."""

    def score(*init):
        proc = run(
            "--threads",
            "2",
            "train-completion",
            "--checkpoint",
            str(root / "config/policies/kitchen.safetensors"),
            "--dataset",
            str(kitchen_policy.cache),
            *init,
            "--steps",
            "0",
            "--held-out",
            "kitchen_0007",
            "--out",
            str(kitchen_policy.run_dir / "scored.safetensors"),
            "--json",
            timeout=600,
        )
        assert proc.returncode == 0, proc.stderr[-2000:]
        return json.loads(proc.stdout[proc.stdout.index("{") :])

    trained, untrained = score("--init", str(root / "config/policies/kitchen.completion.safetensors")), score()
    assert trained["held_out_recordings"] == ["kitchen_0007"]
    p, u = trained["held_out_pairs"], untrained["held_out_pairs"]
    assert p["pairs"] > 100 and p["accuracy"] >= 0.9 and p["accuracy"] >= u["accuracy"] + 0.3, (p, u)
    assert p["mean_p_done"] - p["mean_p_not_done"] >= 0.6, p
    assert trained["held_out_segments"]["on_time"] == trained["held_out_segments"]["segments"] >= 1, trained["held_out_segments"]


def test_a_saved_detector_scores_the_same_when_reloaded(run, detector, kitchen_policy, tmp_path):
    path, r = detector
    proc = run(
        "--threads",
        "2",
        "train-completion",
        "--checkpoint",
        str(kitchen_policy.trained),
        "--dataset",
        str(kitchen_policy.cache),
        "--init",
        str(path),
        "--steps",
        "0",
        "--out",
        str(tmp_path / "again.safetensors"),
        "--json",
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    again = json.loads(proc.stdout[proc.stdout.index("{") :])
    assert again["held_out_pairs"] == r["held_out_pairs"] and again["held_out_segments"] == r["held_out_segments"]


def test_bad_detector_setups_are_refused_with_what_to_do(run, playfusion_bin, root, detector, kitchen_policy, checkpoint, tmp_path):  # noqa: F811
    path, _ = detector
    proc = run(
        "train-completion",
        "--checkpoint",
        str(kitchen_policy.trained),
        "--dataset",
        str(kitchen_policy.cache),
        "--init",
        str(kitchen_policy.trained),
        "--steps",
        "0",
        "--out",
        str(tmp_path / "x.safetensors"),
    )
    assert proc.returncode != 0 and "not a playfusion-completion file" in proc.stderr, proc.stderr
    proc = run(
        "train-completion", "--checkpoint", str(kitchen_policy.trained), "--dataset", str(kitchen_policy.cache), "--threshold", "1.5"
    )
    assert proc.returncode != 0 and "--threshold 1.5" in proc.stderr, proc.stderr
    env = dict(os.environ, ROS_DOMAIN_ID=str(node_process.fresh_domain()))
    env.pop("LD_LIBRARY_PATH", None)
    serve = [str(playfusion_bin), "serve", "--run-for-s", "5"]
    proc = subprocess.run(
        serve
        + [
            "--config",
            "config/node/kitchen_sim.yaml",
            "--checkpoint",
            str(kitchen_policy.trained),
            "--completion-detector",
            str(kitchen_policy.trained),
        ],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode != 0 and "not a playfusion-completion file" in proc.stderr, proc.stderr[-2000:]
    proc = subprocess.run(
        serve + ["--config", "config/node/franka_fr3.yaml", "--checkpoint", str(checkpoint), "--completion-detector", str(path)],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert (
        proc.returncode != 0
        and "reads other observations than the policy" in proc.stderr
        and "train-completion --checkpoint" in proc.stderr
    ), proc.stderr[-2000:]
