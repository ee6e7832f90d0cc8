"""The workspace in closed loop. First: the bundled kitchen policy, served by the node with the kitchen preset,
asked to move the kettle, with the keep-out plane raised into the arm's path (z >= -0.05 m in the
arm's base frame; the kettle's segments of the play reach the TCP down to about -0.15 m). The
simulator's own audit of its body poses, at the robot's side, finds no elbow, flange or TCP below the
plane, the node reports WORKSPACE_LIMIT with the plane, and no joint limit is broken. Then a plane
that the measured start pose is already past: no stream starts, nothing is commanded."""

import json
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "tests" / "harness"))
import node_process  # noqa: E402

PLANE_Z = -0.05


def kettle(out, plane_z, timeout_s=20):
    return node_process.kitchen_eval(
        "--checkpoint",
        ROOT / "config" / "policies" / "kitchen.safetensors",
        "--instructions",
        ROOT / "tests" / "data" / "kitchen_play" / "eval_instructions.yaml",
        "--tasks",
        "kettle",
        "--episodes",
        1,
        "--seed",
        5000,
        "--timeout-s",
        timeout_s,
        "--node-param",
        f"workspace.keep_out_planes=[0, 0, 1, {plane_z}]",
        "--image-size",
        32,
        "--out",
        out,
    )


def test_the_arm_stops_above_a_raised_plane_by_the_simulators_own_audit(tmp_path):
    out = tmp_path / "eval"
    proc = kettle(out, PLANE_Z)
    assert proc.returncode == 0, proc.stderr[-3000:]
    ep = json.loads((out / "results.json").read_text())["episodes"][0]
    print(
        f"lowest elbow/flange/TCP point {ep['lowest_link_z_m']:.3f} m (plane {PLANE_Z} m); states {ep['node_states']};"
        f" {ep['workspace_error']}; completed {ep['completed']}"
    )
    assert ep["lowest_link_z_m"] is not None and ep["lowest_link_z_m"] >= PLANE_Z, ep["lowest_link_z_m"]
    assert "WORKSPACE_LIMIT" in ep["node_states"], ep["node_states"]
    assert "keep-out plane 0" in (ep["workspace_error"] or ""), ep["workspace_error"]
    assert ep["sim_counts"]["limit_violations"] == 0 and ep["sim_counts"]["rejected_out_of_limits"] == 0


def test_no_stream_starts_from_a_pose_already_past_a_plane(tmp_path):
    out = tmp_path / "eval"
    proc = kettle(out, 1.5, timeout_s=8)  # 1.5 m above the base: past the arm's reach
    assert proc.returncode == 0, proc.stderr[-3000:]
    ep = json.loads((out / "results.json").read_text())["episodes"][0]
    assert "WORKSPACE_LIMIT" in ep["node_states"] and "RUNNING" not in ep["node_states"], ep["node_states"]
    assert "no command stream is started" in (ep["workspace_error"] or ""), ep["workspace_error"]
    assert ep["sim_counts"]["commands"] == 0 and not ep["completed"], ep["sim_counts"]
