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
import subprocess
import sys
import time

import node_process
import rclpy
import yaml
from node_params import ros_params
from node_topics import NodeTopics
from observer import stamp_s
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


# The node at its default name and namespace, driving the sim's Panda.
TOPICS = NodeTopics(robot="panda")


def episodes_from(path, mode, n, tasks=None):
    items = yaml.safe_load(pathlib.Path(path).read_text())[mode]
    if tasks:  # only instructions whose (first) task is one of these
        items = [it for it in items if (it["task"] if mode in ("single", "refuse") else it["tasks"][0]) in tasks]
        if not items:
            sys.exit(f"kitchen eval: no {mode} instructions in {path} for tasks {tasks}")
    # Round robin over tasks (the file lists each task's phrases together), so a short run covers them all.
    key = (lambda it: it["task"]) if mode in ("single", "refuse") else (lambda it: it["tasks"][0])
    seen = {}
    items = sorted(items, key=lambda it: (seen.setdefault(key(it), []).append(0) or len(seen[key(it)]), list(seen).index(key(it))))
    out = []
    for i in range(n):
        it = items[i % len(items)]
        tasks = [it["task"]] if mode == "single" else [] if mode == "refuse" else list(it["tasks"])
        out.append({"tasks": tasks, "instruction": it["instruction"]})
    return out


class Listener:
    """The evaluation's view of the ROS graph: sim time, completions, the node's status and chunks."""

    def __init__(self):
        from playfusion_msgs.msg import ActionChunk, PolicyStatus
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState

        self.node = rclpy.create_node("kitchen_eval")
        self.completed, self.chunks = [], []
        self.sim_time_s, self.joint_states, self.node_state, self.node_instruction = 0.0, 0, None, None
        self.refusal, self.node_unasked = None, {}
        self.states_seen, self.workspace_error = set(), None
        self.node.create_subscription(Clock, TOPICS.clock, self._clock, 10)
        self.node.create_subscription(String, "/kitchen/task_completed", lambda m: self.completed.append((self.sim_time_s, m.data)), 10)
        self.node.create_subscription(JointState, TOPICS.joint_states, self._js, 10)
        self.node.create_subscription(PolicyStatus, TOPICS.status, self._status, 10)
        self.node.create_subscription(ActionChunk, TOPICS.action_chunk, self._chunk, 10)
        self.pub = self.node.create_publisher(String, TOPICS.instruction, 10)

    def _clock(self, m):
        self.sim_time_s = m.clock.sec + m.clock.nanosec * 1e-9

    def _js(self, _):
        self.joint_states += 1

    def _status(self, m):
        self.node_state, self.node_instruction = m.state_name, m.instruction
        if m.instruction:
            # The tasks the node's detector saw completed that no step asked for (PolicyStatus).
            self.node_unasked[m.instruction] = list(m.unasked_tasks)
        self.states_seen.add(m.state_name)
        if m.state_name == "WORKSPACE_LIMIT":
            self.workspace_error = m.last_error
        if m.state_name == "REFUSED_INSTRUCTION" and self.refusal is None:
            self.refusal = m.last_error

    def _chunk(self, m):
        # Latency in sim time: from the observation the chunk was planned on to its arrival here.
        stamp = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
        self.chunks.append(
            {
                "latency_sim_ms": 1e3 * (self.sim_time_s - stamp),
                "inference_ms": 1e3 * stamp_s(m.inference_time),
                "language_code": m.language_code,
                "frozen_steps": m.frozen_steps,
                "seam_rad": m.seam_discontinuity_rad,
                "within_rad": m.within_chunk_step_rad,
                "t_obs_s": stamp,
                "step": m.step,
                "steps": m.steps,
                "done_probability": m.done_probability,
                "instruction": m.instruction,
            }
        )

    def reset(self):
        self.completed.clear()
        self.chunks.clear()
        self.node_state = self.node_instruction = self.refusal = None
        self.node_unasked = {}

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.05)

    def spin_until(self, pred, timeout_s):
        end = time.monotonic() + timeout_s
        while not pred() and time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.05)
        return pred()

    def say(self, text, subscribers=1, timeout_s=20):
        """Like `ros2 topic pub --once`: waits for the subscriptions, publishes once."""
        self.spin_until(lambda: self.pub.get_subscription_count() >= subscribers, timeout_s)
        self.pub.publish(String(data=text))

    def say_to_node(self, text, timeout_s=20):
        """say(), then wait until the node's status names the instruction; returns the wait in ms.
        A reliable sample sent before the node's reader has matched this writer (discovery is not
        symmetric) reaches it only on the writer's next heartbeat, seconds later; the episode starts
        when the node has it, not when it was sent."""
        t0 = time.monotonic()
        self.say(text)
        if not self.spin_until(lambda: self.node_instruction == text, timeout_s):
            raise RuntimeError(
                f"the node did not report the instruction {text!r} within {timeout_s} s (its status says {self.node_instruction!r})"
            )
        return 1e3 * (time.monotonic() - t0)


