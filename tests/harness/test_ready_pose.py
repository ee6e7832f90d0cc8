"""The ready pose between the steps of a compound instruction (control/ready_pose.rs), in closed loop:
the bundled policy and detector served by the node with the kitchen preset, the simulator as the
robot. When the detector moves the plan to the second step, the arm goes back to the preset's
`ready_pose.joints_rad` before the policy plans that step. Checked at the robot's side, on the joints
the simulator measured (its status file's arm trace): at the switch the arm is away from the pose,
within the preset's `timeout_s` after it every joint is within tolerance of it, and no target the
simulator applied broke a limit. With `ready_pose.retry_after_s`, a step not seen done in that long goes
back to the pose the same way and starts over, no more than `max_retries` times."""

import json
import pathlib

import node_process
import pytest
import yaml

ROOT = pathlib.Path(__file__).resolve().parents[2]
POLICY = ROOT / "config" / "policies" / "kitchen.safetensors"
DETECTOR = ROOT / "config" / "policies" / "kitchen.completion.safetensors"
CARD = ROOT / "config" / "policies" / "kitchen.json"
PRESET = ROOT / "config" / "node" / "kitchen_sim.yaml"


def ready_pose():
    return yaml.safe_load(PRESET.read_text())["/**"]["ros__parameters"]["ready_pose"]


def farthest(q, pose):
    return max(abs(a - b) for a, b in zip(q, pose))


def test_between_two_steps_the_arm_goes_to_the_ready_pose_before_the_next_is_planned(tmp_path):
    pose = ready_pose()
    assert pose["between_steps"], "the kitchen preset returns to the ready pose between steps"
    card = json.loads(CARD.read_text())
    first = card["completion_detector"]["guard_first_task"]
    items = [it for it in yaml.safe_load((ROOT / card["data"]["eval_instructions"]).read_text())["sequence"] if it["tasks"][0] == first]
    tried = []
    for i in range(3):  # the first step must be seen done for there to be a return: 5 of 6 with this detector
        e, sim, log = node_process.sequence_episode(
            POLICY, DETECTOR, items[i % len(items)], 7000 + i, tmp_path / f"episode_{i}", timeout_s=40
        )
        assert e["sim_counts"]["limit_violations"] == 0 and e["sim_counts"]["rejected_out_of_limits"] == 0, e["sim_counts"]
        tried.append((e["tasks"], e["completions_s"], e["step_switches"]))
        if e["step_switches"]:
            break
    else:
        pytest.fail(f"the detector never moved a plan to its second step: {tried}")
    switch = e["instruction_sim_time_s"] + e["step_switches"][0]["t_obs_s"]
    trace = [(t, q) for t, *q in sim["arm_trace"]]
    at_switch = min(trace, key=lambda p: abs(p[0] - switch))[1]
    assert farthest(at_switch, pose["joints_rad"]) > 3 * pose["tolerance_rad"], (
        f"at the switch the arm was already near the ready pose, so nothing was checked: {at_switch}"
    )
    after = [(t - switch, farthest(q, pose["joints_rad"])) for t, q in trace if switch <= t <= switch + pose["timeout_s"] + 1.0]
    closest = min(d for _, d in after)
    # The node decides on joint states it measured up to a tick earlier: a margin of 0.02 rad.
    assert closest <= pose["tolerance_rad"] + 0.02, f"the arm came no closer than {closest:.3f} rad to the ready pose: {after}"
    assert "at the ready pose" in log, log[-3000:]
    if pose.get("settle_s", 0) > 0:
        # Held there: from its first sample within tolerance the arm stays at the pose for most of settle_s.
        first = next(t for t, q in trace if t >= switch and farthest(q, pose["joints_rad"]) <= pose["tolerance_rad"])
        held = [farthest(q, pose["joints_rad"]) for t, q in trace if first <= t <= first + 0.8 * pose["settle_s"]]
        assert max(held) <= pose["tolerance_rad"] + 0.02, f"the arm left the pose before settle_s: {held}"
    if pose.get("gripper_width_m") is not None:
        # The hand opens to where play starts on the same way.
        widths = [w for t, w in sim["gripper_trace"] if switch <= t <= switch + pose["timeout_s"] + 1.0]
        assert max(widths) >= pose["gripper_width_m"] - 0.01, f"the gripper did not open on the way: {widths}"


def test_a_step_not_seen_done_in_time_goes_back_to_the_ready_pose_and_starts_over(tmp_path):
    pose = ready_pose()
    card = json.loads(CARD.read_text())
    item = yaml.safe_load((ROOT / card["data"]["eval_instructions"]).read_text())["sequence"][0]
    # 5 s is shorter than almost any step takes (a median of 8-9 s in the kitchen runs), so a retry comes.
    e, sim, log = node_process.sequence_episode(
        POLICY, DETECTOR, item, 7100, tmp_path / "episode", timeout_s=30,
        node_params=("ready_pose.retry_after_s=5", "ready_pose.max_retries=1"),
    )  # fmt: skip
    assert e["sim_counts"]["limit_violations"] == 0 and e["sim_counts"]["rejected_out_of_limits"] == 0, e["sim_counts"]
    retries = e["step_retries"]
    assert retries, f"no step was tried again in 30 s: {e['step_switches']}, {log[-3000:]}"
    assert len(retries) <= 2 and len({r["step"] for r in retries}) == len(retries), f"more than 1 retry of a step: {retries}"
    assert "not seen done in 5 s" in log and "again (1 of 1)" in log, log[-3000:]
    start = e["instruction_sim_time_s"] + retries[0]["t_obs_s"]
    trace = [(t, q) for t, *q in sim["arm_trace"]]
    at_retry = min(trace, key=lambda p: abs(p[0] - start))[1]
    assert farthest(at_retry, pose["joints_rad"]) > pose["tolerance_rad"], f"the arm had not left the ready pose: {at_retry}"
    after = [farthest(q, pose["joints_rad"]) for t, q in trace if start <= t <= start + pose["timeout_s"] + 1.0]
    assert min(after) <= pose["tolerance_rad"] + 0.02, f"the arm came no closer than {min(after):.3f} rad to the ready pose"
