"""Instructions the policy cannot do: the node, in its own process over DDS, refuses an instruction far from
every training instruction (min_instruction_similarity, for a checkpoint without a calibrated decision),
the opposite of a learned one and a negation, holds the arm, and says why in PolicyStatus; known
instructions still run, and their chunks name their nearest training instruction."""

import os
import signal
import subprocess
import time

import node_params
import node_process
import numpy as np
from observer import wait_for
from robot import HOME, RobotRunner
from test_node import checkpoint  # noqa: F401  (the fixture: a briefly trained demo policy)


def refused_as(status, text):
    """The status if it reports `text` refused, else None."""
    return status if status is not None and status.instruction == text and status.state_name == "REFUSED_INSTRUCTION" else None


def test_an_instruction_far_from_training_is_refused_and_the_arm_holds(playfusion_bin, root, checkpoint, tmp_path):  # noqa: F811
    """The FR3 preset's min_instruction_similarity: "make me a sandwich" is refused with the nearest known instruction and
    its similarity in status, the arm holds where it is; a known instruction then runs, and its chunks
    carry the nearest training instruction (itself, cosine 1)."""
    preset = root / "config" / "node" / "franka_fr3.yaml"
    threshold = node_params.preset(preset)["min_instruction_similarity"]
    assert threshold > 0.3, "the preset refuses unrelated requests"
    node_process.fresh_domain()
    env = dict(os.environ, RUST_LOG="info,rustdds=warn,ros2_client=warn")
    env.pop("LD_LIBRARY_PATH", None)
    node = subprocess.Popen(
        [str(playfusion_bin), "serve", "--config", str(preset), "--checkpoint", str(checkpoint)],
        cwd=root,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.STDOUT,
    )
    runner = RobotRunner()
    robot = runner.robot
    try:
        wait_for(
            lambda: (robot.last_status() or None) and robot.last_status().state_name == "WAITING_FOR_INSTRUCTION", 30, "fresh observations"
        )
        robot.say("make me a sandwich")
        s = wait_for(
            lambda: (lambda s: s if s.state_name == "REFUSED_INSTRUCTION" else None)(robot.last_status()), 15, "REFUSED_INSTRUCTION"
        )
        assert s.instruction == "make me a sandwich" and s.nearest_instruction in {
            "open the microwave",
            "turn on the light switch",
            "slide the cabinet open",
            "move the kettle",
        }
        assert s.instruction_similarity < threshold and "refused" in s.last_error and s.nearest_instruction in s.last_error
        time.sleep(1.0)
        q = np.array([m.data for _, m in robot.snapshot(robot.commands)[-20:]])
        assert len(q) == 20 and np.abs(q - np.array(HOME)).max() < 0.03, "the arm holds at the measured pose"
        assert not robot.snapshot(robot.chunks), "nothing was planned for the refused instruction"
        for text, why in [("close the microwave", "is the opposite of"), ("don't open the microwave", "negation")]:
            robot.say(text)
            refused = wait_for(lambda t=text: refused_as(robot.last_status(), t), 15, text)
            assert why in refused.last_error and "the arm holds" in refused.last_error, refused.last_error
        time.sleep(0.5)
        assert not robot.snapshot(robot.chunks), "nothing was planned for the opposite or the negation"
        robot.say("open the microwave")
        wait_for(lambda: robot.last_status().state_name == "RUNNING" or None, 15, "RUNNING on a known instruction")
        chunk = wait_for(lambda: robot.snapshot(robot.chunks), 15, "a chunk")[-1][1]
        assert chunk.nearest_instruction == "open the microwave" and abs(chunk.instruction_similarity - 1.0) < 1e-4
        assert abs(robot.last_status().instruction_similarity - 1.0) < 1e-4
    finally:
        runner.close()
        node.send_signal(signal.SIGINT)
        node.wait(timeout=10)
