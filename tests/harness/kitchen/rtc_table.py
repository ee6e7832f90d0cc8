"""The real-time chunking measurements as a Markdown table (docs/realtime-chunking.md "Real-time chunking"): one row per
`MODE_DELAYms` folder that launch_scripts/rtc_matrix.sh wrote, with success and its 95 % Wilson interval,
the seams (jump a plain switch would make, median and max, against the largest step within a chunk),
frozen steps, command jerk measured by the sim, and the inference time per chunk.

    python -m kitchen rtc-table --dir runs/eval/rtc_45000 --out table.md
"""

import json
import pathlib

ORDER = {"none": 0, "linear": 1, "ensemble": 2, "inpaint": 3}


def run(args):
    rows = []
    for d in pathlib.Path(args.dir).iterdir():
        f = d / "results.json"
        if d.is_dir() and f.exists() and d.name.endswith("ms"):
            mode, delay = d.name.rsplit("_", 1)
            rows.append((int(delay[:-2]), ORDER.get(mode, 9), mode, json.loads(f.read_text())["summary"]))
    lines = [
        "| injected delay | blend | single task | 95 % CI | wrong task | seam, median / max | largest step within a chunk | frozen steps | command jerk | inference |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    fmt = lambda v, spec: "-" if v is None else format(v, spec)
    for delay, _, mode, s in sorted(rows):
        lines.append(
            f"| {delay} ms | {mode} | {s['successes']}/{s['episodes']} = {100 * s['rate']:.0f} % | {100 * s['ci95'][0]:.0f}-{100 * s['ci95'][1]:.0f} % | "
            f"{100 * s['wrong_task_rate']:.0f} % | {fmt(s.get('seam_rad_median'), '.3f')} / {fmt(s.get('seam_rad_max'), '.3f')} rad | "
            f"{fmt(s.get('within_chunk_step_rad_max'), '.3f')} rad | {fmt(s.get('frozen_steps_median'), '.0f')} | "
            f"{fmt(s.get('command_mean_abs_jerk_median'), '.0f')} rad/s^3 | {fmt(s.get('inference_ms_median'), '.1f')} ms |"
        )
    text = "\n".join(lines) + "\n"
    print(text)
    if args.out:
        pathlib.Path(args.out).write_text(text)
