"""Where `min_instruction_similarity` should sit: the cosine similarity (all-MiniLM-L6-v2) of each
instruction to its nearest training instruction, as `playfusion embed --checkpoint` reports it and the
node applies it, for three groups: the held-out paraphrases of the evaluation (single tasks), the
held-out compound instructions (two tasks), and requests the kitchen policy cannot do. Writes
similarity.json (every instruction, its nearest training instruction and similarity, and the
separation at the threshold) and similarity.png (the three groups against the threshold)."""

import json
import pathlib
import subprocess

import yaml

from . import language

ROOT = pathlib.Path(__file__).resolve().parents[3]
UNRELATED = [
    "make me a sandwich",
    "what time is it",
    "dance for me",
    "clean the floor",
    "pour a glass of water",
    "fold the laundry",
    "open the fridge",
    "put the cup in the sink",
    "wash the dishes",
    "turn off the radio",
    "pick up the red block",
    "close the window",
    "hello robot",
    "stop moving so fast",
    "bake a cake",
    "throw the ball",
    "open the oven",
    "turn on the tv",
    "grab the knife",
    "move the chair",
    "water the plants",
    "unlock the door",
    "put the apple on the plate",
    "sweep the table",
]


def run(args):
    groups = {
        "held-out paraphrases": [p for v in language.HELD_OUT.values() for p in v],
        "held-out compounds": [e["instruction"] for e in yaml.safe_load(pathlib.Path(args.instructions).read_text())["sequence"]],
        "unrelated requests": UNRELATED,
    }
    texts = [t for g in groups.values() for t in g]
    proc = subprocess.run(
        [
            str(ROOT / "target" / "release" / "playfusion"),
            "--threads",
            "1",
            "embed",
            "--json",
            "--checkpoint",
            str(args.checkpoint),
            *texts,
        ],
        capture_output=True,
        text=True,
        check=True,
    )
    near = {r["text"]: r["nearest_training_instruction"] for r in json.loads(proc.stdout)}
    t = args.threshold
    report = {"checkpoint": str(args.checkpoint), "threshold": t, "groups": {}}
    for name, g in groups.items():
        sims = sorted(near[x]["cosine_similarity"] for x in g)
        report["groups"][name] = {
            "count": len(g),
            "min": sims[0],
            "median": sims[len(sims) // 2],
            "max": sims[-1],
            "accepted": sum(s >= t for s in sims),
            "instructions": {x: near[x] for x in g},
        }
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "similarity.json").write_text(json.dumps(report, indent=1))
    plot(out / "similarity.png", report)
    for name, g in report["groups"].items():
        print(
            f"{name:22s} {g['count']:3d}: min {g['min']:.3f} median {g['median']:.3f} max {g['max']:.3f}; accepted at {t}: {g['accepted']}/{g['count']}"
        )
    return report


def plot(path, report):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(9, 3.6))
    for k, (name, g) in enumerate(report["groups"].items()):
        sims = [v["cosine_similarity"] for v in g["instructions"].values()]
        ax.scatter(sims, k + np.random.default_rng(k).uniform(-0.15, 0.15, len(sims)), s=14, label=name)
        for text, v in g["instructions"].items():
            if name == "unrelated requests" and v["cosine_similarity"] >= report["threshold"]:
                ax.annotate(
                    f"{text!r} ~ {v['instruction']!r}",
                    (v["cosine_similarity"], k),
                    fontsize=7,
                    xytext=(-120, 10),
                    textcoords="offset points",
                )
    ax.axvline(report["threshold"], color="k", ls="--", lw=1)
    ax.text(report["threshold"] + 0.005, 1.5, f"min_instruction_similarity {report['threshold']}", fontsize=8)
    ax.set_yticks(range(len(report["groups"])), list(report["groups"]))
    ax.set_xlabel("cosine similarity to the nearest training instruction (all-MiniLM-L6-v2)")
    ax.set_xlim(0, 1)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
