"""The Franka Kitchen play world (tests/harness/kitchen/): every scripted expert succeeds on randomised resets; generated
play is a readable rosbag2 whose annotations match the completions the simulator reported; the simulator
node answers a command stream and rejects bad commands; and the closed-loop evaluation runs through ROS
2 with the scripted experts and with the policy node."""

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import node_process
import numpy as np
import pytest
import rclpy
import yaml
from kitchen import language
from kitchen.experts import EXPERTS, Hand, Style
from kitchen.world import ARM_JOINTS, FINGER_JOINTS, TASKS, KitchenWorld
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

HARNESS = pathlib.Path(__file__).resolve().parent


@pytest.mark.parametrize("task", TASKS)
def test_each_expert_succeeds_on_randomised_resets(task):
    world = KitchenWorld(render=False)
    ok = 0
    for i in range(4):
        rng = np.random.default_rng([99, i])
        world.reset(rng)
        done = []
        for q, width in EXPERTS[task](world, Hand(world), Style(rng)):
            world.command(q, width)
            done += world.tick()
        ok += task in done
    world.close()
    assert ok == 4, f"{task}: {ok}/4"


def test_held_out_phrases_are_never_training_phrases():
    assert language.check_disjoint() == []
    assert all(len(v) >= 10 for v in language.TRAIN.values()) and set(language.TRAIN) == set(TASKS)
    validation = yaml.safe_load((HARNESS / "kitchen" / "validation_instructions.yaml").read_text())["single"]
    train = {p for v in language.TRAIN.values() for p in v}
    held_out = {p for v in language.HELD_OUT.values() for p in v}
    assert {it["task"] for it in validation} == set(TASKS)
    assert not [it["instruction"] for it in validation if it["instruction"] in train | held_out]


BUNDLE = HARNESS.parents[1] / "tests" / "data" / "kitchen_play"
BUNDLE_COMMAND = "python -m kitchen generate --episodes 8 --image-size 32 --seed 0 --msaa 8 --out ../data/kitchen_play"


@pytest.fixture(scope="module")
def play():
    """The bundled play data: what `BUNDLE_COMMAND` (run in tests/harness) writes."""
    return BUNDLE


def recorded(bag_dir):
    """(topic, stamp, message type, CDR bytes) of every message of a rosbag2 folder, in log order."""
    from rosbags.rosbag2 import Reader

    with Reader(bag_dir) as r:
        return [(c.topic, t, c.msgtype, bytes(raw)) for c, t, raw in r.messages()]


def differences(fresh, bundled, tolerance=1e-6):
    """What differs between two recordings beyond `tolerance` in any float field: the same topics and
    stamps in the same order, images byte for byte. (The physics' last bits depend on the CPU: the same
    episode on two x86 machines differed by up to 1e-8 rad in joint positions and 2e-7 rad/s in
    velocities, with every image identical.)"""
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    if [m[:3] for m in fresh] != [m[:3] for m in bundled]:
        return ["the topics, stamps or message types differ"]
    found = []
    for (topic, stamp, kind, a), (_, _, _, b) in zip(fresh, bundled):
        if a == b:
            continue
        ma, mb = store.deserialize_cdr(a, kind), store.deserialize_cdr(b, kind)
        fields = [f for f in ("data", "position", "velocity", "effort") if hasattr(ma, f)]
        if topic.endswith("image_raw") or not fields:
            found.append(f"{topic} at {stamp}: bytes differ")
        for f in fields:
            worst = float(np.abs(np.asarray(getattr(ma, f), float) - np.asarray(getattr(mb, f), float)).max(initial=0.0))
            if worst > tolerance:
                found.append(f"{topic}.{f} at {stamp}: {worst:.2e} apart")
    return found


