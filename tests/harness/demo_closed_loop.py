"""The demo's main mode (launch_scripts/demo.sh): the bundled kitchen policy drives the Franka Kitchen
simulator in closed loop over ROS 2. The simulator (`python -m kitchen sim`, lockstep) is the robot;
the policy node (`launch_scripts/serve.sh`, config/node/kitchen_sim.yaml) serves the checkpoint; three
instructions the policy never saw in training are sent one after another, as `ros2 topic pub` would,
each until its task completes or its sim-time budget runs out. A live line every second shows what the
node is doing. Writes, under --out:

  rollout.gif                    the video camera (256 px, not the policy's camera), sim time and tasks done
  commanded_vs_measured.png      the node's command stream against the measured joint positions, per joint,
                                 with the instruction segments
  summary.json                   per instruction: task, completed or not, time; latency, command rate
  streams.npz                    the command stream and the measured joint positions, with their sim times,
                                 and the chunk arrivals (where the seams are)
  node.log, sim.log              the two processes' output

    python tests/harness/demo_closed_loop.py --checkpoint config/policies/kitchen.safetensors [--out runs/demo/closed_loop]
"""

import argparse
import json
import os
import pathlib
import subprocess
import sys
import threading
import time

import joint_figure
import node_process
import numpy as np
import rclpy
from node_topics import NodeTopics
from observer import Observer, stamp_s
from playfusion_msgs.msg import ActionChunk
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import JointState
from std_msgs.msg import String

ROOT = pathlib.Path(__file__).resolve().parents[2]
HARNESS = ROOT / "tests" / "harness"
# Held-out phrases (tests/harness/kitchen/language.py HELD_OUT): never in any training annotation.
DEFAULT_INSTRUCTIONS = [
    ("kettle", "nudge the kettle toward the back"),
    ("top burner", "fire up the top burner"),
    ("slide cabinet", "slide the cupboard door aside"),
]


class DemoObserver(Observer):
    """The observer plus what the sim reports: joint states (measured) and task completions."""

    def __init__(self):
        super().__init__("playfusion_demo", topics=NodeTopics(robot="panda"))
        self.measured, self.completions = [], []
        self.create_subscription(JointState, self.topics.joint_states, lambda m: self._record(self.measured, m), 100)
        self.create_subscription(String, "/kitchen/task_completed", lambda m: self._record(self.completions, m), 10)
        self.chunk_arrivals = []  # (sim time at arrival, observation stamp, frozen steps): where the seams are
        self.create_subscription(ActionChunk, self.topics.action_chunk, self._chunk_arrival, 10)

    def _chunk_arrival(self, m):
        with self.lock:
            self.chunk_arrivals.append((self.sim_s, m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.frozen_steps))


def live_line(obs, t0_sim, task, done):
    s = obs.last_status()
    if s is None or obs.sim_s is None:
        return "waiting for the node's status and the sim's clock"
    rate = sum(1 for t, _ in obs.snapshot(obs.commands) if t > time.monotonic() - 1.0)
    near = f'nearest known "{s.nearest_instruction}" ({s.instruction_similarity:.2f})' if s.nearest_instruction else ""
    return (
        f"[sim {obs.sim_s - t0_sim:5.1f} s] {s.state_name:<21} chunks {s.chunks_planned:3d}  inference {1e3 * stamp_s(s.last_inference_time):5.1f} ms  "
        f"commands {rate:3d}/s wall  task '{task}': {'DONE' if done else 'not yet'}  {near}"
    )


def plot(path, obs, segments, t0_sim, title):
    plt, fig, axes = joint_figure.joint_axes()
    cmds = [(s, m.data) for s, (_, m) in zip(obs.snapshot(obs.command_sim_s), obs.snapshot(obs.commands)) if s is not None]
    meas = [(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.position[:7]) for _, m in obs.snapshot(obs.measured)]
    colors = plt.cm.tab10.colors
    for j, ax in enumerate(axes.flat[:7]):
        if meas:
            ax.plot([t - t0_sim for t, _ in meas], [q[j] for _, q in meas], color="0.55", lw=1.0, label="measured joint position")
        if cmds:
            ax.plot([t - t0_sim for t, _ in cmds], [q[j] for _, q in cmds], color="tab:blue", lw=1.1, label="node command stream")
        for k, seg in enumerate(segments):
            ax.axvspan(seg["start_s"], seg["end_s"], color=colors[k % 10], alpha=0.1)
        ax.set_ylabel(f"joint {j + 1} (rad)")
    lines = [
        f"{s['start_s']:5.1f}-{s['end_s']:5.1f} s  {'done' if s['completed'] else 'NOT done'}  {s['instruction'][:48]}" for s in segments
    ]
    joint_figure.finish(plt, fig, axes, lines, "sim time (s)", title, path, text_y=0.6)


