"""Closed-loop success against training steps (the skills learning curve): one point per
`kitchen eval` output folder, with its 95 % Wilson interval, one line per method. Writes the PNG and
the points as JSON beside it.

    python -m kitchen curve --point PlayFusion 3000 EVAL_DIR --point GCBC 24000 EVAL_DIR ... --out curve.png
"""

import json
import pathlib


def run(args):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points = {}
    for method, step, folder in args.point:
        s = json.loads((pathlib.Path(folder) / "results.json").read_text())["summary"]
        points.setdefault(method, []).append(
            {
                "step": int(step),
                "successes": s["successes"],
                "episodes": s["episodes"],
                "rate": s["rate"],
                "ci95": s["ci95"],
                "mode": s["mode"],
                "eval": str(folder),
            }
        )
    fig, ax = plt.subplots(figsize=(7, 4))
    for method, ps in points.items():
        ps.sort(key=lambda p: p["step"])
        x = [p["step"] for p in ps]
        y = [100 * p["rate"] for p in ps]
        err = [[100 * (p["rate"] - p["ci95"][0]) for p in ps], [100 * (p["ci95"][1] - p["rate"]) for p in ps]]
        ax.errorbar(x, y, yerr=err, marker="o", capsize=3, label=method)
        for p in ps:
            ax.annotate(
                f"{p['successes']}/{p['episodes']}", (p["step"], 100 * p["rate"]), fontsize=7, xytext=(4, 4), textcoords="offset points"
            )
    ax.set_xlabel("training steps (batch 64)")
    ax.set_ylabel("closed-loop success (%), 95 % Wilson CI")
    ax.set_ylim(0, 100)
    ax.set_title(args.title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    out = pathlib.Path(args.out)
    fig.savefig(out, dpi=100)
    out.with_suffix(".json").write_text(json.dumps(points, indent=1))
    print(f"wrote {out} and {out.with_suffix('.json')}")
