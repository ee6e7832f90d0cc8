"""The policy node's topic names as the node itself resolves them: `playfusion config --json` with the same
namespace, node name and robot (src/cli/config.rs, src/ros/topics.rs, src/ros/ros_args.rs). The harness
names the node's topics only through this, so a test of a renamed or namespaced node only says which name
and namespace it started the node with, and the Rust and Python sides cannot disagree."""

import functools
import json
import os
import pathlib
import subprocess

ROOT = pathlib.Path(__file__).resolve().parents[2]


def playfusion_bin():
    """The built `playfusion` (PLAYFUSION_BIN, else the release build)."""
    return pathlib.Path(os.environ.get("PLAYFUSION_BIN", ROOT / "target" / "release" / "playfusion"))


@functools.lru_cache(maxsize=64)
def resolved_config(namespace="/", node="playfusion", robot=None, cameras=("image",), preset=None):
    """`playfusion config --json` for a node started with this preset, remaps, cameras and (when given,
    as `-p robot:=`) robot."""
    exe = playfusion_bin()
    if not exe.exists():
        raise FileNotFoundError(f"{exe} is missing: build it with `cargo build --release` (after `source launch_scripts/env.sh`)")
    cmd = [str(exe), "config", "--json", *[a for c in cameras for a in ("--camera", c)]]
    cmd += ["--config", str(preset)] if preset else []
    cmd += ["--ros-args", "-r", f"__node:={node}"] + (["-p", f"robot:={robot}"] if robot else [])
    cmd += ["-r", f"__ns:={namespace}"] if namespace.strip("/") else []
    proc = subprocess.run(cmd, capture_output=True, text=True, env=dict(os.environ, RUST_LOG="error"), check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed: {proc.stderr.strip()}")
    return json.loads(proc.stdout)


class NodeTopics:
    def __init__(self, namespace="/", node="playfusion", robot="fr3", cameras=1):
        names = ("image",) if cameras == 1 else tuple(f"camera{i}" for i in range(cameras))
        c = resolved_config(namespace, node, robot, names)
        t = c["topics"]
        self.joint_states = t["joint_states"]
        self.camera = t["cameras"]["image"] if cameras == 1 else None
        self.instruction = t["instruction"]
        self.joint_command = t["joint_command"]
        self.gripper_command = t["gripper_command"]
        self.action_chunk = t["action_chunk"]
        self.status = t["status"]
        self.joint_trajectory = t["joint_trajectory"]
        self.diagnostics = t["diagnostics"]
        self.clock = t["clock"]
        self.node = c["node"]