def save_streams(path, obs):
    """The command stream (sim time at arrival) and the measured joint states (stamps), as arrays."""
    cmds = [(s, m.data) for s, (_, m) in zip(obs.snapshot(obs.command_sim_s), obs.snapshot(obs.commands)) if s is not None]
    meas = [(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, m.position[:7]) for _, m in obs.snapshot(obs.measured)]
    seams = [c for c in obs.snapshot(obs.chunk_arrivals) if c[0] is not None]
    np.savez(
        path,
        command_t=np.array([t for t, _ in cmds]),
        command_q=np.array([q for _, q in cmds]),
        measured_t=np.array([t for t, _ in meas]),
        measured_q=np.array([q for _, q in meas]),
        chunk_arrival_t=np.array([c[0] for c in seams]),
        chunk_t_obs=np.array([c[1] for c in seams]),
        chunk_frozen_steps=np.array([c[2] for c in seams]),
    )


def start(args, out, env):
    sim = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "kitchen",
            "sim",
            "--lockstep",
            "--real-time-factor",
            str(args.real_time_factor),
            "--seed",
            str(args.seed),
            "--image-size",
            str(args.image_size),
            "--video",
            str(out / "rollout.gif"),
            "--video-size",
            str(args.video_size),
            "--status-json",
            str(out / "sim.json"),
        ],
        cwd=HARNESS,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=open(out / "sim.log", "w"),
    )
    node = node_process.start_node(args.checkpoint, args.node_config, log=open(out / "node.log", "w"))
    return sim, node


def stop(proc, timeout=60):
    return node_process.stop_node(proc, timeout=timeout)[0]


