"""Data-parallel `playfusion train` on libtorch's c10d (Gloo over loopback), launched by the torch wheel's
own `torchrun` and by hand-set RANK/WORLD_SIZE: two ranks on half a batch each match one process on the
whole batch, their weights stay bit-identical, a lost rank stops the other with an error instead of a
hang, and bad launch settings are refused before any training."""

import json
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import yaml
from safetensors.numpy import load_file
from test_train import TINY, metrics, play_cache, train_config  # noqa: F401 (play_cache is a fixture)

TORCHRUN = [sys.executable, "-m", "torch.distributed.run"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def env(**extra) -> dict:
    e = {k: v for k, v in os.environ.items() if k not in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")}
    e.pop("LD_LIBRARY_PATH", None)  # the binary finds libtorch through its rpath
    e.update({k: str(v) for k, v in extra.items()})
    return e


def no_vq_model(tmp_path):
    """The tiny model without its two vector quantisers, whose data-dependent codebook initialisation
    sees B/2 windows on a rank and B in one process: without them the two runs are the same arithmetic."""
    m = yaml.safe_load(TINY.read_text())
    m["language"]["vq"]["enabled"] = m["unet"]["vq"]["enabled"] = False
    path = tmp_path / "tiny_no_vq.yaml"
    path.write_text(yaml.safe_dump(m))
    return path


def config(tmp_path, cache, name, **overrides):
    base = {
        "steps": 8,
        "batch_size": 16,
        "augmentation": {"random_shift_px": 0},
        "log_every_steps": 1,
        "checkpoint_every_steps": 8,
        "validation": {"fraction": 0.25, "every_steps": 4, "windows": 16},
        "distributed": {"verify_every_steps": 1, "timeout_s": 60},
    }
    base.update(overrides)
    return train_config(tmp_path / f"{name}.yaml", cache, tmp_path / name, **base)


def two_ranks(playfusion_bin, *train_args, stdout=subprocess.PIPE) -> list:
    """`playfusion --threads 1 train ARGS` as ranks 0 and 1 of 2, launched by hand as torchrun would."""
    port = free_port()
    args = [str(playfusion_bin), "--threads", "1", "train", *map(str, train_args)]
    launch = dict(WORLD_SIZE=2, MASTER_ADDR="127.0.0.1", MASTER_PORT=port)
    return [subprocess.Popen(args, env=env(RANK=r, **launch), stdout=stdout, stderr=subprocess.PIPE, text=True) for r in (0, 1)]


def summary(stdout: str) -> dict:
    return json.loads(stdout[stdout.index("{") :])


def test_two_ranks_on_half_batches_match_one_process_on_the_whole(playfusion_bin, run, play_cache, tmp_path):  # noqa: F811
    model = str(no_vq_model(tmp_path))
    one = run("--threads", "1", "train", "--config", str(config(tmp_path, play_cache, "one", model=model)), "--json")
    assert one.returncode == 0, one.stderr[-3000:]
    logs = tmp_path / "torchrun_logs"  # each rank's output in its own file (--redirects 3)
    cmd = [*TORCHRUN, "--nproc-per-node", "2", "--master-port", str(free_port()), "--log-dir", str(logs), "--redirects", "3"]
    cmd += ["--no-python", str(playfusion_bin)]
    cmd += ["--threads", "1", "train", "--config", str(config(tmp_path, play_cache, "two", model=model)), "--json"]
    two = subprocess.run(cmd, env=env(), capture_output=True, text=True, timeout=300)
    assert two.returncode == 0, two.stderr[-3000:]
    outs = sorted(logs.glob("*/attempt_0/*/stdout.log"))
    assert len(outs) == 2, list(logs.rglob("*"))
    reports = [summary(p.read_text())["distributed"] for p in outs]
    # Bit-identical after every step (each rank compares its variables with rank 0's).
    assert reports == [{"world_size": 2, "rank": r, "verified_steps": 8} for r in (0, 1)], reports
    losses = [(a["loss"], b["loss"]) for a, b in zip(metrics(tmp_path / "one"), metrics(tmp_path / "two")) if a["loss"] is not None]
    assert len(losses) == 8
    worst_loss = max(abs(a - b) for a, b in losses)
    a, b = load_file(tmp_path / "one/checkpoints/last.safetensors"), load_file(tmp_path / "two/checkpoints/last.safetensors")
    worst_weight = max(float(np.abs(a[k] - b[k]).max()) for k in a)
    print(f"two ranks vs one process over 8 steps: loss within {worst_loss:.2e}, weights within {worst_weight:.2e}")
    assert worst_loss < 1e-4 and worst_weight < 1e-4, (worst_loss, worst_weight)


def test_with_its_codebooks_a_two_rank_run_stays_bit_identical_and_resumes(playfusion_bin, play_cache, tmp_path):  # noqa: F811
    # The tiny model with both VQs: re-seeding follows rank 0 (its codebooks are broadcast), checked
    # bit for bit after every update; a run stopped at step 4 and resumed ends where an unbroken one does.
    def ranks(*train_args):
        procs = two_ranks(playfusion_bin, "--json", *train_args)
        outs = [p.communicate(timeout=300) for p in procs]
        for p, (_, err) in zip(procs, outs):
            assert p.returncode == 0, err[-3000:]
        return [summary(o) for o, _ in outs]

    whole = ranks("--config", config(tmp_path, play_cache, "whole"))
    assert [s["distributed"] for s in whole] == [{"world_size": 2, "rank": r, "verified_steps": 8} for r in (0, 1)]
    broken = config(tmp_path, play_cache, "broken")
    first = ranks("--config", broken, "--stop-after", 4)
    assert [s["steps_done"] for s in first] == [4, 4]
    ranks("--resume", tmp_path / "broken")
    a, b = load_file(tmp_path / "whole/checkpoints/last.safetensors"), load_file(tmp_path / "broken/checkpoints/last.safetensors")
    assert all(np.array_equal(a[k], b[k]) for k in a), "the resumed two-rank run differs from the unbroken one"


def test_a_lost_rank_stops_the_other_with_an_error_not_a_hang(playfusion_bin, play_cache, tmp_path):  # noqa: F811
    cfg = config(tmp_path, play_cache, "lost", steps=100000, log_every_steps=10, distributed={"timeout_s": 60})
    procs = two_ranks(playfusion_bin, "--config", cfg, stdout=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while not (tmp_path / "lost" / "metrics.csv").exists() or len((tmp_path / "lost" / "metrics.csv").read_text().splitlines()) < 3:
            assert time.monotonic() < deadline and procs[0].poll() is None, "the two ranks never started training"
            time.sleep(0.5)
        procs[1].send_signal(signal.SIGKILL)
        killed = time.monotonic()
        _, err = procs[0].communicate(timeout=90)
        took = time.monotonic() - killed
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    said = next((line for line in err.splitlines() if line.startswith("Error:")), err[-300:])
    print(f"rank 0 stopped {took:.1f} s after rank 1 was killed: {said[:400]}")
    assert procs[0].returncode != 0
    assert "rank 0 of 2" in err and "A peer rank stopped or became unreachable" in err, err[-2000:]
    assert took < 65, f"rank 0 took {took:.0f} s to notice"


def test_bad_launch_settings_are_refused_before_training(playfusion_bin, play_cache, tmp_path):  # noqa: F811
    def train(cfg, **launch):
        return subprocess.run(
            [str(playfusion_bin), "train", "--config", str(cfg)], env=env(**launch), capture_output=True, text=True, timeout=60
        )

    cfg = config(tmp_path, play_cache, "bad", distributed={"timeout_s": 5})
    p = train(cfg, RANK=0)
    assert p.returncode != 0 and "WORLD_SIZE" in p.stderr and "unset" in p.stderr, p.stderr
    p = train(cfg, RANK=2, WORLD_SIZE=2)
    assert p.returncode != 0 and "WORLD_SIZE - 1" in p.stderr, p.stderr
    odd = config(tmp_path, play_cache, "odd", batch_size=15)
    p = train(odd, RANK=0, WORLD_SIZE=2, MASTER_PORT=free_port())
    assert p.returncode != 0 and "batch_size 15 does not split over WORLD_SIZE 2" in p.stderr, p.stderr
    p = train(cfg, RANK=1, WORLD_SIZE=2, MASTER_ADDR="127.0.0.1", MASTER_PORT=free_port())  # rank 0 never comes
    assert p.returncode != 0 and "rank 1 of 2: the rendezvous failed" in p.stderr, p.stderr[-2000:]
    assert not (tmp_path / "bad" / "train_state.safetensors").exists()
