"""The trainer end to end through the CLI: the demo policy trained on the bundled kitchen play brings the
held-out open-loop error well below the untrained model's and `playfusion codebook` draws its figure;
on play bags written with `rosbags` (synthetic_play.py) and imported with `playfusion dataset import`, a
resumed run repeats an uninterrupted one, the GCBC baseline and the ablations train from the same
config, and bad set-ups are refused with messages that name the problem."""

import json
import pathlib

import numpy as np
import pytest
import synthetic_play
import yaml
from safetensors.numpy import load_file

ROOT = pathlib.Path(__file__).resolve().parents[2]
TINY = ROOT / "tests" / "data" / "tiny_play_model.yaml"


@pytest.fixture(scope="module")
def play_cache(tmp_path_factory, run):
    out = tmp_path_factory.mktemp("play")
    cfg = synthetic_play.generate(out / "bags", episodes=12, image_size=16, seed=0)
    proc = run("dataset", "import", "--config", str(cfg), "--out", str(out / "cache"))
    assert proc.returncode == 0, proc.stderr
    return out / "cache"


def train_config(path, cache, out_dir, **overrides):
    cfg = {
        "model": str(TINY),
        "dataset": str(cache),
        "out_dir": str(out_dir),
        "steps": 40,
        "batch_size": 32,
        "seed": 3,
        "optimizer": {"learning_rate": 2e-3, "warmup_steps": 30},
        "validation": {"fraction": 0.25, "every_steps": 20, "windows": 32},
        "augmentation": {"random_shift_px": 1},
        "checkpoint_every_steps": 20,
        "log_every_steps": 5,
    }
    for k, v in overrides.items():
        cfg[k] = v
    path.write_text(yaml.safe_dump(cfg))
    return path


def metrics(run_dir):
    lines = (run_dir / "metrics.csv").read_text().splitlines()
    head = lines[0].split(",")
    return [{k: (float(v) if v else None) for k, v in zip(head, row.split(","))} for row in lines[1:]]


