"""The demo's robot half (launch_scripts/demo.sh): the policy node serves a checkpoint, a held-out play
recording is replayed in place of the robot on its own clock with its annotated instructions (sent as
`ros2 topic pub` would), a live summary is printed every second, and at the end the node is told
"stop" and shut down with SIGINT. Writes, under --out:

  commanded_vs_recorded.png   the node's command stream against the recording, per joint, with the
                              instruction segments
  summary.json                chunks, inference latency, command rate, open-loop error, counters
  node.log, replay_1.log      the two processes' output

    python tests/harness/demo_replay.py --checkpoint runs/demo/checkpoints/last.safetensors [--out runs/demo/replay]
"""

import argparse
import json
import os
import pathlib
import signal
import time

import joint_figure
import numpy as np
from observer import stamp_s
from open_loop import chunk_errors, recorded
from replay_session import ROOT, ReplaySession

BUNDLE = ROOT / "tests" / "data" / "kitchen_play"


def live_line(obs, t_start, wall0):
    s = obs.last_status()
    if s is None:
        return "waiting for the node's status"
    cmds = obs.snapshot(obs.commands)
    rate = sum(1 for t, _ in cmds if t > time.monotonic() - 1.0)
    sim = f"{obs.sim_s - t_start:5.1f}" if obs.sim_s is not None else "  -  "
    return (
        f"[bag {sim} s | wall {time.monotonic() - wall0:5.1f} s] {s.state_name:<23} chunks {s.chunks_planned:3d}  inference {1e3 * stamp_s(s.last_inference_time):5.1f} ms  "
        f"commands {rate:3d}/s  rejected img/joint/instr {s.rejected_images}/{s.rejected_joint_states}/{s.rejected_instructions}  holds {s.watchdog_holds}  "
        f'"{s.instruction}"'
    )