def _stop(proc):
    if proc:
        node_process.stop_node(proc)


def _median(xs):
    xs = sorted(xs)
    return xs[len(xs) // 2] if xs else None


def start_processes(index, args, out):
    """The simulator (lockstep, at most --real-time-factor) and, for `--policy node`, the policy node."""
    env = dict(os.environ)
    sim_cmd = [
        sys.executable,
        "-m",
        "kitchen",
        "sim",
        "--seed",
        str(args.seed + index),
        "--real-time-factor",
        str(args.real_time_factor),
        "--clock-start-s",
        str(1000.0 * (index + 1)),
        "--image-size",
        str(args.image_size),
        "--msaa",
        str(args.msaa),
        "--status-json",
        str(out / f"sim_{index:03d}.json"),
    ]
    sim_cmd += ["--lockstep"] if args.lockstep else []
    sim_cmd += ["--drive-expert"] if args.policy == "expert" else []
    sim = subprocess.Popen(
        sim_cmd,
        cwd=pathlib.Path(__file__).resolve().parents[1],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=open(out / f"sim_{index:03d}.log", "w"),
    )
    node = None
    if args.policy == "node":
        serve = ["--completion-detector", args.completion_detector] if args.completion_detector else []
        node = node_process.start_node(
            args.checkpoint,
            args.node_config,
            *serve,
            ros_args=ros_params(node_overrides(args)),
            log=open(out / f"node_{index:03d}.log", "w"),
        )
    return sim, node


def run_episode(ep, index, args, listener, out):
    t_start = time.monotonic()
    listener.reset()
    sim, node = start_processes(index, args, out)
    try:
        start = listener.joint_states
        listener.spin_until(lambda: listener.joint_states >= start + 25, 60)
        if args.policy == "node":  # the node has fresh observations and waits for an instruction
            if (
                not listener.spin_until(lambda: listener.node_state == "WAITING_FOR_INSTRUCTION" or node.poll() is not None, 60)
                or node.poll() is not None
            ):
                raise RuntimeError(
                    f"episode {index}: the node never reported WAITING_FOR_INSTRUCTION (log: {out / f'node_{index:03d}.log'})"
                )
        else:
            listener.spin(1.0)
        listener.reset()
        delivery_ms = listener.say_to_node(ep["instruction"]) if args.policy == "node" else listener.say(ep["instruction"])
        t0 = time.monotonic()
        sim_t0 = listener.sim_time_s
        wall_budget = 4 * args.timeout_s  # lockstep runs slower than real time only on an overloaded machine
        while time.monotonic() - t0 < wall_budget and listener.sim_time_s - sim_t0 < args.timeout_s:
            listener.spin(0.05)
            done = [t for _, t in listener.completed]
            if ep["tasks"] and all(t in done for t in ep["tasks"]):
                break
            if listener.refusal is not None and listener.sim_time_s - sim_t0 > (5.0 if ep["tasks"] else 0.5 * args.timeout_s):
                break  # refused: the arm holds (an instruction to refuse is watched a while longer for motion)
        listener.say("stop", subscribers=0, timeout_s=0)
        wall_s, sim_s = time.monotonic() - t0, listener.sim_time_s - sim_t0
    finally:
        _stop(node)
        _stop(sim)
    done = [(ts, t) for ts, t in listener.completed]
    names = [t for _, t in done]
    in_order = [t for t in names if t in ep["tasks"]]
    refused = listener.refusal is not None
    # An instruction to refuse succeeds when the node refused it and the arm did no task.
    success = in_order[: len(ep["tasks"])] == ep["tasks"] if ep["tasks"] else refused and not names
    outcome = sequence_outcome(ep["tasks"], names)
    t_success = round(done[names.index(ep["tasks"][-1])][0] - sim_t0, 3) if success and ep["tasks"] else None
    sim_status = json.loads((out / f"sim_{index:03d}.json").read_text()) if (out / f"sim_{index:03d}.json").exists() else {}
    chunks = listener.chunks
    codes = [c["language_code"] for c in chunks]
    later = chunks[1:]  # the first chunk of an episode meets a hold, not another chunk
    # With a completion detector: when the node moved to each later step (the first chunk planned for it).
    switches = [
        {"step": c["step"], "t_obs_s": round(c["t_obs_s"] - sim_t0, 3)} for a, c in zip(chunks, chunks[1:]) if c["step"] != a["step"]
    ]
    # With ready_pose.retry_after_s: when the node gave a step up and sent the arm back to the ready pose
    # (a chunk toward it, language code -1, that follows a policy chunk of the same step).
    retries = [
        {"step": c["step"], "t_obs_s": round(c["t_obs_s"] - sim_t0, 3)}
        for a, c in zip(chunks, chunks[1:])
        if c["step"] == a["step"] and c["language_code"] < 0 <= a["language_code"]
    ]
    return {
        "index": index,
        "instruction": ep["instruction"],
        "tasks": ep["tasks"],
        "completed": names,
        "success": success,
        "other_tasks": [t for t in names if t not in ep["tasks"]],
        **outcome,
        "refused": refused,
        "refusal": listener.refusal,
        "time_to_success_s": t_success,
        "instruction_delivery_ms": round(delivery_ms, 1) if delivery_ms is not None else None,
        "episode_sim_s": round(sim_s, 3),
        "episode_wall_s": round(wall_s, 3),
        "total_wall_s": round(time.monotonic() - t_start, 3),
        "real_time_factor": round(sim_s / wall_s, 3) if wall_s > 0 else None,
        "latency_sim_ms_median": _median([c["latency_sim_ms"] for c in chunks]),
        "inference_ms_median": _median([c["inference_ms"] for c in chunks]),
        "chunks": len(chunks),
        "language_code": max(set(codes), key=codes.count) if codes else None,
        "seam_rad_max": max((c["seam_rad"] for c in later), default=None),
        "seam_rad_median": _median([c["seam_rad"] for c in later]),
        "within_chunk_step_rad_max": max((c["within_rad"] for c in later), default=None),
        "frozen_steps_median": _median([c["frozen_steps"] for c in later]),
        "command_mean_abs_jerk": sim_status.get("command_mean_abs_jerk"),
        "sim_counts": sim_status.get("counts"),
        "lowest_link_z_m": sim_status.get("lowest_link_z_m"),
        "node_states": sorted(listener.states_seen),
        "workspace_error": listener.workspace_error,
        "instruction_sim_time_s": round(sim_t0, 3),  # sim time of the instruction, which the *_s times count from
        "completions_s": [[round(ts - sim_t0, 3), t] for ts, t in done],
        "step_switches": switches,
        "step_retries": retries,
        "node_unasked_tasks": listener.node_unasked.get(ep["instruction"], []),
        # The detector's p(done) for the step each chunk was planned for: [sim s after the instruction, step, p].
        "done_probability_trace": [
            [round(c["t_obs_s"] - sim_t0, 2), c["step"], round(c["done_probability"], 3)]
            for c in chunks
            if c["steps"] and math.isfinite(c["done_probability"])
        ],
        "steps": max((c["steps"] for c in chunks), default=None),
    }


def confusion(results):
    """Asked task(s) -> what was completed first ("none" when nothing was), episode counts."""
    table = {}
    for r in results:
        row = table.setdefault(" -> ".join(r["tasks"]) or "(to refuse)", {})
        first = r["completed"][0] if r["completed"] else "none"
        row[first] = row.get(first, 0) + 1
    return table


def code_purity(results):
    """Per asked task: the share of its episodes whose language code is mostly used by that task's
    episodes (1.0: the task owns its codes; lower: its instructions share codes with other tasks)."""
    by_code = {}  # codes < 0: no language VQ (GCBC, the ablation), no purity to report
    for r in results:
        if r["tasks"] and r["language_code"] is not None and r["language_code"] >= 0:
            by_code.setdefault(r["language_code"], []).append(r["tasks"][0])
    # A code's owner is the task with the most of its episodes; on a tie it has none (impure for all).
    owner = {}
    for c, ts in by_code.items():
        counts = sorted(((ts.count(t), t) for t in set(ts)), reverse=True)
        if len(counts) == 1 or counts[0][0] > counts[1][0]:
            owner[c] = counts[0][1]
    purity = {}
    for r in results:
        if r["tasks"] and r["language_code"] is not None and r["language_code"] >= 0:
            purity.setdefault(r["tasks"][0], []).append(owner.get(r["language_code"]) == r["tasks"][0])
    return {t: sum(v) / len(v) for t, v in purity.items()}


def sequence_outcome(asked, completed):
    """How an episode went against the asked tasks, from the tasks completed in order of completion:
    - strict_success: the asked tasks completed in order with no other task completed before the last;
    - unasked_tasks: tasks completed that no step asked for (before the last asked one, or after);
    - steps_in_a_row: asked tasks completed in order from the first, as CALVIN counts a chain (a task
      done out of order ends the count)."""
    row = 0
    for t in completed:
        if row < len(asked) and t == asked[row]:
            row += 1
        elif t in asked[row:]:
            break
    until_last = completed[: completed.index(asked[-1]) + 1] if asked and asked[-1] in completed else completed
    strict = until_last == list(asked) and bool(asked)
    return {"strict_success": strict, "unasked_tasks": [t for t in completed if t not in asked], "steps_in_a_row": row}


def summarise(results, mode):
    rows = {}
    for r in results:
        key = " -> ".join(r["tasks"]) or "(to refuse)"
        rows.setdefault(key, []).append(r)
    table = []
    for key, rs in sorted(rows.items()):
        k, n = sum(r["success"] for r in rs), len(rs)
        times = [r["time_to_success_s"] for r in rs if r["success"] and r["time_to_success_s"] is not None]
        table.append(
            {
                "task": key,
                "episodes": n,
                "successes": k,
                "rate": k / n,
                "ci95": wilson(k, n),
                "other_task_rate": sum(bool(r["other_tasks"]) for r in rs) / n,
                "mean_time_to_success_s": sum(times) / len(times) if times else None,
            }
        )
    k, n = sum(r["success"] for r in results), len(results)
    strict = sum(r.get("strict_success", r["success"] and not r["other_tasks"]) for r in results)
    unasked = sum(bool(r["other_tasks"]) for r in results)
    refused = sum(bool(r.get("refused")) for r in results)
    wrong = sum(bool(r["other_tasks"]) and not r["success"] for r in results)
    pick = lambda key: [r[key] for r in results if r.get(key) is not None]
    return {
        "mode": mode,
        "episodes": n,
        "successes": k,
        "rate": k / n if n else 0.0,
        "ci95": wilson(k, n),
        "refusals": refused,
        "refusal_rate": refused / n if n else 0.0,
        "refusal_ci95": wilson(refused, n),
        "strict_successes": strict,
        "strict_rate": strict / n if n else 0.0,
        "strict_ci95": wilson(strict, n),
        "unasked_task_episodes": unasked,
        "unasked_task_rate": unasked / n if n else 0.0,
        "unasked_task_ci95": wilson(unasked, n),
        "mean_steps_in_a_row": sum(r.get("steps_in_a_row", 0) for r in results) / n if n else 0.0,
        "step_retries": sum(len(r.get("step_retries", [])) for r in results),
        "episodes_with_step_retries": sum(bool(r.get("step_retries")) for r in results),
        # What the node itself reported (PolicyStatus.unasked_tasks, with a completion detector) against the sim.
        "node_unasked_task_episodes": sum(bool(r.get("node_unasked_tasks")) for r in results),
        "node_unasked_agreement": sum(bool(r.get("node_unasked_tasks")) == bool(r["other_tasks"]) for r in results) / n if n else 0.0,
        "per_task": table,
        "wrong_task_rate": wrong / n if n else 0.0,
        "confusion": confusion(results),
        "language_code_purity": code_purity(results),
        "real_time_factor_median": _median(pick("real_time_factor")),
        "latency_sim_ms_median": _median(pick("latency_sim_ms_median")),
        "inference_ms_median": _median(pick("inference_ms_median")),
        "command_mean_abs_jerk_median": _median(pick("command_mean_abs_jerk")),
        "seam_rad_max": max(pick("seam_rad_max"), default=None),
        "seam_rad_median": _median(pick("seam_rad_median")),
        "within_chunk_step_rad_max": max(pick("within_chunk_step_rad_max"), default=None),
        "frozen_steps_median": _median(pick("frozen_steps_median")),
        "wall_s": sum(pick("total_wall_s")),
    }


def markdown(summary, label):
    lines = [
        f"Kitchen eval ({summary['mode']}, {label}): {summary['successes']}/{summary['episodes']} = {100 * summary['rate']:.0f} % "
        f"(95 % CI {100 * summary['ci95'][0]:.0f}-{100 * summary['ci95'][1]:.0f} %)",
        "",
        f"Strict (the asked tasks in order, nothing else before the last): {summary['strict_successes']}/{summary['episodes']} "
        f"(95 % CI {100 * summary['strict_ci95'][0]:.0f}-{100 * summary['strict_ci95'][1]:.0f} %); "
        f"episodes with an unasked task completed: {summary['unasked_task_episodes']}/{summary['episodes']} "
        f"(95 % CI {100 * summary['unasked_task_ci95'][0]:.0f}-{100 * summary['unasked_task_ci95'][1]:.0f} %); "
        f"asked steps completed in a row: {summary['mean_steps_in_a_row']:.2f} on average; "
        f"steps tried again from the ready pose: {summary.get('step_retries', 0)} in {summary.get('episodes_with_step_retries', 0)} episodes; "
        f"refused by the node: {summary['refusals']}/{summary['episodes']} "
        f"(95 % CI {100 * summary['refusal_ci95'][0]:.0f}-{100 * summary['refusal_ci95'][1]:.0f} %); "
        f"the node itself reported an unasked task in {summary.get('node_unasked_task_episodes', 0)}/{summary['episodes']} "
        f"(agreeing with the sim on {100 * summary.get('node_unasked_agreement', 0):.0f} % of episodes; with a completion detector only).",
        "",
        "| task | episodes | success | 95 % CI | other task done | mean time to success |",
        "|---|---|---|---|---|---|",
    ]
    for r in summary["per_task"]:
        t = f"{r['mean_time_to_success_s']:.1f} s" if r["mean_time_to_success_s"] is not None else "-"
        lines.append(
            f"| {r['task']} | {r['episodes']} | {100 * r['rate']:.0f} % | {100 * r['ci95'][0]:.0f}-{100 * r['ci95'][1]:.0f} % | {100 * r['other_task_rate']:.0f} % | {t} |"
        )
    fmt = lambda v, spec: "-" if v is None else format(v, spec)
    lines += [
        "",
        f"Wrong task (another task done, the asked one not): {100 * summary['wrong_task_rate']:.0f} %. "
        f"Real-time factor (median): {fmt(summary['real_time_factor_median'], '.2f')}x; observation-to-chunk latency in sim time "
        f"{fmt(summary['latency_sim_ms_median'], '.0f')} ms (inference {fmt(summary['inference_ms_median'], '.1f')} ms wall); "
        f"mean |jerk| of the commands {fmt(summary['command_mean_abs_jerk_median'], '.1f')} rad/s^3; wall time {summary['wall_s']:.0f} s.",
        "",
        f"Seams (chunk switches after the first): discontinuity median {fmt(summary.get('seam_rad_median'), '.4f')} rad, max "
        f"{fmt(summary.get('seam_rad_max'), '.4f')} rad; largest step within a chunk {fmt(summary.get('within_chunk_step_rad_max'), '.4f')} rad per tick; "
        f"frozen steps (median) {fmt(summary.get('frozen_steps_median'), '.0f')}.",
        "",
    ]
    done = sorted({c for row in summary["confusion"].values() for c in row} - {"none"}) + ["none"]
    lines += [
        "Confusion (rows: asked; columns: first task completed):",
        "",
        "| asked | " + " | ".join(done) + " |",
        "|---" * (len(done) + 1) + "|",
    ]
    lines += [f"| {asked} | " + " | ".join(str(row.get(c, 0)) for c in done) + " |" for asked, row in sorted(summary["confusion"].items())]
    if summary["language_code_purity"]:
        lines += [
            "",
            "Language-code purity per task: "
            + ", ".join(f"{t} {100 * v:.0f} %" for t, v in sorted(summary["language_code_purity"].items())),
        ]
    return "\n".join(lines) + "\n"


def merge(args):
    """`kitchen merge`: several eval folders of one policy and mode as one result (more episodes, tighter
    intervals); episodes are renumbered in order."""
    runs = [json.loads((pathlib.Path(d) / "results.json").read_text()) for d in args.inputs]
    modes, policies = {r["summary"]["mode"] for r in runs}, {r["policy"] for r in runs}
    if len(modes) != 1 or len(policies) != 1:
        sys.exit(f"kitchen merge: the folders mix modes {sorted(modes)} or policies {sorted(policies)}")
    results = [dict(e, index=i) for i, e in enumerate(e for r in runs for e in r["episodes"])]
    summary = summarise(results, modes.pop())
    label = policies.pop() + f" (merged: {', '.join(str(d) for d in args.inputs)})"
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps({"summary": summary, "episodes": results, "policy": label}, indent=1))
    (out / "results.md").write_text(markdown(summary, label))
    print(markdown(summary, label))