def run_instructions(obs, instructions, timeout_s):
    """Sends each instruction once and follows it until its task completes or the budget runs out."""
    segments = []
    t0_sim = obs.sim_s
    for task, text in instructions:
        print(
            f"  -> instruction (as `ros2 topic pub --once /playfusion/instruction std_msgs/msg/String \"{{data: '{text}'}}\"`), asked task: {task}",
            flush=True,
        )
        n_done = len(obs.snapshot(obs.completions))
        obs.say(text)
        start = obs.sim_s
        done, last_print = False, 0.0
        while obs.sim_s - start < timeout_s and not done:
            time.sleep(0.1)
            done = any(m.data == task for _, m in obs.snapshot(obs.completions)[n_done:])
            if time.monotonic() - last_print >= 1.0:
                print(live_line(obs, t0_sim, task, done), flush=True)
                last_print = time.monotonic()
        others = [m.data for _, m in obs.snapshot(obs.completions)[n_done:] if m.data != task]
        verdict = f"COMPLETED in {obs.sim_s - start:.1f} s of sim time" if done else f"not completed within {timeout_s:.0f} s"
        print(f"  <- '{task}' {verdict}" + (f"; also completed {others}" if others else ""), flush=True)
        s = obs.last_status()
        segments.append(
            {
                "instruction": text,
                "task": task,
                "completed": done,
                "time_s": round(obs.sim_s - start, 2) if done else None,
                "other_tasks": others,
                "start_s": round(start - t0_sim, 2),
                "end_s": round(obs.sim_s - t0_sim, 2),
                "nearest_training_instruction": s.nearest_instruction if s else None,
                "similarity": round(s.instruction_similarity, 3) if s else None,
            }
        )
    return segments, t0_sim


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--node-config", default=str(ROOT / "config" / "node" / "kitchen_sim.yaml"))
    ap.add_argument("--out", default=str(ROOT / "runs" / "demo" / "closed_loop"))
    ap.add_argument("--seed", type=int, default=1003, help="the sim's randomised reset")
    ap.add_argument("--timeout-s", type=float, default=30.0, help="sim-time budget per instruction")
    ap.add_argument("--real-time-factor", type=float, default=2.0, help="cap on sim seconds per wall second")
    ap.add_argument("--image-size", type=int, default=32, help="the policy camera's size (the checkpoint's)")
    ap.add_argument("--video-size", type=int, default=256)
    ap.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "43")))
    ap.add_argument("--instruction", action="append", nargs=2, metavar=("TASK", "TEXT"), help="replaces the default three (repeatable)")
    args = ap.parse_args()
    args.checkpoint = pathlib.Path(args.checkpoint).resolve()  # the node runs from the repository root
    out = pathlib.Path(args.out).resolve()  # the sim runs in tests/harness: give it absolute paths
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, ROS_DOMAIN_ID=str(args.domain))
    os.environ["ROS_DOMAIN_ID"] = str(args.domain)
    instructions = [tuple(x) for x in args.instruction] if args.instruction else DEFAULT_INSTRUCTIONS
    rclpy.init()
    obs = DemoObserver()
    executor = SingleThreadedExecutor()
    executor.add_node(obs)
    spin = threading.Thread(target=executor.spin, daemon=True)
    spin.start()
    print(f"demo: the kitchen simulator is the robot; serving {args.checkpoint} on ROS domain {args.domain}; logs in {out}", flush=True)
    sim, node = start(args, out, env)
    wall0 = time.monotonic()
    try:
        deadline = time.monotonic() + 90
        # The node ready, and the sim's /clock seen here too (the instruction budgets count sim time).
        while not (obs.last_status() and obs.last_status().state_name == "WAITING_FOR_INSTRUCTION" and obs.sim_s is not None):
            if node.poll() is not None or sim.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"demo: the node or the sim did not come up (logs: {out / 'node.log'}, {out / 'sim.log'})")
            time.sleep(0.1)
        print("demo: node up, fresh observations, waiting for an instruction", flush=True)
        segments, t0_sim = run_instructions(obs, instructions, args.timeout_s)
        obs.say("stop")
        time.sleep(0.5)
        node_code = stop(node)
        sim_code = stop(sim)
        wall = time.monotonic() - wall0
        sim_status = json.loads((out / "sim.json").read_text())
        chunks = [c for _, c in obs.snapshot(obs.chunks)]
        inference = [1e3 * stamp_s(c.inference_time) for c in chunks]
        summary = {
            "checkpoint": str(args.checkpoint),
            "seed": args.seed,
            "instructions": segments,
            "completed": sum(s["completed"] for s in segments),
            "asked": len(segments),
            "chunks": len(chunks),
            "inference_ms_median": float(np.median(inference)) if inference else None,
            "sim_real_time_factor": sim_status.get("real_time_factor"),
            "command_mean_abs_jerk": sim_status.get("command_mean_abs_jerk"),
            "sim_counts": sim_status.get("counts"),
            "node_exit_code": node_code,
            "sim_exit_code": sim_code,
            "wall_s": round(wall, 1),
        }
        title = (
            f"kitchen closed loop ({pathlib.Path(args.checkpoint).name}): {summary['completed']}/{summary['asked']} instructions completed, "
            f"{len(chunks)} chunks, inference median {summary['inference_ms_median'] or 0:.0f} ms"
        )
        plot(out / "commanded_vs_measured.png", obs, segments, t0_sim, title)
        save_streams(out / "streams.npz", obs)
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
        print(json.dumps({k: v for k, v in summary.items() if k != "instructions"}, indent=1))
        print(
            f"demo: {summary['completed']}/{summary['asked']} unseen instructions completed; wrote {out / 'rollout.gif'}, "
            f"{out / 'commanded_vs_measured.png'}, {out / 'summary.json'}"
        )
        if node_code != 0 or not chunks:
            raise SystemExit("demo: the node did not plan or did not exit cleanly (see node.log)")
    finally:
        for p in (node, sim):
            if p.poll() is None:
                p.kill()
        executor.shutdown()
        spin.join(timeout=5)
        obs.destroy_node()
        rclpy.shutdown()


if __name__ == "__main__":
    main()
