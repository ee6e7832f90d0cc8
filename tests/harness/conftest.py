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
        return subprocess.run([str(playfusion_bin), *args], cwd=ROOT, env=env, capture_output=True,
                              text=True, timeout=timeout)

    return _run