def test_training_lowers_the_held_out_open_loop_error(run, tmp_path, kitchen_policy):
    # The demo policy (conftest.kitchen_policy: config/train/demo.yaml, 600 steps on the bundled Franka
    # Kitchen play, kitchen_0003 held out), trained through the CLI as demo.sh trains it. Measured figures
    # and the reasoning behind the bars: docs/tests.md "Replay tests and the demo policy".
    s, cfg, run_dir = kitchen_policy.summary, kitchen_policy.config, kitchen_policy.run_dir
    steps = cfg["steps"]
    assert s["finished"] and s["steps_done"] == steps and s["held_out_recordings"] == ["kitchen_0003"]
    u, last = s["untrained"], s["last"]
    assert last["executed_rmse_rad"] < 0.6 * u["executed_rmse_rad"], s
    assert last["action_rmse_rad"] < 0.65 * u["action_rmse_rad"], s
    assert last["action_loss"] < 0.1 * u["action_loss"], s
    for name in ["step_0000000", f"step_{steps:07d}", "last", "best"]:
        assert (run_dir / "checkpoints" / f"{name}.safetensors").exists(), name
    assert (run_dir / "training.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = metrics(run_dir)
    log, every = cfg["log_every_steps"], cfg["validation"]["every_steps"]
    assert [r["step"] for r in rows if r["loss"] is not None] == list(range(log, steps + 1, log))
    assert [r["step"] for r in rows if r["val_action_rmse_rad"] is not None] == list(range(0, steps + 1, every))
    assert all(r["unet_perplexity"] >= 1 and 0 < r["language_fraction_used"] <= 1 for r in rows if r["loss"] is not None)
    # The gradient norm is logged before clipping: positive and finite on every logged step.
    assert all(0 < r["grad_norm"] < 1e6 for r in rows if r["loss"] is not None), [r["grad_norm"] for r in rows]
    proc = run("inspect-checkpoint", str(run_dir / "checkpoints" / "best.safetensors"))
    assert proc.returncode == 0 and "PlayFusion policy" in proc.stdout, proc.stderr
    # The codebook figure: one row per training instruction, each with its language code.
    proc = run(
        "codebook",
        "--checkpoint",
        str(kitchen_policy.trained),
        "--data",
        str(kitchen_policy.cache),
        "--out",
        str(tmp_path / "codebook.png"),
        "--windows",
        "4",
    )
    assert proc.returncode == 0, proc.stderr
    codes = json.loads((tmp_path / "codebook.json").read_text())
    segments = yaml.safe_load((ROOT / "tests" / "data" / "kitchen_play" / "annotations.yaml").read_text())["segments"]
    assert {c["instruction"] for c in codes} >= {x["instruction"] for x in segments if x["bag"] != "kitchen_0003"}
    assert all(c["language_code"] is not None and sum(c["unet_code_counts"].values()) > 0 for c in codes)
    assert (tmp_path / "codebook.png").read_bytes()[:4] == b"\x89PNG"


def test_resume_repeats_the_uninterrupted_run(run, tmp_path, play_cache):
    whole = train_config(tmp_path / "whole.yaml", play_cache, tmp_path / "whole")
    assert run("train", "--config", str(whole)).returncode == 0
    split = train_config(tmp_path / "split.yaml", play_cache, tmp_path / "split")
    first = run("train", "--config", str(split), "--stop-after", "20")
    assert first.returncode == 0, first.stderr
    assert json.loads((tmp_path / "split" / "summary.json").read_text())["steps_done"] == 20
    refused = run("train", "--config", str(split))
    assert refused.returncode != 0 and "--resume" in refused.stderr
    second = run("train", "--resume", str(tmp_path / "split"))
    assert second.returncode == 0, second.stderr
    a, b = metrics(tmp_path / "whole"), metrics(tmp_path / "split")
    assert [r["step"] for r in a] == [r["step"] for r in b]
    for ra, rb in zip(a, b):
        for key in ["loss", "action_loss", "learning_rate", "grad_norm", "unet_perplexity", "val_action_loss", "val_action_rmse_rad"]:
            if ra[key] is None:
                assert rb[key] is None
            else:
                assert rb[key] == pytest.approx(ra[key], rel=1e-5, abs=1e-7), (ra["step"], key)
    wa, wb = (
        load_file(str(tmp_path / "whole" / "checkpoints" / "last.safetensors")),
        load_file(str(tmp_path / "split" / "checkpoints" / "last.safetensors")),
    )
    assert wa.keys() == wb.keys()
    assert max(float(np.abs(wa[k] - wb[k]).max()) for k in wa) < 1e-5


def test_sigterm_saves_the_state_and_the_run_resumes(playfusion_bin, run, tmp_path, play_cache):
    """A scheduler's SIGTERM (SLURM, systemd, docker stop) saves like Ctrl-C: exit 0, the state on disk
    complete (no partial files), and --resume finishes the run."""
    import os
    import signal
    import subprocess
    import time

    cfg = train_config(tmp_path / "t.yaml", play_cache, tmp_path / "t", steps=100000)
    env = dict(os.environ)
    env.pop("LD_LIBRARY_PATH", None)
    proc = subprocess.Popen(
        [str(playfusion_bin), "train", "--config", str(cfg), "--threads", "1"],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    csv = tmp_path / "t" / "metrics.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not (csv.exists() and len(csv.read_text().splitlines()) > 4):
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err[-2000:]
    done = json.loads((tmp_path / "t" / "summary.json").read_text())["steps_done"]
    assert 0 < done < 100000
    left = [p.name for p in (tmp_path / "t").rglob("*") if p.name.startswith(".")]
    assert left == [], f"partial files left behind: {left}"
    resumed = run("train", "--resume", str(tmp_path / "t"), "--stop-after", str(done + 10))
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert json.loads((tmp_path / "t" / "summary.json").read_text())["steps_done"] == done + 10


def test_a_run_with_relative_paths_resumes_from_anywhere_and_extends(playfusion_bin, run, tmp_path, play_cache):
    """A config with paths relative to itself (as the presets are) trains; --resume then works from
    another working directory, `--steps` extends the finished run (the cosine re-spread over the new
    total, so the learning rate rises again), and shortening it below the step reached is refused."""
    import os
    import subprocess

    cfg_dir = tmp_path / "cfg"
    cfg_dir.mkdir()
    rel = lambda p: os.path.relpath(p, cfg_dir)
    cfg = train_config(cfg_dir / "t.yaml", play_cache, "../run", steps=20, model=rel(TINY), dataset=rel(play_cache))
    assert run("train", "--config", str(cfg)).returncode == 0
    saved = yaml.safe_load((tmp_path / "run" / "train_config.yaml").read_text())
    assert saved["out_dir"] == "." and not os.path.isabs(saved["dataset"]), saved
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "LD_LIBRARY_PATH"}
    resume = lambda *a: subprocess.run(
        [str(playfusion_bin), "train", "--resume", "../run", *a], cwd=elsewhere, env=env, capture_output=True, text=True, timeout=600
    )
    extended = resume("--steps", "30")
    assert extended.returncode == 0, extended.stderr[-2000:]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["steps_done"] == 30 and summary["finished"], summary
    assert yaml.safe_load((tmp_path / "run" / "train_config.yaml").read_text())["steps"] == 30
    rates = {r["step"]: r["learning_rate"] for r in metrics(tmp_path / "run") if r["learning_rate"] is not None}
    assert rates[25] > 5 * rates[20], rates  # near 0 at the old end, then the restarted cosine
    shortened = resume("--steps", "10")
    assert shortened.returncode != 0 and "--steps" in shortened.stderr, shortened.stderr[-2000:]


def test_a_failed_import_leaves_the_existing_cache_as_it_was(run, tmp_path, play_cache):
    import shutil

    cache = tmp_path / "cache"
    shutil.copytree(play_cache, cache)
    before = sorted(str(p.relative_to(cache)) for p in cache.rglob("*"))
    bags = tmp_path / "bags"
    cfg = synthetic_play.generate(bags, episodes=3, image_size=16, seed=1)
    victim = sorted(p for p in bags.iterdir() if p.is_dir())[-1]
    for f in victim.rglob("*"):
        if f.is_file() and f.suffix in (".mcap", ".db3"):
            f.write_bytes(f.read_bytes()[:200])  # the last bag is cut short: the import fails on it
    proc = run("dataset", "import", "--config", str(cfg), "--out", str(cache))
    assert proc.returncode != 0
    assert sorted(str(p.relative_to(cache)) for p in cache.rglob("*")) == before, "the old cache is untouched"
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == [], "no partial cache left beside it"


def test_gcbc_and_ablations_train_from_the_same_config(run, tmp_path, play_cache):
    gcbc = train_config(tmp_path / "gcbc.yaml", play_cache, tmp_path / "gcbc", policy="gcbc", steps=20)
    proc = run("train", "--config", str(gcbc), "--json")
    assert proc.returncode == 0, proc.stderr
    rows = [r for r in metrics(tmp_path / "gcbc") if r["loss"] is not None]
    assert rows and all(r["unet_perplexity"] is None and r["loss"] == pytest.approx(r["action_loss"]) for r in rows)
    ablated = train_config(
        tmp_path / "abl.yaml",
        play_cache,
        tmp_path / "abl",
        steps=10,
        ablation={"unet_vq": False, "language_codebook_size": 8, "diffusion_train_steps": 20},
    )
    proc = run("train", "--config", str(ablated))
    assert proc.returncode == 0, proc.stderr
    out = run("inspect-checkpoint", str(tmp_path / "abl" / "checkpoints" / "last.safetensors")).stdout
    assert "VQ false" in out and "(8 codes)" in out and "N 20" in out, out
    assert all(r["unet_perplexity"] is None for r in metrics(tmp_path / "abl") if r["loss"] is not None)


def test_a_distillation_logs_the_students_gap_to_its_teacher_at_one_step_and_at_its_served_steps(run, tmp_path, play_cache):
    # A tiny teacher, then `playfusion distill` on it: every validation row has the 1-step gap
    # (val_action_loss) and the gap at the 2 steps it is served at (val_teacher_gap_served); training
    # rows leave the second empty.
    teacher = train_config(tmp_path / "teacher.yaml", play_cache, tmp_path / "teacher", steps=20)
    assert run("train", "--config", str(teacher)).returncode == 0
    cfg = yaml.safe_load(teacher.read_text())
    cfg.update(
        out_dir=str(tmp_path / "student"),
        policy="consistency",
        steps=10,
        validation={"fraction": 0.25, "every_steps": 5, "windows": 16},
        checkpoint_every_steps=5,
        consistency={
            "teacher": str(tmp_path / "teacher" / "checkpoints" / "last.safetensors"),
            "sampling": {"chain_timesteps": [45, 10], "steps": 2, "renoise": "deterministic"},
        },
    )
    (tmp_path / "student.yaml").write_text(yaml.safe_dump(cfg))
    proc = run("distill", "--config", str(tmp_path / "student.yaml"))
    assert proc.returncode == 0, proc.stderr
    assert "gap to the teacher at the served steps" in proc.stdout + proc.stderr
    rows = metrics(tmp_path / "student")
    validated = [r for r in rows if r["val_action_loss"] is not None]
    assert [r["step"] for r in validated] == [0, 5, 10], rows
    assert all(r["val_teacher_gap_served"] is not None and r["val_teacher_gap_served"] >= 0 for r in validated), validated
    assert any(r["val_teacher_gap_served"] != r["val_action_loss"] for r in validated), "2 steps are not 1"
    assert all(r["val_teacher_gap_served"] is None for r in rows if r["val_action_loss"] is None)


def test_bad_setups_are_refused_with_what_to_do(run, tmp_path, play_cache):
    cfg = train_config(tmp_path / "a.yaml", play_cache.parent / "nowhere", tmp_path / "a")
    proc = run("train", "--config", str(cfg))
    assert proc.returncode != 0 and "nowhere" in proc.stderr and "dataset import" in proc.stderr
    wrong = tmp_path / "wrong_model.yaml"
    m = yaml.safe_load(TINY.read_text())
    m["cameras"] = [{"name": "front", "height": 24, "width": 24}]
    wrong.write_text(yaml.safe_dump(m))
    proc = run("train", "--config", str(train_config(tmp_path / "b.yaml", play_cache, tmp_path / "b", model=str(wrong))))
    assert proc.returncode != 0 and "16x16 in the dataset, 24x24 in the model" in proc.stderr
    proc = run("train", "--config", str(train_config(tmp_path / "c.yaml", play_cache, tmp_path / "c", batch_size=0)))
    assert proc.returncode != 0 and "batch_size" in proc.stderr
    proc = run(
        "train", "--config", str(train_config(tmp_path / "d.yaml", play_cache, tmp_path / "d", validation={"recordings": ["play_999"]}))
    )
    assert proc.returncode != 0 and "play_999" in proc.stderr
    proc = run("train", "--resume", str(tmp_path / "never_trained"))
    assert proc.returncode != 0 and "never_trained" in proc.stderr
