"""The policy node as its own process, the one way the harness, the demos and the benchmarks start and
stop it: `launch_scripts/serve.sh CHECKPOINT PRESET [serve options] [--ros-args ...]`, as a user starts it,
on a chosen ROS domain, logging to a file."""

import itertools
import json
import os
import pathlib
import signal
import subprocess
import time

import yaml

ROOT = pathlib.Path(__file__).resolve().parents[2]
SERVE = ROOT / "launch_scripts" / "serve.sh"
DEFAULT_PRESET = ROOT / "config" / "node" / "franka_fr3.yaml"
RUST_LOG = os.environ.get("PF_TEST_RUST_LOG", "info,rustdds=warn,ros2_client=warn")


_ISSUED = itertools.count()


def fresh_domain() -> int:
    """A ROS domain id (1-230) no earlier call in this process returned, from a start that differs between
    processes, also set as this process's ROS_DOMAIN_ID (for the rclpy contexts a test creates next):
    one per node under test, so a node left over from another test is never on the new one's domain."""
    domain = 1 + (os.getpid() * 37 + next(_ISSUED)) % 230
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    return domain


def kitchen_eval(*args, timeout=900) -> subprocess.CompletedProcess:
    """`python -m kitchen eval ARGS` from the harness folder on a fresh ROS domain (never raises on exit)."""
    import sys

    env = dict(os.environ, ROS_DOMAIN_ID=str(fresh_domain()))
    harness = pathlib.Path(__file__).resolve().parent
    cmd = [sys.executable, "-m", "kitchen", "eval", *map(str, args)]
    return subprocess.run(cmd, cwd=harness, env=env, capture_output=True, text=True, timeout=timeout)


def guard_eval(checkpoint, instructions, task, out, timeout_s=30):
    """The closed-loop guard: 3 seeded episodes (seed 5000) of one task from `instructions`' held-out
    phrases, served by the node with the kitchen sim as the robot. Returns results.json's content, or
    raises with the eval's stderr when it did not finish."""
    proc = kitchen_eval(
        "--checkpoint", checkpoint, "--instructions", instructions, "--tasks", task, "--episodes", 3, "--seed", 5000,
        "--timeout-s", timeout_s, "--image-size", 32, "--out", out,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads((pathlib.Path(out) / "results.json").read_text())


def sequence_episode(checkpoint, detector, item, seed, out, timeout_s=60, node_params=()):
    """One seeded closed-loop episode of one compound instruction (`item`: its `instruction` and
    `tasks`), served with the completion detector and the kitchen preset (`node_params`: NAME=VALUE
    over it). Returns (the episode's results.json entry, the simulator's status file, the node's log),
    or raises with the eval's stderr when it did not finish."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    instructions = out / "sequence.yaml"
    instructions.write_text(yaml.safe_dump({"sequence": [item]}))
    proc = kitchen_eval(
        "--checkpoint", checkpoint, "--completion-detector", detector, "--instructions", instructions, "--mode", "sequence",
        "--episodes", 1, "--seed", seed, "--timeout-s", timeout_s, "--image-size", 32, "--out", out / "eval",
        *[a for p in node_params for a in ("--node-param", p)],
        timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    episode = json.loads((out / "eval" / "results.json").read_text())["episodes"][0]
    return episode, json.loads((out / "eval" / "sim_000.json").read_text()), (out / "eval" / "node_000.log").read_text()


def start_node(checkpoint, preset=DEFAULT_PRESET, *serve_args, ros_args=(), domain=None, log=None, rust_log=RUST_LOG, env_extra=None):
    """Starts the node; returns its Popen. `serve_args` are `serve` options (`--run-for-s 5`,
    `--completion-detector FILE`, ...), `ros_args` what follows `--ros-args`. With `log` (an open file)
    its output goes there, else nowhere; without `domain` it inherits ROS_DOMAIN_ID."""
    env = dict(os.environ, RUST_LOG=rust_log, **(env_extra or {}))
    if domain is not None:
        env["ROS_DOMAIN_ID"] = str(domain)
    env.pop("LD_LIBRARY_PATH", None)  # the binary finds libtorch through its rpath; the venv's ROS libraries must not shadow it
    cmd = ["bash", str(SERVE), str(checkpoint), str(preset), *map(str, serve_args)]
    cmd += ["--ros-args", *map(str, ros_args)] if ros_args else []
    out = log if log is not None else subprocess.DEVNULL
    return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=out, stderr=subprocess.STDOUT)


def stop_node(proc, sig=signal.SIGINT, timeout=15):
    """Sends `sig` (SIGINT: Ctrl-C) unless it has exited; kills it after `timeout` s. Returns (exit code,
    seconds it took to exit)."""
    t0 = time.monotonic()
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode, time.monotonic() - t0


def close_event_polls(pid):
    """Kills a process's middleware the way a broken one dies: gdb closes its epoll descriptors (RustDDS's
    event loop and discovery each poll one), so both loops end on EBADF at their next poll."""
    fds = [f for f in os.listdir(f"/proc/{pid}/fd") if _link(f"/proc/{pid}/fd/{f}") == "anon_inode:[eventpoll]"]
    assert fds, f"process {pid} has no epoll descriptor"
    closes = [a for fd in fds for a in ("-ex", f"call (int)close({fd})")]
    done = subprocess.run(["gdb", "-p", str(pid), "-batch", "-nx", *closes], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, f"gdb (launch_scripts/bootstrap.sh installs it): {done.stderr[-2000:]}"


def _link(path):
    try:
        return os.readlink(path)
    except OSError:
        return None
