"""python -m kitchen {experts,generate,sim,eval} (run from tests/harness, or with it on PYTHONPATH).

experts   --resets N               success rate of each scripted expert over N randomised resets
generate  --episodes N --out DIR   language-annotated play as MCAP bags + annotations [--image-size 96]
sim                                the simulator as an rclpy robot node (see sim_node.py)
eval      --checkpoint FILE ...    closed-loop evaluation through ROS 2 (see evaluate.py)
bundle    --checkpoint FILE ...    a checkpoint as config/policies/kitchen.safetensors with its provenance
bundle-detector --detector FILE ... a completion detector as config/policies/kitchen.completion.safetensors
curve     --point METHOD STEP DIR  closed-loop success against training steps (PNG)
table     --row METHOD SINGLE SEQ  the comparison as a Markdown table
similarity --checkpoint FILE       where min_instruction_similarity separates paraphrases from other requests
"""

import argparse
import json
import multiprocessing
import pathlib
import sys
import time


def cmd_experts(args):
    import numpy as np

    from .experts import EXPERTS, Hand, Style
    from .world import TASKS, KitchenWorld

    world = KitchenWorld(render=False)
    report = {}
    for task in args.tasks or TASKS:
        ok = 0
        t0 = time.perf_counter()
        for i in range(args.resets):
            rng = np.random.default_rng([args.seed, i])
            world.reset(rng)
            done = []
            for q, width in EXPERTS[task](world, Hand(world), Style(rng)):
                world.command(q, width)
                done += world.tick()
            for _ in range(25):
                done += world.tick()
            ok += task in done
        report[task] = {"successes": ok, "resets": args.resets, "rate": ok / args.resets, "wall_s": time.perf_counter() - t0}
        print(f"{task:14s} {ok}/{args.resets} ({100 * ok / args.resets:.0f} %)", file=sys.stderr)
    print(json.dumps(report, indent=1))


def _one(job):
    from .play import generate_one

    return generate_one(*job)


def cmd_generate(args):
    from tqdm import tqdm

    from .play import write_sidecars

    t0 = time.perf_counter()
    jobs = [(args.out, i, args.seed, args.image_size, not args.no_compress, args.msaa) for i in range(args.episodes)]
    with multiprocessing.get_context("fork").Pool(args.workers, maxtasksperchild=8) as pool:
        episodes = list(tqdm(pool.imap(_one, jobs), total=len(jobs), desc="play episodes", unit="ep"))
    write_sidecars(
        args.out,
        episodes,
        args.image_size,
        world={"image_size": args.image_size, "msaa": args.msaa, "seed": args.seed, "episodes": args.episodes},
    )
    wall = time.perf_counter() - t0
    play_s = sum(e["duration_s"] for e in episodes)
    n_seg = sum(len(e["segments"]) for e in episodes)
    print(
        json.dumps(
            {
                "episodes": len(episodes),
                "play_s": play_s,
                "segments": n_seg,
                "wall_s": wall,
                "workers": args.workers,
                "completions": sum(len(e["completions"]) for e in episodes),
            },
            indent=1,
        )
    )


