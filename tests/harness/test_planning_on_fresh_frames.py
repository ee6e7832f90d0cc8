"""Planning on fresh camera frames (node parameter fresh_frame_lookahead_ms), seen at the robot's side in
the chunks' stamps (ActionChunk header.stamp is the observation time t_obs). With continuous_replanning,
the node plans once per new frame and never twice on the same one; with the lookahead off it plans again
on the frame it has already planned from, as soon as each chunk is back (the behaviour the parameter
replaces). The stand-in robot sends frames at 10 Hz; the demo policy plans in about 30 ms."""

import time

import node_process
from node_params import ros_params
from observer import wait_for
from test_node import checkpoint  # noqa: F401  (the fixture: a briefly trained demo policy)
from test_node_safety import node_and_robot, run_task


def chunk_stamps(playfusion_bin, root, checkpoint, tmp_path, params, count=12):  # noqa: F811
    with node_and_robot(
        playfusion_bin, root, checkpoint, tmp_path, node_process.fresh_domain(), extra=["--ros-args", *ros_params(params)]
    ) as (
        _,
        robot,
        _,
    ):
        started = time.monotonic()
        run_task(robot)
        chunks = wait_for(
            lambda: (c := [m for t, m in robot.snapshot(robot.chunks) if t >= started]) and len(c) >= count and c, 40, f"{count} chunks"
        )
        return [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in chunks]


def test_continuous_replanning_plans_once_per_new_frame(playfusion_bin, root, checkpoint, tmp_path):  # noqa: F811
    stamps = chunk_stamps(playfusion_bin, root, checkpoint, tmp_path, {"continuous_replanning": True})
    assert len(set(stamps)) == len(stamps), f"two chunks planned from one frame: {stamps}"
    gaps = [b - a for a, b in zip(stamps, stamps[1:])]
    assert all(g > 0 for g in gaps), f"a chunk planned from an older frame than the one before: {gaps}"
    # A plan for every frame, give or take one the loaded machine's scheduling delays.
    assert sorted(gaps)[len(gaps) // 2] < 0.15, f"median {sorted(gaps)[len(gaps) // 2]:.3f} s between planned frames (frames every 0.1 s)"


def test_without_the_lookahead_continuous_replanning_plans_again_on_the_same_frame(playfusion_bin, root, checkpoint, tmp_path):  # noqa: F811
    stamps = chunk_stamps(playfusion_bin, root, checkpoint, tmp_path, {"continuous_replanning": True, "fresh_frame_lookahead_ms": 0})
    assert len(set(stamps)) < len(stamps), f"every chunk came from a new frame even without the lookahead: {stamps}"
