"""The per-joint figure of the demos (demo_replay.py, demo_closed_loop.py): seven joint panels and an
eighth with the legend and the instruction segments."""


def joint_axes():
    """A 4x2 figure for 7 joints; returns (plt, fig, axes)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 2, figsize=(13, 10), sharex=True)
    return plt, fig, axes


def finish(plt, fig, axes, segment_lines, xlabel, title, path, text_y=0.55):
    """Legend and shaded-segment list in the eighth panel, labels, title; saves and closes."""
    legend_ax = axes.flat[7]
    legend_ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    legend_ax.legend(handles, labels, loc="upper left", fontsize=9)
    legend_ax.text(
        0.0,
        text_y,
        "instructions (shaded):\n" + "\n".join(segment_lines),
        va="top",
        fontsize=8,
        family="monospace",
        transform=legend_ax.transAxes,
    )
    for ax in axes[-1]:
        ax.set_xlabel(xlabel)
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