def main():
    from .world import DEFAULT_MSAA

    ap = argparse.ArgumentParser(prog="python -m kitchen", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    e = sub.add_parser("experts", help="success rate of each scripted expert")
    e.add_argument("--resets", type=int, default=50)
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--tasks", nargs="*")
    g = sub.add_parser("generate", help="language-annotated play as rosbag2 (MCAP)")
    g.add_argument("--episodes", type=int, required=True)
    g.add_argument("--out", required=True)
    g.add_argument("--image-size", type=int, default=96)
    g.add_argument("--seed", type=int, default=0)
    g.add_argument("--workers", type=int, default=max(1, multiprocessing.cpu_count()))
    g.add_argument("--no-compress", action="store_true", help="plain MCAP chunks instead of zstd")
    g.add_argument("--msaa", type=int, default=DEFAULT_MSAA, help="camera anti-aliasing samples (the bundled play: 8)")
    s = sub.add_parser("sim", help="the simulator as an rclpy robot node")
    s.add_argument("--seed", type=int, default=0, help="the randomised reset")
    s.add_argument("--image-size", type=int, default=96)
    s.add_argument("--msaa", type=int, default=DEFAULT_MSAA, help="camera anti-aliasing samples: as the policy's play was rendered")
    s.add_argument("--real-time-factor", type=float, default=1.0, help="sim seconds per wall second at most (0: as fast as it goes)")
    s.add_argument("--lockstep", action="store_true", help="while a command stream runs, each tick waits for its command")
    s.add_argument("--clock-start-s", type=float, default=0.0, help="sim time of the first tick (/clock)")
    s.add_argument("--drive-expert", action="store_true", help="answer instructions with the scripted experts")
    s.add_argument("--run-for-s", type=float, default=None, help="stop after this many wall seconds")
    s.add_argument("--status-json", help="write counters and completions here on exit")
    s.add_argument("--video", help="write the video camera's frames (10 Hz of sim time) to this animated GIF on exit")
    s.add_argument("--video-size", type=int, default=256, help="video camera resolution (px)")
    v = sub.add_parser("eval", help="closed-loop evaluation through ROS 2")
    v.add_argument("--checkpoint", help="policy checkpoint served by the node")
    v.add_argument("--policy", choices=["node", "expert"], default="node", help="the node with --checkpoint, or the scripted experts")
    v.add_argument("--instructions", required=True, help="eval_instructions.yaml (held-out phrases) from `generate`")
    v.add_argument("--episodes", type=int, default=14)
    v.add_argument(
        "--mode",
        choices=["single", "sequence", "chain", "refuse"],
        default="single",
        help="the instructions file's list: single tasks, two-task sequences, longer chains, or instructions the node must refuse",
    )
    v.add_argument("--tasks", nargs="*", help="only these tasks (single) or first tasks (sequence)")
    v.add_argument("--out", default="kitchen_eval")
    v.add_argument("--resume", action="store_true", help="keep the episodes an interrupted run of the same command finished in --out")
    v.add_argument("--timeout-s", type=float, default=40.0, help="sim-time budget per episode")
    v.add_argument("--real-time-factor", type=float, default=3.0, help="cap on sim seconds per wall second (0: none)")
    v.add_argument("--no-lockstep", dest="lockstep", action="store_false", help="free-running sim instead of one tick per command")
    v.add_argument("--image-size", type=int, default=96)
    v.add_argument("--msaa", type=int, default=DEFAULT_MSAA, help="camera anti-aliasing samples: as the policy's play was rendered")
    v.add_argument("--seed", type=int, default=1000, help="resets are seeded seed + episode")
    v.add_argument(
        "--blend", choices=["none", "linear", "ensemble", "inpaint"], help="the scheduler's blend mode (default: the node config's)"
    )
    v.add_argument("--completion-detector", help="serve with this completion detector: compound instructions run step by step")
    v.add_argument(
        "--node-param",
        action="append",
        metavar="NAME=VALUE",
        help="a node parameter (dotted name, YAML value), e.g. workspace.keep_out_planes=[0,0,1,-0.1]; repeatable",
    )
    v.add_argument("--inference-delay-ms", type=float, help="hold each chunk this long before use (node clock): a slower robot computer")
    v.add_argument(
        "--instruction-grounding",
        choices=["embedding", "nearest_training_instruction"],
        help="condition on the instruction's own embedding or its nearest training instruction's (default: the node config's)",
    )
    v.add_argument("--node-config", default=str(pathlib.Path(__file__).resolve().parents[3] / "config" / "node" / "kitchen_sim.yaml"))
    m = sub.add_parser("similarity", help="nearest-training-instruction similarity of held-out and unrelated instructions")
    m.add_argument("--checkpoint", required=True)
    m.add_argument("--instructions", required=True, help="eval_instructions.yaml (its held-out compounds)")
    m.add_argument("--threshold", type=float, default=0.7)
    m.add_argument("--out", default="similarity")
    b = sub.add_parser("bundle", help="a checkpoint as the product's policy, with provenance and results")
    b.add_argument("--checkpoint", required=True)
    b.add_argument("--train-config", required=True)
    b.add_argument("--play", required=True, help="the generated play folder (its world.json)")
    b.add_argument("--eval-single", required=True, help="kitchen eval --mode single output folder")
    b.add_argument("--eval-sequence", help="kitchen eval --mode sequence output folder")
    b.add_argument("--name", default="kitchen")
    b.add_argument("--guard-timeout-s", type=float, default=30.0)
    bd = sub.add_parser(
        "bundle-detector", help="a completion detector beside the bundled policy, with its training report and sequence results"
    )
    bd.add_argument("--detector", required=True, help="playfusion train-completion output")
    bd.add_argument("--eval-sequence", required=True, help="kitchen eval --mode sequence --completion-detector output folder")
    bd.add_argument("--train-command", required=True, help="the train-completion command that made it (recorded in the card)")
    bd.add_argument("--name", default="kitchen")
    bd.add_argument(
        "--guard-evals",
        nargs="*",
        default=[],
        help="more sequence eval folders of the same policy and detector whose episodes also count when choosing the guard's first task",
    )
    c = sub.add_parser("curve", help="closed-loop success against training steps (PNG + JSON)")
    c.add_argument("--point", nargs=3, action="append", required=True, metavar=("METHOD", "STEP", "EVAL_DIR"))
    c.add_argument("--title", default="Franka Kitchen, single tasks from held-out instructions")
    c.add_argument("--out", default="curve.png")
    g2 = sub.add_parser("merge", help="several eval folders of one policy and mode as one result")
    g2.add_argument("inputs", nargs="+", help="kitchen eval output folders")
    g2.add_argument("--out", required=True)
    r2 = sub.add_parser("rtc-table", help="the real-time chunking matrix (launch_scripts/rtc_matrix.sh) as a Markdown table")
    r2.add_argument("--dir", required=True)
    r2.add_argument("--out")
    w = sub.add_parser("seams", help="the commanded stream around chunk seams, one panel per blend mode (PNG)")
    w.add_argument(
        "--run",
        nargs=2,
        action="append",
        required=True,
        metavar=("MODE", "DEMO_DIR"),
        help="a demo_closed_loop.py output folder (its streams.npz)",
    )
    w.add_argument("--start-s", type=float, default=3.0, help="window start, sim seconds after the first command")
    w.add_argument("--window-s", type=float, default=4.0)
    w.add_argument("--joints", type=int, nargs="*", default=[0, 1, 3], help="arm joints to draw (0-based)")
    w.add_argument("--out", default="seams.png")
    f = sub.add_parser("instruction-forms", help="held-out sequences with order words, 5-task chains and instructions to refuse (YAML)")
    f.add_argument("--out", help="default: kitchen/instruction_forms.yaml")
    t = sub.add_parser("table", help="the skills comparison as a Markdown table")
    t.add_argument(
        "--row",
        nargs=3,
        action="append",
        required=True,
        metavar=("METHOD", "SINGLE_DIR", "SEQUENCE_DIR"),
        help="'-' for a mode not measured",
    )
    t.add_argument("--out")
    args, rest = ap.parse_known_args()
    if args.command == "experts":
        cmd_experts(args)
    elif args.command == "generate":
        cmd_generate(args)
    else:  # the other commands live in their own modules, imported only when used
        import importlib

        module = {
            "eval": "evaluate",
            "merge": "evaluate",
            "sim": "sim_node",
            "rtc-table": "rtc_table",
            "bundle-detector": "bundle",
            "instruction-forms": "instruction_forms",
        }.get(args.command, args.command)
        mod = importlib.import_module(f".{module}", __package__)
        entry = {"merge": "merge", "bundle-detector": "run_detector"}.get(args.command, "run")
        getattr(mod, entry)(args)


if __name__ == "__main__":
    main()
