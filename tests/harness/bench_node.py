"""Benchmark of the running node (not a test; launch_scripts/bench.sh runs it): `playfusion serve` with
the cpu preset against the stand-in robot over DDS, re-planning back to back (continuous_replanning),
at 100 Hz and 500 Hz with DDIM 10 and at 100 Hz with DDPM 50, and at 100 Hz with DDIM 10 without the
fresh-frame lookahead (fresh_frame_lookahead_ms 0: planning does not wait for a new frame). Reports the node's own loop statistics:
command interval p50 / p99 / max, gaps over two periods, inference time, observation-to-command
latency, CPU use and peak memory."""

import json
import os
import pathlib
import subprocess
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).parent))
import node_process  # noqa: E402
from node_params import ros_params  # noqa: E402
from robot import RobotRunner  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
EXE = ROOT / "target" / "release" / "playfusion"
OUT = ROOT / ".cache" / "bench"


def sleep_loop_reference(rate, seconds):
    """The machine's own floor: a plain sleep loop at `rate`, no work, in this process (same run)."""
    period, intervals, last = 1.0 / rate, [], time.monotonic()
    deadline, end = last, last + seconds
    while last < end:
        deadline += period
        time.sleep(max(0.0, deadline - time.monotonic()))
        now = time.monotonic()
        intervals.append((now - last) * 1e3)
        last = now
    intervals.sort()
    return intervals[len(intervals) // 2], intervals[int(len(intervals) * 0.99)], intervals[-1], sum(x > 2e3 / rate for x in intervals)


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    ckpt = OUT / "node_policy" / "demo_policy.safetensors"
    if not ckpt.exists():
        subprocess.run([str(EXE), "demo", "--steps", "20", "--out", str(ckpt.parent)], cwd=ROOT, check=True, capture_output=True)
    os.environ["ROS_DOMAIN_ID"] = "77"
    runner = RobotRunner(image_size=(96, 96))
    rows = []
    try:
        plan = [(100, "ddim", 10, 100), (100, "ddim", 10, 0), (500, "ddim", 10, 100), (100, "ddpm", 50, 100)]
        if len(sys.argv) > 1:
            plan = plan[: int(sys.argv[1])]
        for rate, sampler, steps, lookahead in plan:
            params = ros_params(
                dict(
                    control_rate_hz=rate,
                    sampler=sampler,
                    inference_steps=steps,
                    continuous_replanning=True,
                    fresh_frame_lookahead_ms=lookahead,
                )
            )
            stats = OUT / f"node_{rate}_{sampler}_{lookahead}.json"
            node = node_process.start_node(
                ckpt, ROOT / "config/node/franka_fr3.yaml", "--run-for-s", 25, "--stats-json", stats, ros_args=params, rust_log="warn"
            )
            time.sleep(4)
            runner.robot.say("open the microwave")
            node.wait(timeout=60)
            s = json.loads(stats.read_text())
            s.update(sampler=f"{sampler.upper()} {steps}", lookahead=lookahead)
            rows.append(s)
    finally:
        runner.close()
    for rate in [100, 500]:
        p50, p99, mx, gaps = sleep_loop_reference(rate, 20)
        print(
            f"reference: plain Python sleep loop at {rate} Hz, idle machine, 20 s: interval p50 {p50:.3f} / p99 {p99:.3f} / max {mx:.2f} ms, {gaps} gaps > 2 periods"
        )
    print(
        "| rate | sampler | fresh-frame lookahead | chunks | inference ms (median) | obs-to-command ms (median) | interval p50 / p99 / max ms | gaps > 2 periods | CPU (cores) | peak RSS |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for s in rows:
        cores = s["cpu_seconds"] / max(s["streaming_seconds"], 1e-9)
        print(
            f"| {s['control_rate_hz']:.0f} Hz | {s['sampler']} | {s['lookahead']} ms | {s['chunks']} | {s['inference_ms_median']:.1f} | {s['obs_to_command_ms_median']:.1f} | "
            f"{s['interval_ms_p50']:.3f} / {s['interval_ms_p99']:.3f} / {s['interval_ms_max']:.2f} | {s['gaps_over_two_periods']} | {cores:.2f} | {s['peak_rss_mib']:.0f} MiB |"
        )


if __name__ == "__main__":
    main()
