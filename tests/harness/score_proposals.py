"""How well `playfusion annotate`'s proposals find the kitchen generator's own segment boundaries
(its labels, which the tool never sees): the share of true boundaries (every segment's start and end)
within 0.5 s of a proposal, proposals per true boundary, and, for the completion detector's "looks
done" proposals, the share of single-step segment ends they find and how many of them are near one.

Scored on the recordings the bundled completion detector was held out from (its report's
`held_out_recordings`) that are in the play folder, with the detector's proposals and without:

    python tests/harness/score_proposals.py [--play .cache/play/kitchen_200] [--json]

The bundled play (tests/data/kitchen_play, the default) holds one of them, kitchen_0007;
`python -m kitchen generate --episodes 200 --image-size 32 --seed 0 --msaa 0` (in tests/harness) makes
all ten, the play the kitchen policy and its detector were trained on.
"""

import argparse
import json
import pathlib
import struct
import sys
import time

import yaml

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from test_annotate import Server  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
BIN = ROOT / "target" / "release" / "playfusion"
CHECKPOINT = ROOT / "config" / "policies" / "kitchen.safetensors"
DETECTOR = ROOT / "config" / "policies" / "kitchen.completion.safetensors"
TOLERANCE_S = 0.5


def held_out_recordings(detector: pathlib.Path = DETECTOR) -> list[str]:
    raw = detector.read_bytes()
    (n,) = struct.unpack("<Q", raw[:8])
    report = json.loads(json.loads(raw[8 : 8 + n])["__metadata__"]["report"])
    return report["held_out_recordings"]


def score(recordings: list[dict], truth: list[dict]) -> dict:
    """Scores the `recordings` of an /api/state answer against the generator's `truth` segments."""
    hit = total = proposals = ends = ends_found = done = done_near = 0
    minutes = 0.0
    for rec in recordings:
        mine = [x for x in truth if x["bag"] == rec["name"]]
        bounds = {round(x["start"], 2) for x in mine} | {round(x["end"], 2) for x in mine}
        single_ends = {round(x["end"], 2) for x in mine if ", then" not in x["instruction"]}
        ts = [p["t_s"] for p in rec["proposals"]]
        looks_done = [p["t_s"] for p in rec["proposals"] if p.get("instruction")]
        near = lambda t, pool: any(abs(t - x) <= TOLERANCE_S for x in pool)  # noqa: E731
        total += len(bounds)
        hit += sum(near(b, ts) for b in bounds)
        proposals += len(ts)
        ends += len(single_ends)
        ends_found += sum(near(e, looks_done) for e in single_ends)
        done += len(looks_done)
        done_near += sum(near(t, bounds) for t in looks_done)
        minutes += rec["duration_s"] / 60
    return {
        "recordings": len(recordings),
        "boundaries": total,
        "recall": hit / max(total, 1),
        "boundaries_found": hit,
        "proposals": proposals,
        "per_boundary": proposals / max(total, 1),
        "per_minute": proposals / max(minutes, 1e-9),
        "single_step_ends": ends,
        "ends_found_by_looks_done": ends_found,
        "looks_done": done,
        "looks_done_near_a_boundary": done_near,
    }


def run(play: pathlib.Path, names: list[str], *extra: str) -> dict:
    truth = yaml.safe_load((play / "annotations.yaml").read_text())["segments"]
    t0 = time.perf_counter()
    s = Server(BIN, [play / n for n in names], pathlib.Path("/tmp") / f"pf_score_{play.name}.yaml", "--suggest", "false", *extra)
    try:
        state = s.state()
        out = score(state["recordings"], truth)
        out["open_s"] = time.perf_counter() - t0
        out["recorded_min"] = sum(r["duration_s"] for r in state["recordings"]) / 60
        return out
    finally:
        s.stop()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--play", type=pathlib.Path, default=ROOT / "tests" / "data" / "kitchen_play")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    names = [n for n in held_out_recordings() if (args.play / n).exists()]
    if not names:
        sys.exit(f"none of the detector's held-out recordings {held_out_recordings()} is in {args.play}")
    result = {
        "play": str(args.play),
        "held_out": names,
        "signals": run(args.play, names, "--no-completion"),
        "with_detector": run(args.play, names, "--checkpoint", str(CHECKPOINT), "--completion-detector", str(DETECTOR)),
    }
    if args.json:
        print(json.dumps(result, indent=1))
        return
    n = result["signals"]["boundaries"]
    print(f"{len(names)} held-out recordings of {args.play} ({result['signals']['recorded_min']:.1f} min), {n} true boundaries")
    print(
        "| proposals | true boundaries within 0.5 s | proposals per boundary | single-step ends found by 'looks done' |"
        " 'looks done' near a boundary | time to open |"
    )
    print("|---|---|---|---|---|---|")
    for key, label in (("signals", "gripper and speed"), ("with_detector", "+ completion detector")):
        r = result[key]
        print(
            f"| {label} | {r['boundaries_found']}/{r['boundaries']} = {r['recall']:.0%} | {r['per_boundary']:.1f}x |"
            f" {r['ends_found_by_looks_done']}/{r['single_step_ends']} | {r['looks_done_near_a_boundary']}/{r['looks_done']} |"
            f" {r['open_s']:.1f} s |"
        )


if __name__ == "__main__":
    main()