# Each blend mode's parameters when chosen with --blend (config/node/kitchen_sim.yaml documents them).
BLENDS = {
    "none": {"mode": "none"},
    "linear": {"mode": "linear", "window_s": 0.2},
    "ensemble": {"mode": "ensemble", "decay": 0.5},
    "inpaint": {"mode": "inpaint", "overlap_s": 0.4},
}


def node_overrides(args):
    """The node parameters that --blend, --inference-delay-ms and --instruction-grounding set (`-p` arguments)."""
    o = {}
    if args.blend is not None:
        o["scheduler"] = {"blend": BLENDS[args.blend]}
    if args.inference_delay_ms is not None:
        o["inference_delay_ms"] = args.inference_delay_ms
    if args.instruction_grounding is not None:
        o["instruction_grounding"] = args.instruction_grounding
    for item in args.node_param or []:
        name, _, value = item.partition("=")
        at = o
        *groups, last = name.split(".")
        for g in groups:
            at = at.setdefault(g, {})
        at[last] = yaml.safe_load(value)
    return o


def run(args):
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.policy == "node" and not args.checkpoint:
        sys.exit("kitchen eval: --checkpoint is required with --policy node (or use --policy expert)")
    if args.policy == "node":
        args.checkpoint = pathlib.Path(args.checkpoint).resolve()  # the node runs from the repository root
        if not args.checkpoint.is_file():
            sys.exit(f"kitchen eval: no checkpoint at {args.checkpoint}")
        if args.completion_detector:
            args.completion_detector = pathlib.Path(args.completion_detector).resolve()
            if not args.completion_detector.is_file():
                sys.exit(f"kitchen eval: no completion detector at {args.completion_detector}")
    episodes = episodes_from(args.instructions, args.mode, args.episodes, args.tasks)
    rclpy.init()
    listener = Listener()
    results = []
    try:
        for i, ep in enumerate(episodes):
            # Each finished episode is kept on disk: `--resume` picks an interrupted evaluation up there.
            done_file = out / f"episode_{i:03d}.json"
            if args.resume and done_file.exists() and json.loads(done_file.read_text())["instruction"] == ep["instruction"]:
                results.append(json.loads(done_file.read_text()))
                continue
            r = run_episode(ep, i, args, listener, out)
            done_file.write_text(json.dumps(r, indent=1))
            results.append(r)
            print(
                f"episode {i + 1}/{len(episodes)}: {ep['instruction']!r} -> completed {r['completed']} {'SUCCESS' if r['success'] else 'failure'}",
                file=sys.stderr,
            )
    finally:
        listener.node.destroy_node()
        rclpy.shutdown()
    summary = summarise(results, args.mode)
    label = "scripted experts" if args.policy == "expert" else str(args.checkpoint)
    if args.policy == "node" and args.completion_detector:
        label += f" + completion detector {args.completion_detector.name}"
    # What the node ran with: its config file and the parameters the flags set over it.
    node = {"node_config": str(args.node_config), "node_parameters": node_overrides(args)} if args.policy == "node" else {}
    if node.get("node_parameters"):
        label += f" (node parameters {json.dumps(node['node_parameters'])})"
    (out / "results.json").write_text(json.dumps({"summary": summary, "episodes": results, "policy": label, **node}, indent=1))
    (out / "results.md").write_text(markdown(summary, label))
    print(markdown(summary, label))
    return summary
