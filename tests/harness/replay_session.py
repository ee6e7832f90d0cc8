"""A recording in place of the robot, end to end: the policy node started from the project's launch
script (`launch_scripts/serve.sh CHECKPOINT NODE_CONFIG`), `replay.py` publishing a bag, and an
Observer in this process recording what the node publishes. All three are separate DDS participants
on a ROS domain of their own. Used by test_replay.py and the demo (demo_replay.py)."""

import os
import pathlib
import signal
import subprocess
import sys

import node_process
from node_params import ros_params
from node_topics import NodeTopics
from observer import Observer, Spinner

HARNESS = pathlib.Path(__file__).resolve().parent
ROOT = HARNESS.parents[1]


# The small demo policy is trained on 8 recordings (20 instructions): the held-out recording's own
# phrases are 0.50-0.84 from its nearest training instruction, so the presets' refusal threshold (0.7,
# measured for the 297-instruction kitchen policy) would refuse some of them. Replays accept everything.
# A replay is open loop: the recording, not the arm, sends the joint states, so the tracking monitor
# would stop every stream that leaves the recorded path; every instruction is accepted; both outputs
# (stream and trajectory) are sent, since no controller executes either.
REPLAY_OVERRIDES = {"min_instruction_similarity": -1.0, "tracking": {"enabled": False}, "output": "both"}


class ReplaySession:
    def __init__(self, checkpoint, node_config, bag, domain, log_dir, annotations=None, robot="panda", overrides=REPLAY_OVERRIDES):
        self.checkpoint, self.bag, self.annotations = checkpoint, bag, annotations
        self.domain, self.log_dir = domain, pathlib.Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.node_config, self.node_params = pathlib.Path(node_config), ros_params(overrides)
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(domain), RUST_LOG="info,rustdds=warn,ros2_client=warn")
        os.environ["ROS_DOMAIN_ID"] = str(domain)  # the observer's rclpy context
        self.spinner = Spinner(lambda: Observer(topics=NodeTopics(robot=robot)))
        self.observer = self.spinner.node
        self.node = self.replay = None
        self.replays = 0

    def start_node(self, *ros_args, serve_args=()):
        """The node, with `serve` options `serve_args` (e.g. ("--completion-detector", FILE)) and ROS arguments."""
        self.node_log = open(self.log_dir / "node.log", "w+")
        self.node = node_process.start_node(
            self.checkpoint, self.node_config, *serve_args, ros_args=[*self.node_params, *ros_args], log=self.node_log, domain=self.domain
        )
        return self.node

    def start_replay(self, *args):
        """replay.py on the bag (with its annotations) and extra arguments, e.g. "--clock", "--drop-images", "0.2"."""
        self.replays += 1
        self.replay_log = open(self.log_dir / f"replay_{self.replays}.log", "w+")
        cmd = [
            sys.executable,
            str(HARNESS / "replay.py"),
            "--bag",
            str(self.bag),
            *(["--annotations", str(self.annotations)] if self.annotations else []),
            *args,
        ]
        self.replay = subprocess.Popen(cmd, env=self.env, stdout=self.replay_log, stderr=subprocess.STDOUT, text=True)
        return self.replay

    def wait_replay(self, timeout):
        return self.replay.wait(timeout=timeout)

    def kill_replay(self):
        """SIGKILL: the publisher vanishes without a goodbye, as a crashed driver would."""
        if self.replay and self.replay.poll() is None:
            self.replay.kill()
            self.replay.wait(timeout=10)

    def stop_node(self, sig=signal.SIGINT, timeout=15):
        """Sends `sig` and returns (exit code, seconds to exit)."""
        return node_process.stop_node(self.node, sig, timeout)

    def node_log_tail(self, n=3000):
        self.node_log.flush()
        return (self.log_dir / "node.log").read_text()[-n:]

    def close(self):
        self.kill_replay()
        if self.node:
            node_process.stop_node(self.node)
        self.spinner.close()
