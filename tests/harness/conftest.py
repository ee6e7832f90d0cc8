"""Fixtures for the Python side of the test suite: the built `playfusion` binary and the repo root.

launch_scripts/test.sh builds the binary (cargo build --release) and sources launch_scripts/env.sh
before pytest runs, so the generated playfusion_msgs classes and the venv's packages are importable.
"""

import os
import pathlib
import subprocess

# Load order matters: importing mujoco (the kitchen tests) before triton (pulled in by torch through
# diffusers, the scheduler tests) segfaults inside triton's extension import; triton first is fine.
# Measured here with `python -c "import mujoco; import triton"` (crash) against the reverse (works).
try:
    import triton  # noqa: F401
except ImportError:
    pass

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def root() -> pathlib.Path:
    return ROOT


@pytest.fixture(scope="session")
def playfusion_bin() -> pathlib.Path:
    exe = ROOT / "target" / "release" / "playfusion"
    if not exe.exists():
        pytest.fail(f"{exe} is missing: run `cargo build --release` (launch_scripts/test.sh does)")
    return exe


@pytest.fixture(scope="session")
def run(playfusion_bin):
    """Runs the CLI; returns the CompletedProcess (never raises on a non-zero exit)."""

    def _run(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
        env = dict(os.environ)
        env.pop("LD_LIBRARY_PATH", None)  # the binary finds libtorch through its rpath
        return subprocess.run([str(playfusion_bin), *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)

    return _run


BUNDLE = ROOT / "tests" / "data" / "kitchen_play"


@pytest.fixture(scope="session")
def kitchen_policy(run, tmp_path_factory):
    """The demo policy, trained once per session exactly as `launch_scripts/demo.sh` trains it
    (config/train/demo.yaml) on the bundled Franka Kitchen play, with the bundle imported afresh.
    Its run folder holds the untrained weights too (checkpoints/step_0000000)."""
    import json
    import types

    import yaml

    reuse = os.environ.get("PLAYFUSION_TEST_POLICY_RUN")  # developers: a finished run of this config, to skip training
    if reuse:
        run_dir = pathlib.Path(reuse)
        cfg = yaml.safe_load((run_dir / "train_config.yaml").read_text())
        return types.SimpleNamespace(
            cache=run_dir / cfg["dataset"],
            run_dir=run_dir,
            summary=json.loads((run_dir / "summary.json").read_text()),
            config=cfg,
            trained=run_dir / "checkpoints" / "last.safetensors",
            untrained=run_dir / "checkpoints" / "step_0000000.safetensors",
        )
    out = tmp_path_factory.mktemp("kitchen_policy")
    proc = run("dataset", "import", "--config", str(BUNDLE / "dataset.yaml"), "--out", str(out / "cache"))
    assert proc.returncode == 0, proc.stderr
    cfg = yaml.safe_load((ROOT / "config" / "train" / "demo.yaml").read_text())
    cfg.update(model=str(ROOT / "config" / "model" / "kitchen_demo.yaml"), dataset=str(out / "cache"), out_dir=str(out / "run"))
    (out / "train.yaml").write_text(yaml.safe_dump(cfg))
    proc = run("train", "--config", str(out / "train.yaml"), "--json", timeout=1200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    summary = json.loads(proc.stdout[proc.stdout.index("{") :])
    ckpt = out / "run" / "checkpoints"
    return types.SimpleNamespace(
        cache=out / "cache",
        run_dir=out / "run",
        summary=summary,
        config=cfg,
        trained=ckpt / "last.safetensors",
        untrained=ckpt / "step_0000000.safetensors",
    )


@pytest.fixture
def ros_domain() -> int:
    """A ROS domain of this test's own (node_process.fresh_domain), also this process's ROS_DOMAIN_ID."""
    import node_process

    return node_process.fresh_domain()
