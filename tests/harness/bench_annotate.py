"""`playfusion annotate` speed, in one run on this machine (launch_scripts/bench.sh runs it):

- frame requests: 100 requests for frames at random times of a 60 s recording (10 Hz camera), answered
  as JPEG, median and 90th percentile, at 96x96 and at 640x480 (targets: 50 ms and 150 ms medians);
- labelling: tests/browser/annotate.mjs in Debian's Chromium labels 3 segments of the 96x96 recording
  (target: under 10 s of wall time).

    python tests/harness/bench_annotate.py [--json]
"""

import argparse
import json
import pathlib
import random
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from play_bag import PlayBag  # noqa: E402
from test_annotate import Server  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
BIN = ROOT / "target" / "release" / "playfusion"


def recording(path: pathlib.Path, width: int, height: int, seconds: float = 60.0) -> pathlib.Path:
    """A camera at 10 Hz (smooth moving pictures with sensor noise) and joint states at 50 Hz."""
    rng = np.random.default_rng(0)
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    names = [f"fr3_joint{i}" for i in range(1, 8)] + ["fr3_finger_joint1", "fr3_finger_joint2"]
    with PlayBag(path, topics=("camera", "joint_states")) as bag:
        for k in range(int(seconds * 50)):
            t_ns = 10**9 + k * 20_000_000
            q = np.r_[np.sin(0.3 * k / 50 + np.arange(7)), [0.04, 0.04] if (k // 400) % 2 else [0.0, 0.0]]
            bag.joint_state(t_ns, names, q.tolist())
            if k % 5 == 0:
                cx = width / 2 + width / 3 * np.sin(k / 150)
                img = np.stack(
                    [x / width * 200, y / height * 200, 100 + 100 * ((x - cx) ** 2 + (y - height / 2) ** 2 < (height / 5) ** 2)], -1
                )
                img = np.clip(img + rng.normal(0, 4, img.shape), 0, 255).astype(np.uint8)
                bag.image(t_ns, img)
    return path


def frame_times(server: Server, duration: float, n: int = 100) -> list[float]:
    rnd = random.Random(0)
    out = []
    server.get("/api/frame?rec=0&cam=0&t=0.5")  # warm
    for _ in range(n):
        t = rnd.uniform(0, duration)
        t0 = time.perf_counter()
        status, body = server.get(f"/api/frame?rec=0&cam=0&t={t:.3f}")
        out.append((time.perf_counter() - t0) * 1000)
        assert status == 200 and body[:2] == b"\xff\xd8", status
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    tmp = pathlib.Path(tempfile.mkdtemp(prefix="pf_bench_annotate_"))
    result = {}
    for w, h in ((96, 96), (640, 480)):
        rec = recording(tmp / f"play_{w}x{h}", w, h)
        s = Server(BIN, [rec], tmp / f"a_{w}.yaml", "--suggest", "false")
        try:
            ms = frame_times(s, 59.5)
            entry = {"median_ms": statistics.median(ms), "p90_ms": sorted(ms)[89], "requests": len(ms)}
            if w == 96:
                out = tmp / "browser"
                out.mkdir()
                p = subprocess.run(
                    ["node", str(ROOT / "tests/browser/annotate.mjs"), s.url, str(out)], capture_output=True, text=True, timeout=180
                )
                if p.returncode != 0:
                    sys.exit(p.stderr)
                entry["label_ms"] = json.loads(p.stdout.strip().splitlines()[-1])["steps"]["label_ms"]
            result[f"{w}x{h}"] = entry
        finally:
            s.stop()
    if args.json:
        print(json.dumps(result, indent=1))
        return
    print("| `playfusion annotate` | measured | target |")
    print("|---|---|---|")
    for size, target in (("96x96", 50), ("640x480", 150)):
        r = result[size]
        print(
            f"| frame request, {size} JPEG, 100 random times of 60 s | median {r['median_ms']:.1f} ms, p90 {r['p90_ms']:.1f} ms | {target} ms |"
        )
    print(f"| Chromium labels 3 segments of a 60 s recording (Playwright) | {result['96x96']['label_ms'] / 1000:.1f} s | 10 s |")


if __name__ == "__main__":
    main()
