"""The commanded stream around chunk seams, one panel per blend mode (docs/realtime-chunking.md "Real-time chunking"): each
panel is a closed-loop run (`demo_closed_loop.py --node-config ...`, its streams.npz), showing the
commanded arm joints over a window of sim time with every chunk's arrival (its seam) marked.

    python -m kitchen seams --run linear DIR --run inpaint DIR ... --window-s 4 --out seams.png
"""

import pathlib

import numpy as np


def run(args):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(args.run), 1, figsize=(8, 2.2 * len(args.run)), sharex=True, squeeze=False)
    for ax, (mode, folder) in zip(axes[:, 0], args.run):
        s = np.load(pathlib.Path(folder) / "streams.npz")
        t, q, arrivals = s["command_t"], s["command_q"], s["chunk_arrival_t"]
        start = t[0] + args.start_s
        keep = (t >= start) & (t <= start + args.window_s)
        for j in args.joints:
            ax.plot(t[keep] - start, q[keep, j], lw=1.2, label=f"joint {j + 1}")
        for a in arrivals[(arrivals >= start) & (arrivals <= start + args.window_s)]:
            ax.axvline(a - start, color="grey", lw=0.6, ls=":")
        steps = np.abs(np.diff(q[keep], axis=0)).max() if keep.sum() > 1 else float("nan")
        ax.set_title(f"{mode}: largest step between commands {steps:.4f} rad (dotted: chunk arrivals)", fontsize=9)
        ax.set_ylabel("command (rad)")
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("sim time (s)")
    axes[0, 0].legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")
