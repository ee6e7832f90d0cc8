"""Closed-loop evaluation in Franka Kitchen through ROS 2, as a robot would run the policy: for each
episode the simulator (`python -m kitchen sim`) and the policy node (`launch_scripts/serve.sh` with
config/node/kitchen_sim.yaml) start as their own processes, the instruction is published the way
`ros2 topic pub` does, and the episode runs until the asked task(s) complete or the sim-time budget
runs out. Kitchen-A-like (`single`: one task from an unseen instruction) and Kitchen-B-like
(`sequence`: two tasks in order from one unseen instruction) modes. With `--policy expert` the
scripted experts answer through the same sim path instead of the node. Writes results.json and
results.md: success rate per task with a 95 % Wilson interval, how often another task was done, and
the mean time to success."""
import json
import math
import os
import pathlib
import signal
import subprocess
import sys
import time

import rclpy
import yaml
from std_msgs.msg import String

ROOT = pathlib.Path(__file__).resolve().parents[3]


def wilson(k, n, z=1.96):
    if n == 0:
        return (0.0, 0.0)
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def episodes_from(path, mode, n):
    items = yaml.safe_load(pathlib.Path(path).read_text())[mode]
    # Round robin over tasks (the file lists each task's phrases together), so a short run covers them all.
    key = (lambda it: it["task"]) if mode == "single" else (lambda it: it["tasks"][0])
    seen = {}
    items = sorted(items, key=lambda it: (seen.setdefault(key(it), []).append(0) or len(seen[key(it)]), list(seen).index(key(it))))
    out = []
    for i in range(n):
        it = items[i % len(items)]
        out.append({"tasks": [it["task"]] if mode == "single" else list(it["tasks"]), "instruction": it["instruction"]})
    return out


class Listener:
    def __init__(self):
        self.node = rclpy.create_node("kitchen_eval")
        self.completed = []
        self.sim_time_s = 0.0
        from rosgraph_msgs.msg import Clock
        self.node.create_subscription(Clock, "/clock", self._clock, 10)
        self.node.create_subscription(String, "/kitchen/task_completed", lambda m: self.completed.append((self.sim_time_s, m.data)), 10)
        from sensor_msgs.msg import JointState
        self.joint_states = 0
        self.node.create_subscription(JointState, "/joint_states", self._js, 10)
        self.pub = self.node.create_publisher(String, "/playfusion/instruction", 10)

    def _clock(self, m):
        self.sim_time_s = m.clock.sec + m.clock.nanosec * 1e-9

    def _js(self, _):
        self.joint_states += 1

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.05)

    def say(self, text, subscribers=1, timeout_s=20):
        """Like `ros2 topic pub --once`: waits for the subscriptions, publishes once."""
        end = time.monotonic() + timeout_s
        while self.pub.get_subscription_count() < subscribers and time.monotonic() < end:
            self.spin(0.05)
        self.pub.publish(String(data=text))


