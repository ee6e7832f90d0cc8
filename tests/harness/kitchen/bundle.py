"""Bundles a kitchen checkpoint as the product's policy: copies it to config/policies/<name>.safetensors
with provenance in its safetensors metadata (`playfusion_training_config`, `playfusion_data`,
`playfusion_evaluation`: the training config, the play data's generator command and seed, and the
closed-loop results), and writes the same as a readable card, config/policies/<name>.json, with the
guard task (the most reliable task, which tests/harness/test_bundled_policy.py requires to keep working)."""

import json
import pathlib

import node_params
import numpy as np
import yaml
from safetensors import safe_open
from safetensors.numpy import save_file

ROOT = pathlib.Path(__file__).resolve().parents[3]


def run(args):
    ckpt = pathlib.Path(args.checkpoint)
    train_cfg = yaml.safe_load(pathlib.Path(args.train_config).read_text())
    world = json.loads((pathlib.Path(args.play) / "world.json").read_text())
    evaluation = {}
    for mode, folder in (("single", args.eval_single), ("sequence", args.eval_sequence)):
        if folder:
            r = json.loads((pathlib.Path(folder) / "results.json").read_text())["summary"]
            evaluation[mode] = {
                "episodes": r["episodes"],
                "successes": r["successes"],
                "rate": r["rate"],
                "ci95": r["ci95"],
                "wrong_task_rate": r["wrong_task_rate"],
                "per_task": {t["task"]: f"{t['successes']}/{t['episodes']}" for t in r["per_task"]},
            }
    per_task = json.loads((pathlib.Path(args.eval_single) / "results.json").read_text())["summary"]["per_task"]
    guard = max(per_task, key=lambda t: (t["rate"], t["episodes"]))["task"]
    data = {
        "generator": f"python -m kitchen generate --episodes {world['episodes']} --image-size {world['image_size']} --seed {world['seed']} --msaa {world['msaa']}",
        "seed": world["seed"],
        "episodes": world["episodes"],
        "image_size": world["image_size"],
        "msaa": world["msaa"],
        "eval_instructions": "tests/data/kitchen_play/eval_instructions.yaml",
    }
    preset = node_params.preset(ROOT / "config" / "node" / "kitchen_sim.yaml")
    serving = {
        "node_config": "config/node/kitchen_sim.yaml",
        "blend": preset["scheduler"]["blend"],
        "instruction_grounding": preset.get("instruction_grounding", "embedding"),
    }
    card = {
        "checkpoint": f"config/policies/{args.name}.safetensors",
        "source": str(ckpt),
        "train_config": str(args.train_config),
        "train_config_contents": train_cfg,
        "data": data,
        "evaluation": evaluation,
        "guard_task": guard,
        "guard_timeout_s": args.guard_timeout_s,
        "node_config": "config/node/kitchen_sim.yaml",
        "serving": serving,
    }
    with safe_open(str(ckpt), framework="numpy") as f:
        meta = dict(f.metadata())
        tensors = {k: np.ascontiguousarray(f.get_tensor(k)) for k in f.keys()}
    meta.update(
        playfusion_training_config=json.dumps(train_cfg), playfusion_data=json.dumps(data), playfusion_evaluation=json.dumps(evaluation)
    )
    out = ROOT / "config" / "policies"
    out.mkdir(parents=True, exist_ok=True)
    save_file(tensors, str(out / f"{args.name}.safetensors"), metadata=meta)
    (out / f"{args.name}.json").write_text(json.dumps(card, indent=1) + "\n")
    print(f"bundled {ckpt} as {out / (args.name + '.safetensors')} (guard task: {guard})")


def run_detector(args):
    """Copies a completion detector beside the bundled policy and records in the policy's card how it was
    trained, what it scored on held-out recordings, and the sequence evaluation served with it; the guard
    sequence (test_bundled_policy.py) starts with the first task whose sequences succeeded most."""
    import shutil

    out = ROOT / "config" / "policies"
    card_path = out / f"{args.name}.json"
    card = json.loads(card_path.read_text())
    with safe_open(str(args.detector), framework="numpy") as f:
        report = json.loads(f.metadata()["report"])
    r = json.loads((pathlib.Path(args.eval_sequence) / "results.json").read_text())
    by_first = {}
    for folder in [args.eval_sequence, *args.guard_evals]:
        for e in json.loads((pathlib.Path(folder) / "results.json").read_text())["episodes"]:
            by_first.setdefault(e["tasks"][0], []).append(e["success"])
    guard = max(sorted(by_first), key=lambda t: sum(by_first[t]) / len(by_first[t]))
    s = r["summary"]
    card["completion_detector"] = {
        "file": f"config/policies/{args.name}.completion.safetensors",
        "command": args.train_command,
        "held_out_pairs": report["held_out_pairs"],
        "held_out_segments": report["held_out_segments"],
        "steps": report["steps"],
        "wall_s": report["wall_s"],
        "evaluation": {
            "sequence": {
                "episodes": s["episodes"],
                "successes": s["successes"],
                "rate": s["rate"],
                "ci95": s["ci95"],
                "wrong_task_rate": s["wrong_task_rate"],
                "per_task": {t["task"]: f"{t['successes']}/{t['episodes']}" for t in s["per_task"]},
            }
        },
        "guard_first_task": guard,
        "guard_first_task_record": {t: f"{sum(v)}/{len(v)}" for t, v in sorted(by_first.items())},
    }
    target = out / f"{args.name}.completion.safetensors"
    if pathlib.Path(args.detector).resolve() != target.resolve():
        shutil.copyfile(args.detector, target)
    card_path.write_text(json.dumps(card, indent=1) + "\n")
    print(f"bundled {args.detector} as {out / (args.name + '.completion.safetensors')} (guard sequences start with: {guard})")
