"""The skills comparison as a Markdown table, from `kitchen eval` output folders: per method, single-task
success (Kitchen-A-like) and two-task success (Kitchen-B-like) with 95 % Wilson intervals and episode
counts, the wrong-task rate, and what the sim measured (real-time factor, latency in sim time, command jerk).

    python -m kitchen table --row PlayFusion SINGLE_DIR SEQUENCE_DIR --row GCBC SINGLE_DIR - ...
"""

import json
import pathlib


def _summary(folder):
    if folder in (None, "-"):
        return None
    return json.loads((pathlib.Path(folder) / "results.json").read_text())["summary"]


def _rate(s):
    if s is None:
        return "not measured"
    return f"{s['successes']}/{s['episodes']} = {100 * s['rate']:.0f} % ({100 * s['ci95'][0]:.0f}-{100 * s['ci95'][1]:.0f} %)"


def run(args):
    lines = [
        "| method | single task (Kitchen-A-like) | wrong task | two tasks in order (Kitchen-B-like) | real-time factor | obs-to-chunk latency (sim) | command jerk |",
        "|---|---|---|---|---|---|---|",
    ]
    per_task = {}
    for method, single, sequence in args.row:
        a, b = _summary(single), _summary(sequence)
        wrong = f"{100 * a['wrong_task_rate']:.0f} %" if a else "-"
        rtf = a["real_time_factor_median"] if a else None
        lat = a["latency_sim_ms_median"] if a else None
        jerk = a["command_mean_abs_jerk_median"] if a else None
        fmt = lambda v, spec, unit: "-" if v is None else f"{format(v, spec)}{unit}"
        lines.append(
            f"| {method} | {_rate(a)} | {wrong} | {_rate(b)} | {fmt(rtf, '.2f', 'x')} | {fmt(lat, '.0f', ' ms')} | {fmt(jerk, '.0f', ' rad/s^3')} |"
        )
        if a:
            per_task[method] = {t["task"]: f"{t['successes']}/{t['episodes']}" for t in a["per_task"]}
    tasks = sorted({t for v in per_task.values() for t in v})
    lines += ["", "| method | " + " | ".join(tasks) + " |", "|---" * (len(tasks) + 1) + "|"]
    lines += [f"| {m} | " + " | ".join(v.get(t, "-") for t in tasks) + " |" for m, v in per_task.items()]
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        pathlib.Path(args.out).write_text(text)