def test_the_bundled_play_is_what_the_generator_writes(tmp_path):
    # Its shortest episode, generated again: the bundled bag's messages (images byte for byte, joint values
    # to 1e-6) and the same segments.
    code = (
        f"import json, sys; from kitchen.play import generate_one; json.dump(generate_one({str(tmp_path)!r}, 5, 0, 32, msaa=8), sys.stdout)"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=HARNESS, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    episode = json.loads(proc.stdout)
    fresh, bundled = tmp_path / "kitchen_0005" / "kitchen_0005.mcap", BUNDLE / "kitchen_0005" / "kitchen_0005.mcap"
    # Never `read_bytes() ==` here: on a mismatch pytest's diff of two 340 kB byte strings runs for hours.
    changed = differences(recorded(fresh.parent), recorded(bundled.parent))
    assert not changed, f"the generator changed ({changed[:5]}): regenerate the bundle with `{BUNDLE_COMMAND}` in tests/harness"
    segments = yaml.safe_load((BUNDLE / "annotations.yaml").read_text())["segments"]
    assert episode["segments"] == [x for x in segments if x["bag"] == "kitchen_0005"]


def test_generated_play_reads_back_with_matching_annotations(run, play, tmp_path):
    completions = json.loads((play / "completions.json").read_text())
    bags = [str(play / e["bag"]) for e in completions]
    proc = run("dataset", "inspect", "--json", "--annotations", str(play / "annotations.yaml"), *bags)
    assert proc.returncode == 0, proc.stderr
    for report, ep in zip(json.loads(proc.stdout), completions):
        topics = {t["name"]: t for t in report["topics"]}
        assert set(topics) == {"/camera/image_raw", "/joint_states", "/playfusion/joint_command", "/playfusion/gripper_command", "/clock"}
        assert topics["/joint_states"]["detail"] == ",".join(ARM_JOINTS + FINGER_JOINTS)
        assert abs(topics["/joint_states"]["rate_hz"] - 50) < 0.5 and abs(topics["/camera/image_raw"]["rate_hz"] - 10) < 0.2
        assert topics["/camera/image_raw"]["detail"] == "32x32 rgb8" and topics["/playfusion/joint_command"]["detail"] == "7 values"
        assert all(t["undecodable"] == 0 for t in report["topics"])
        assert abs(report["duration_s"] - ep["duration_s"]) < 0.05
    segments = yaml.safe_load((play / "annotations.yaml").read_text())["segments"]
    train_phrases = {p for v in language.TRAIN.values() for p in v}
    held_out = {p for v in language.HELD_OUT.values() for p in v}
    for ep in completions:
        own = [c for c in ep["completions"] if c["attempt_start_s"] is not None]
        assert len(own) >= 1, ep
        segs = [s for s in segments if s["bag"] == ep["bag"]]
        singles = [s for s in segs if s["instruction"] in train_phrases]
        assert len(singles) == len(own) and len(segs) == 2 * len(own) - 1
        for c, s in zip(own, singles):
            assert s["instruction"] in language.TRAIN[c["task"]]
            assert s["start"] == pytest.approx(c["attempt_start_s"], abs=1e-3)
            assert s["end"] == pytest.approx(min(c["time_s"] + 0.3, ep["duration_s"]), abs=1e-3)
    assert not any(h in s["instruction"] for s in segments for h in held_out)
    evals = yaml.safe_load((play / "eval_instructions.yaml").read_text())
    assert {e["task"] for e in evals["single"]} == set(TASKS) and all(e["instruction"] in held_out for e in evals["single"])
    assert len(evals["sequence"]) == len(TASKS) * (len(TASKS) - 1)
    proc = run("dataset", "import", "--config", str(play / "dataset.yaml"), "--out", str(tmp_path / "cache"), "--json")
    assert proc.returncode == 0, proc.stderr
    assert sum(e["segments"] for e in json.loads(proc.stdout)) == len(segments)


@pytest.fixture(params=[[]], ids=["free-running"])
def sim(request, tmp_path):
    domain = node_process.fresh_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    status = tmp_path / "status.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "kitchen", "sim", "--image-size", "24", "--seed", "3", "--status-json", str(status), *request.param],
        cwd=HARNESS,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    rclpy.init()
    node = rclpy.create_node("sim_test")
    yield node, proc, status
    node.destroy_node()
    rclpy.shutdown()
    if proc.poll() is None:
        proc.terminate()
        proc.wait(timeout=15)


def test_sim_node_tracks_commands_and_rejects_bad_ones(sim):
    node, proc, status_file = sim
    states, statuses = [], []
    node.create_subscription(JointState, "/joint_states", lambda m: states.append(m), 10)
    node.create_subscription(String, "/kitchen/status", lambda m: statuses.append(json.loads(m.data)), 10)
    pub = node.create_publisher(Float64MultiArray, "/playfusion/joint_command", 10)
    spin = lambda s: [rclpy.spin_once(node, timeout_sec=0.02) for _ in range(int(s / 0.02))]
    deadline = time.monotonic() + 60
    while not states and time.monotonic() < deadline:
        spin(0.2)
    assert states, "the sim publishes joint states"
    assert list(states[-1].name) == ARM_JOINTS + FINGER_JOINTS
    q0 = np.array(states[-1].position[:7])
    target = q0.copy()
    target[0] += 0.2
    for k in range(50):  # a 1 s ramp at 50 Hz
        pub.publish(Float64MultiArray(data=list(q0 + (target - q0) * (k + 1) / 50)))
        spin(0.02)
    spin(1.0)
    moved = np.array(states[-1].position[:7])
    assert abs(moved[0] - target[0]) < 0.03, (moved, target)
    bad = [list(target[:6]), list(target) + [0.0], [float("nan")] + list(target[1:]), [5.0] + list(target[1:])]
    for b in bad:
        pub.publish(Float64MultiArray(data=b))
        spin(0.1)
    spin(1.5)
    counts = statuses[-1]["counts"]
    assert counts["rejected_wrong_length"] == 2 and counts["rejected_not_finite"] == 1 and counts["rejected_out_of_limits"] == 1, counts
    held = np.array(states[-1].position[:7])
    assert np.abs(held - moved).max() < 0.02, "the arm held its last good target"
    assert proc.poll() is None


@pytest.mark.parametrize("sim", [["--lockstep"]], ids=["lockstep"], indirect=True)
def test_lockstep_applies_a_late_command_in_its_place_instead_of_skipping_it(sim):
    """A smooth 2 s move of joint 1 (0.4 rad, at most 0.63 rad/s), one command per /clock tick, except
    that once, mid-move, two commands arrive in one tick and none in the next, as when a stream starts a
    tick late. Skipping one would jump the arm by two steps (an acceleration of about 30 rad/s^2 against
    the Panda's 15); applied in order, the robot-side audit finds no limit broken."""
    from rosgraph_msgs.msg import Clock

    node, proc, status_file = sim
    states, clocks = [], []
    node.create_subscription(JointState, "/joint_states", lambda m: states.append(m), 10)
    node.create_subscription(Clock, "/clock", lambda m: clocks.append(m), 10)
    pub = node.create_publisher(Float64MultiArray, "/playfusion/joint_command", 10)
    deadline = time.monotonic() + 60
    while not states and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    assert states, "the sim publishes joint states"
    q0 = np.array(states[-1].position[:7])
    n = 100
    move = [q0 + np.eye(7)[0] * 0.2 * (1 - np.cos(np.pi * k / n)) for k in range(n + 1)]
    per_tick = iter([1] * (n // 2) + [2, 0] + [1] * (n // 2 - 1))  # commands to send on each new /clock
    sent, seen = 0, len(clocks)
    while sent <= n and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        if len(clocks) > seen:
            seen = len(clocks)
            for _ in range(next(per_tick)):
                pub.publish(Float64MultiArray(data=list(move[sent])))
                sent += 1
    assert sent == n + 1, "every command was sent"
    while len(clocks) < seen + 5 and time.monotonic() < deadline:  # the sim takes the last ones
        rclpy.spin_once(node, timeout_sec=0.05)
    proc.send_signal(signal.SIGINT)
    proc.wait(timeout=30)
    counts = json.loads(status_file.read_text())["counts"]
    assert counts["commands"] == n + 1 and counts["superseded_commands"] == 0, counts
    assert counts["limit_violations"] == 0 and counts["limit_ratio_max"] < 1.0, counts


def test_eval_with_the_scripted_experts_through_ros(play, tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(node_process.fresh_domain()))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "kitchen",
            "eval",
            "--policy",
            "expert",
            "--instructions",
            str(play / "eval_instructions.yaml"),
            "--episodes",
            "2",
            "--out",
            str(tmp_path / "eval"),
            "--image-size",
            "24",
        ],
        cwd=HARNESS,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    r = json.loads((tmp_path / "eval" / "results.json").read_text())
    assert r["summary"]["successes"] == 2 and [e["tasks"] for e in r["episodes"]] == [["microwave"], ["kettle"]]
    assert "| microwave | 1 | 100 % |" in (tmp_path / "eval" / "results.md").read_text()


def test_eval_drives_the_policy_node_in_closed_loop(kitchen_policy, play, tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID=str(node_process.fresh_domain()))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "kitchen",
            "eval",
            "--checkpoint",
            str(kitchen_policy.trained),
            "--instructions",
            str(play / "eval_instructions.yaml"),
            "--episodes",
            "1",
            "--out",
            str(tmp_path / "eval"),
            "--image-size",
            "32",
            "--msaa",
            "8",
            "--timeout-s",
            "5",
        ],
        cwd=HARNESS,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    r = json.loads((tmp_path / "eval" / "results.json").read_text())
    assert r["summary"]["episodes"] == 1
    counts = json.loads((tmp_path / "eval" / "sim_000.json").read_text())["counts"]
    assert counts["commands"] > 50, f"the node's command stream reached the sim: {counts}"
    assert counts["rejected_out_of_limits"] == 0 and counts["rejected_not_finite"] == 0


def test_sequence_outcome_counts_unasked_tasks_and_steps_in_a_row():
    from kitchen.evaluate import sequence_outcome

    asked = ["microwave", "kettle", "light switch"]
    clean = sequence_outcome(asked, ["microwave", "kettle", "light switch"])
    assert clean == {"strict_success": True, "unasked_tasks": [], "steps_in_a_row": 3}
    detour = sequence_outcome(asked, ["microwave", "bottom burner", "kettle", "light switch"])
    assert detour["strict_success"] is False and detour["unasked_tasks"] == ["bottom burner"] and detour["steps_in_a_row"] == 3
    after = sequence_outcome(asked, ["microwave", "kettle", "light switch", "top burner"])
    assert after["strict_success"] is True and after["unasked_tasks"] == ["top burner"]
    assert sequence_outcome(asked, ["kettle", "microwave"])["steps_in_a_row"] == 0
    assert sequence_outcome(asked, ["microwave", "light switch", "kettle"])["steps_in_a_row"] == 1
    assert sequence_outcome(["microwave"], [])["strict_success"] is False


def test_a_refused_instruction_is_summarised_as_a_refusal():
    from kitchen.evaluate import markdown, summarise

    base = {"other_tasks": [], "language_code": None, "time_to_success_s": None, "completed": []}
    refused = dict(base, tasks=[], success=True, refused=True, strict_success=False, steps_in_a_row=0)
    ran = dict(base, tasks=[], success=False, refused=False, completed=["microwave"], other_tasks=["microwave"], language_code=3)
    s = summarise([refused, ran], "refuse")
    assert (s["successes"], s["refusals"], s["unasked_task_episodes"]) == (1, 1, 1)
    assert s["per_task"][0]["task"] == "(to refuse)" and "refused by the node: 1/2" in markdown(s, "test")
