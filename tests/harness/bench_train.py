"""Training and import throughput, measured in one run on this machine (launch_scripts/bench.sh runs it):

- import: `playfusion dataset import` of generated play bags (synthetic_play.py, 96x96 camera at 10 Hz,
  joint states and commands at 50 Hz), median of 3 runs: bag MB/s, messages/s, policy steps/s;
- trainer: `playfusion train` with the CPU preset at batch 32 (loader thread, augmentation, EMA, metrics
  included), the median samples/s over its log windows after the first;
- bare step: `playfusion bench` training update at batch 32 (no data loading, no EMA);
- PyTorch eager: the same network's update at batch 32 (reference_bench.py --only-train).

    python tests/harness/bench_train.py [--episodes 12] [--steps 60]
"""

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

import yaml

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import synthetic_play  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
BIN = ROOT / "target" / "release" / "playfusion"


def sh(*args):
    env = dict(os.environ)
    env.pop("LD_LIBRARY_PATH", None)
    proc = subprocess.run([str(a) for a in args], cwd=ROOT, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        sys.exit(f"{args[0]} failed:\n{proc.stderr}")
    return proc.stdout


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=12)
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--batch", type=int, default=32)
    args = ap.parse_args()
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="pf_bench_train_"))
    cfg = synthetic_play.generate(tmp / "bags", args.episodes, image_size=96, seed=0)
    bag_bytes = sum(f.stat().st_size for f in (tmp / "bags").rglob("*.mcap"))
    times, summary = [], None
    for i in range(3):
        t = time.perf_counter()
        summary = json.loads(sh(BIN, "dataset", "import", "--config", cfg, "--out", tmp / f"cache{i}", "--json"))
        times.append(time.perf_counter() - t)
    imp = statistics.median(times)
    steps = sum(e["steps"] for e in summary)
    duration = sum(e["duration_s"] for e in summary)
    # Joint states, arm and gripper commands at the control rate, images at the camera rate.
    messages = round(duration * (3 * synthetic_play.CONTROL_HZ + synthetic_play.CAMERA_HZ))
    train_cfg = {
        "model": str(ROOT / "config/model/cpu.yaml"),
        "dataset": str(tmp / "cache0"),
        "out_dir": str(tmp / "run"),
        "steps": args.steps,
        "batch_size": args.batch,
        "log_every_steps": 10,
        "checkpoint_every_steps": 10**6,
        "validation": {"fraction": 0.1, "every_steps": 10**6, "windows": 8},
    }
    (tmp / "train.yaml").write_text(yaml.safe_dump(train_cfg))
    sh(BIN, "train", "--config", tmp / "train.yaml", "--json")
    rows = [line.split(",") for line in (tmp / "run" / "metrics.csv").read_text().splitlines()]
    col = rows[0].index("samples_per_s")
    rates = [float(r[col]) for r in rows[1:] if r[col]][1:]
    bare = json.loads(
        sh(BIN, "bench", "--model", "config/model/cpu.yaml", "--batch", args.batch, "--train-iters", 10, "--sample-iters", 1, "--json")
    )
    ref = json.loads(
        sh(
            sys.executable,
            "tests/harness/reference_bench.py",
            "--model",
            "config/model/cpu.yaml",
            "--only-train",
            "--train-batch",
            args.batch,
            "--iters",
            10,
        )
    )
    out = {
        "import": {
            "bags": args.episodes,
            "bag_mib": bag_bytes / 2**20,
            "play_s": duration,
            "median_s": imp,
            "mib_per_s": bag_bytes / 2**20 / imp,
            "messages_per_s": messages / imp,
            "steps_per_s": steps / imp,
        },
        "trainer_samples_per_s_median": statistics.median(rates),
        "bare_step_samples_per_s": args.batch / (bare["train_step_ms_median"] / 1e3),
        "pytorch_samples_per_s": ref["train"]["train_samples_per_s"],
        "batch": args.batch,
        "threads": ref["threads"],
    }
    print(json.dumps(out, indent=2))
    i = out["import"]
    print(
        f"| import, {args.episodes} bags ({i['bag_mib']:.1f} MiB, {i['play_s']:.0f} s of play) | {i['median_s']:.2f} s: {i['mib_per_s']:.0f} MiB/s, {i['messages_per_s']:.0f} messages/s, {i['steps_per_s']:.0f} steps/s | | |"
    )
    t, b, r = out["trainer_samples_per_s_median"], out["bare_step_samples_per_s"], out["pytorch_samples_per_s"]
    print(f"| cpu: `playfusion train`, batch {args.batch} | {t:.0f} samples/s (bare update {b:.0f}) | {r:.0f} samples/s | {t / r:.2f}x |")


if __name__ == "__main__":
    main()
