"""Real-time chunking through the node (scheduler blend `inpaint`), measured over DDS at the robot's side
(robot.py): with an injected 200 ms inference delay every chunk after the first is planned to continue the
executing one (frozen steps reported in ActionChunk), its seam with the stream is no larger than the
largest step within a chunk, and the command stream keeps the limits."""

import time

import node_process
from node_params import ros_params
from observer import wait_for
from test_node import checkpoint  # noqa: F401  (the fixture: a briefly trained demo policy)
from test_node_safety import assert_within_velocity_limits, node_and_robot, run_task


def test_inpainted_chunks_continue_the_executing_one(playfusion_bin, root, checkpoint, tmp_path):  # noqa: F811
    params = ros_params({"scheduler": {"blend": {"mode": "inpaint", "overlap_s": 0.4}}, "inference_delay_ms": 200})
    with node_and_robot(playfusion_bin, root, checkpoint, tmp_path, node_process.fresh_domain(), extra=["--ros-args", *params]) as (
        _,
        robot,
        _,
    ):
        t_task = time.monotonic()
        run_task(robot)
        chunks = wait_for(
            lambda: (c := [m for t, m in robot.snapshot(robot.chunks) if t >= t_task]) and len(c) >= 6 and c, 30, "six chunks"
        )
        later = chunks[1:]
        # 200 ms of delay plus inference at dt 0.1 s: at least 2 steps run before a chunk can take over.
        assert all(m.frozen_steps >= 2 and m.overlap_steps == 4 for m in later), [(m.frozen_steps, m.overlap_steps) for m in later]
        assert chunks[0].frozen_steps == 0, "the first chunk of a stream has nothing to continue"
        worst = max(m.seam_discontinuity_rad for m in later)
        within = max(m.within_chunk_step_rad for m in later)
        assert worst <= within, f"seam {worst:.4f} rad larger than the largest step within a chunk ({within:.4f} rad)"
        after = [c for c in robot.snapshot(robot.commands) if c[0] >= t_task]
        assert_within_velocity_limits(after, "inpainted chunks with a 200 ms delay")