def plot(path, obs, bag, t_rec, q_rec, segments, title):
    plt, fig, axes = joint_figure.joint_axes()
    t_start = t_rec[0]
    t_js, q_js = recorded(bag, "/joint_states")
    cmds = obs.snapshot(obs.commands)
    sim = obs.snapshot(obs.command_sim_s)
    pairs = [(s, m.data) for s, (_, m) in zip(sim, cmds) if s is not None]
    colors = plt.cm.tab10.colors
    for j, ax in enumerate(axes.flat[:7]):
        ax.plot(t_js - t_start, q_js[:, j], color="0.6", lw=1.0, label="recorded joint position")
        ax.plot(t_rec - t_start, q_rec[:, j], color="k", lw=1.2, label="recorded command")
        if pairs:
            ts = np.array([p[0] for p in pairs]) - t_start
            ax.plot(ts, np.array([p[1][j] for p in pairs]), color="tab:blue", lw=1.2, label="node command stream")
        for k, s in enumerate(segments):
            ax.axvspan(s["start"], s["end"], color=colors[k % 10], alpha=0.08)
        ax.set_ylabel(f"joint {j + 1} (rad)")
    lines = [f"{s['start']:5.1f}-{s['end']:5.1f} s  {s['instruction'][:60]}" for s in segments]
    joint_figure.finish(plt, fig, axes, lines, "recording time (s)", title, path)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--bag", default=str(BUNDLE / "kitchen_0003"), help="recording to replay (default: the demo policy's held-out one)")
    ap.add_argument("--annotations", default=str(BUNDLE / "annotations.yaml"))
    ap.add_argument("--node-config", default=str(ROOT / "config" / "node" / "kitchen_sim.yaml"))
    ap.add_argument("--rate", type=float, default=1.0, help="replay speed")
    ap.add_argument("--out", default=str(ROOT / "runs" / "demo" / "replay"))
    ap.add_argument("--domain", type=int, default=int(os.environ.get("ROS_DOMAIN_ID", "42")))
    args = ap.parse_args()
    import yaml

    out = pathlib.Path(args.out)
    bag = pathlib.Path(args.bag)
    segments = sorted(
        (s for s in yaml.safe_load(pathlib.Path(args.annotations).read_text())["segments"] if s["bag"] == bag.name),
        key=lambda s: s["start"],
    )
    session = ReplaySession(args.checkpoint, args.node_config, bag, args.domain, out, annotations=args.annotations)
    obs = session.observer
    wall0 = time.monotonic()
    t_rec, q_rec = recorded(bag, "/playfusion/joint_command")
    t_start = t_rec[0]
    try:
        print(
            f"demo: serving {args.checkpoint} ({pathlib.Path(args.node_config).name}) on ROS domain {args.domain}; logs in {out}",
            flush=True,
        )
        session.start_node()
        deadline = time.monotonic() + 60
        while obs.last_status() is None:
            if session.node.poll() is not None or time.monotonic() > deadline:
                raise SystemExit(f"demo: the node did not come up; its log:\n{session.node_log_tail()}")
            time.sleep(0.1)
        print(f"demo: node up; replaying {bag.name} ({t_rec[-1] - t_start:.1f} s) in place of the robot", flush=True)
        session.start_replay("--clock", "--rate", str(args.rate))
        shown = 0
        while session.replay.poll() is None:
            time.sleep(1.0)
            lines = (out / "replay_1.log").read_text().splitlines()
            for line in lines[shown:]:
                if line.startswith("instruction "):
                    _, t, text = line.split(" ", 2)
                    print(
                        f"  -> instruction at {float(t):.1f} s (as `ros2 topic pub /playfusion/instruction std_msgs/msg/String \"{{data: '{text}'}}\"`)",
                        flush=True,
                    )
            shown = len(lines)
            print(live_line(obs, t_start, wall0), flush=True)
        obs.say("stop")
        time.sleep(1.0)
        print(live_line(obs, t_start, wall0), flush=True)
        code, secs = session.stop_node(signal.SIGINT)
        print(f"demo: node stopped by SIGINT, exit code {code} after {secs:.1f} s", flush=True)
        chunks = [c for _, c in obs.snapshot(obs.chunks)]
        errors = chunk_errors(chunks, t_rec, q_rec)
        inference = [1e3 * stamp_s(c.inference_time) for c in chunks]
        status = obs.last_status()
        summary = {
            "checkpoint": str(args.checkpoint),
            "bag": str(bag),
            "replay_rate": args.rate,
            "node_exit_code": code,
            "chunks": len(chunks),
            "inference_ms_median": float(np.median(inference)) if inference else None,
            "inference_ms_p95": float(np.percentile(inference, 95)) if inference else None,
            "commands": len(obs.snapshot(obs.commands)),
            "open_loop_rmse_rad_median": float(np.median([e[2] for e in errors])) if errors else None,
            "open_loop_executed_rmse_rad_median": float(np.median([e[3] for e in errors])) if errors else None,
            "instructions_planned": sorted({c.instruction for c in chunks}),
            "rejected": {
                "images": status.rejected_images,
                "joint_states": status.rejected_joint_states,
                "instructions": status.rejected_instructions,
            },
            "watchdog_holds": status.watchdog_holds,
        }
        png = out / "commanded_vs_recorded.png"
        title = (
            f"{bag.name} replayed into the node ({pathlib.Path(args.checkpoint).name}): {len(chunks)} chunks, inference median "
            f"{summary['inference_ms_median'] or 0:.0f} ms, open-loop RMS median {summary['open_loop_rmse_rad_median'] or float('nan'):.2f} rad"
        )
        plot(png, obs, bag, t_rec, q_rec, segments, title)
        (out / "summary.json").write_text(json.dumps(summary, indent=1))
        print(json.dumps(summary, indent=1))
        print(f"demo: wrote {png} and {out / 'summary.json'}")
        if code != 0 or not chunks:
            raise SystemExit("demo: the node did not plan or did not exit cleanly (see node.log)")
    finally:
        session.close()


if __name__ == "__main__":
    main()
