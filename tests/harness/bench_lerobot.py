"""LeRobotDataset import throughput and peak memory, beside the rosbag2 import of the same play, in one
run on this machine (launch_scripts/bench.sh runs it):

- play: generated bags (synthetic_play.py: a 96x96 camera at 10 Hz, joint states and commands at 50 Hz);
- rosbag2: `playfusion dataset import` of the bags;
- LeRobot: the same bags exported (`dataset export`, H.264 and AV1) and imported back (`dataset import
  --lerobot`); frames per second per camera (one camera, one frame per policy step);
- peak memory: the importer's maximum resident set (wait4's ru_maxrss) at N and 4N episodes.

Each import is timed three times, alternating the formats, and the medians are reported.

    python tests/harness/bench_lerobot.py [--episodes 12] [--json]
"""

import argparse
import json
import os
import pathlib
import shutil
import statistics
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
import synthetic_play  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
BIN = ROOT / "target" / "release" / "playfusion"


def timed(*args) -> tuple[float, str]:
    """Runs the CLI; returns (wall s, stdout)."""
    env = dict(os.environ)
    env.pop("LD_LIBRARY_PATH", None)
    t = time.perf_counter()
    p = subprocess.Popen([str(a) for a in args], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out, err = p.communicate()
    wall = time.perf_counter() - t
    if p.returncode != 0:
        sys.exit(f"{args[1:3]} failed:\n{err}")
    return wall, out


def peak_mib(*args) -> float:
    """The peak resident set of one run of the CLI, in MiB (Linux ru_maxrss is in KiB)."""
    env = dict(os.environ)
    env.pop("LD_LIBRARY_PATH", None)
    pid = os.fork()
    if pid == 0:
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, 1)
        os.dup2(null, 2)
        os.execve(str(BIN), [str(BIN), *map(str, args)], env)
    _, status, usage = os.wait4(pid, 0)
    if os.waitstatus_to_exitcode(status) != 0:
        sys.exit(f"{args[:3]} failed with {status}")
    return usage.ru_maxrss / 1024


def measure(tmp: pathlib.Path, episodes: int) -> dict:
    bags = tmp / f"bags_{episodes}"
    cfg = synthetic_play.generate(bags, episodes, image_size=96, seed=0)
    exports = {}
    for codec in ("h264", "av1"):
        exports[codec] = tmp / f"lerobot_{episodes}_{codec}"
        crf = "30" if codec == "av1" else "18"
        timed(BIN, "dataset", "export", "--config", cfg, "--lerobot", exports[codec], "--vcodec", codec, "--crf", crf)
    runs = {"rosbag2": [], "lerobot_h264": [], "lerobot_av1": []}
    steps = None
    for _round in range(3):
        wall, out = timed(BIN, "dataset", "import", "--config", cfg, "--out", tmp / "cache", "--json")
        runs["rosbag2"].append(wall)
        steps = sum(e["steps"] for e in json.loads(out))
        for codec, root in exports.items():
            wall, _ = timed(BIN, "dataset", "import", "--lerobot", root, "--out", tmp / "cache", "--json")
            runs[f"lerobot_{codec}"].append(wall)
    peaks = {
        "rosbag2": peak_mib("dataset", "import", "--config", cfg, "--out", tmp / "cache"),
        "lerobot_av1": peak_mib("dataset", "import", "--lerobot", exports["av1"], "--out", tmp / "cache"),
    }
    med = {k: statistics.median(v) for k, v in runs.items()}
    return {
        "episodes": episodes,
        "frames": steps,
        "bag_mib": sum(f.stat().st_size for f in bags.rglob("*.mcap")) / 2**20,
        "median_s": med,
        "frames_per_s": {k: steps / v for k, v in med.items()},
        "peak_mib": peaks,
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=12)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="pf_bench_lerobot_"))
    try:
        small = measure(tmp, args.episodes)
        large = measure(tmp, 4 * args.episodes)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        print(json.dumps({"small": small, "large": large}, indent=1))
        return
    n, big = args.episodes, 4 * args.episodes
    print(
        f"| import of the same play | frames/s per camera (96x96), {n} / {big} episodes | vs rosbag2 ({big}) | peak memory, {n} / {big} episodes |"
    )
    print("|---|---|---|---|")
    for key, name in (
        ("rosbag2", "rosbag2 (MCAP, raw images)"),
        ("lerobot_h264", "LeRobot v3.0, H.264"),
        ("lerobot_av1", "LeRobot v3.0, AV1"),
    ):
        ratio = large["frames_per_s"][key] / large["frames_per_s"]["rosbag2"]
        peak = " / ".join(f"{r['peak_mib'][key]:.0f} MiB" for r in (small, large)) if key in small["peak_mib"] else ""
        rates = " / ".join(f"{r['frames_per_s'][key]:.0f}" for r in (small, large))
        print(f"| {name} | {rates} ({small['frames']} / {large['frames']} frames) | {ratio:.2f}x | {peak} |")


if __name__ == "__main__":
    main()
