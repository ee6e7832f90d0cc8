"""Data-parallel training throughput: `playfusion train` on one process against two ranks (RANK and
WORLD_SIZE set by hand, as torchrun sets them; Gloo over loopback), 1 thread per rank, the same global
batch, and for reference one process with 2 threads, alternating the three for `--rounds` rounds.
Prints a Markdown table of the median samples/s.

    python tests/harness/bench_distributed.py [--model config/model/kitchen.yaml] [--steps 60] [--rounds 3]
"""

import argparse
import json
import os
import pathlib
import socket
import statistics
import subprocess
import tempfile

import yaml

ROOT = pathlib.Path(__file__).resolve().parents[2]
BIN = ROOT / "target" / "release" / "playfusion"
BUNDLE = ROOT / "tests" / "data" / "kitchen_play"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def train(cfg: pathlib.Path, world: int, threads: int = 1) -> float:
    """Median samples/s (global batch) of one run with `world` ranks of `threads` threads each."""
    env = {k: v for k, v in os.environ.items() if k != "LD_LIBRARY_PATH"}
    port = str(free_port())
    procs = []
    for rank in range(world):
        e = dict(env, RANK=str(rank), WORLD_SIZE=str(world), MASTER_ADDR="127.0.0.1", MASTER_PORT=port) if world > 1 else env
        cmd = [str(BIN), "--threads", str(threads), "train", "--config", str(cfg), "--json"]
        procs.append(subprocess.Popen(cmd, env=e, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True))
    outs = [p.communicate(timeout=1800)[0] for p in procs]
    assert all(p.returncode == 0 for p in procs), "a rank failed"
    return json.loads(outs[0][outs[0].index("{") :])["samples_per_s_median"]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=str(ROOT / "config" / "model" / "kitchen.yaml"))
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = pathlib.Path(tmp)
        subprocess.run(
            [str(BIN), "dataset", "import", "--config", str(BUNDLE / "dataset.yaml"), "--out", str(tmp / "cache")],
            check=True,
            capture_output=True,
        )
        rates = {1: [], 2: [], "1x2": []}
        for r in range(a.rounds):
            for world in (1, 2, "1x2"):
                cfg = tmp / f"w{world}_r{r}.yaml"
                cfg.write_text(
                    yaml.safe_dump(
                        {
                            "model": a.model,
                            "dataset": str(tmp / "cache"),
                            "out_dir": str(tmp / f"run_w{world}_r{r}"),
                            "steps": a.steps,
                            "batch_size": a.batch,
                            "validation": {"recordings": ["kitchen_0003"], "every_steps": 10 * a.steps},
                            "checkpoint_every_steps": 10 * a.steps,
                            "log_every_steps": 10,
                            "distributed": {"verify_every_steps": 0},
                        }
                    )
                )
                rates[world].append(train(cfg, 1, 2) if world == "1x2" else train(cfg, world))
    one, two, threaded = (statistics.median(rates[k]) for k in (1, 2, "1x2"))
    print(
        "| model | global batch | world 1 (1 thread) | world 2 (1 thread per rank) | speed-up | world 1 with 2 threads (reference) | rounds |"
    )
    print("|---|---|---|---|---|---|---|")
    print(
        f"| {pathlib.Path(a.model).name} | {a.batch} | {one:.0f} samples/s | {two:.0f} samples/s | {two / one:.2f}x | "
        f"{threaded:.0f} samples/s ({threaded / one:.2f}x) | {a.rounds} |"
    )
    print("raw:", json.dumps(rates))


if __name__ == "__main__":
    main()