def _stop(proc):
    if proc and proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def run_episode(ep, index, args, listener, out):
    env = dict(os.environ)
    sim_cmd = [sys.executable, "-m", "kitchen", "sim", "--seed", str(args.seed + index), "--real-time-factor", str(args.real_time_factor),
               "--clock-start-s", str(1000.0 * (index + 1)), "--image-size", str(args.image_size), "--status-json", str(out / f"sim_{index:03d}.json")]
    if args.policy == "expert":
        sim_cmd.append("--drive-expert")
    sim = subprocess.Popen(sim_cmd, cwd=pathlib.Path(__file__).resolve().parents[1], env=env, stdout=subprocess.DEVNULL, stderr=open(out / f"sim_{index:03d}.log", "w"))
    node = None
    try:
        if args.policy == "node":
            node_env = dict(env, RUST_LOG="info,rustdds=warn,ros2_client=warn")
            node_env.pop("LD_LIBRARY_PATH", None)
            node = subprocess.Popen(["bash", str(ROOT / "launch_scripts" / "serve.sh"), str(args.checkpoint), str(args.node_config)], cwd=ROOT, env=node_env,
                                    stdout=subprocess.DEVNULL, stderr=open(out / f"node_{index:03d}.log", "w"))
        start = listener.joint_states
        deadline = time.monotonic() + 60
        while listener.joint_states < start + 25 and time.monotonic() < deadline:
            listener.spin(0.1)
        listener.spin(1.0 if args.policy == "expert" else 3.0)
        listener.completed.clear()
        t0 = time.monotonic()
        listener.say(ep["instruction"])
        sim_t0 = listener.sim_time_s
        wall_budget = 3 * args.timeout_s / args.real_time_factor  # a slow machine runs the sim slower than asked
        while time.monotonic() - t0 < wall_budget and listener.sim_time_s - sim_t0 < args.timeout_s:
            listener.spin(0.1)
            done = [t for _, t in listener.completed]
            if all(t in done for t in ep["tasks"]):
                break
        listener.say("stop", subscribers=0, timeout_s=0)
    finally:
        _stop(node)
        _stop(sim)
    done = [(ts, t) for ts, t in listener.completed]
    names = [t for _, t in done]
    in_order = [t for t in names if t in ep["tasks"]]
    success = in_order[: len(ep["tasks"])] == ep["tasks"]
    t_success = round(done[names.index(ep["tasks"][-1])][0] - sim_t0, 3) if success else None
    return {"index": index, "instruction": ep["instruction"], "tasks": ep["tasks"], "completed": names, "success": success,
            "other_tasks": [t for t in names if t not in ep["tasks"]], "time_to_success_s": t_success}


def summarise(results, mode):
    rows = {}
    for r in results:
        key = " -> ".join(r["tasks"])
        rows.setdefault(key, []).append(r)
    table = []
    for key, rs in sorted(rows.items()):
        k, n = sum(r["success"] for r in rs), len(rs)
        times = [r["time_to_success_s"] for r in rs if r["success"]]
        table.append({"task": key, "episodes": n, "successes": k, "rate": k / n, "ci95": wilson(k, n),
                      "other_task_rate": sum(bool(r["other_tasks"]) for r in rs) / n, "mean_time_to_success_s": sum(times) / len(times) if times else None})
    k, n = sum(r["success"] for r in results), len(results)
    return {"mode": mode, "episodes": n, "successes": k, "rate": k / n if n else 0.0, "ci95": wilson(k, n), "per_task": table}


def markdown(summary, label):
    lines = [f"Kitchen eval ({summary['mode']}, {label}): {summary['successes']}/{summary['episodes']} = {100 * summary['rate']:.0f} % "
             f"(95 % CI {100 * summary['ci95'][0]:.0f}-{100 * summary['ci95'][1]:.0f} %)", "",
             "| task | episodes | success | 95 % CI | other task done | mean time to success |", "|---|---|---|---|---|---|"]
    for r in summary["per_task"]:
        t = f"{r['mean_time_to_success_s']:.1f} s" if r["mean_time_to_success_s"] is not None else "-"
        lines.append(f"| {r['task']} | {r['episodes']} | {100 * r['rate']:.0f} % | {100 * r['ci95'][0]:.0f}-{100 * r['ci95'][1]:.0f} % | {100 * r['other_task_rate']:.0f} % | {t} |")
    return "\n".join(lines) + "\n"


def run(args):
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.policy == "node" and not args.checkpoint:
        sys.exit("kitchen eval: --checkpoint is required with --policy node (or use --policy expert)")
    episodes = episodes_from(args.instructions, args.mode, args.episodes)
    rclpy.init()
    listener = Listener()
    results = []
    try:
        for i, ep in enumerate(episodes):
            r = run_episode(ep, i, args, listener, out)
            results.append(r)
            print(f"episode {i + 1}/{len(episodes)}: {ep['instruction']!r} -> completed {r['completed']} {'SUCCESS' if r['success'] else 'failure'}", file=sys.stderr)
    finally:
        listener.node.destroy_node()
        rclpy.shutdown()
    summary = summarise(results, args.mode)
    label = "scripted experts" if args.policy == "expert" else str(args.checkpoint)
    (out / "results.json").write_text(json.dumps({"summary": summary, "episodes": results, "policy": label}, indent=1))
    (out / "results.md").write_text(markdown(summary, label))
    print(markdown(summary, label))
    return summary
