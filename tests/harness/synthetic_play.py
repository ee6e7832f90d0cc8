"""Small language-annotated play recordings for the trainer's tests and the import benchmark, where the
Franka Kitchen play (tests/harness/kitchen/) would cost minutes to render and has Panda joints only: an FR3-shaped arm wanders, pauses and performs reaching tasks in
random order; each task's joint targets depend on its instruction, so a policy must read the language.
Written as real rosbag2 MCAP bags (play_bag.py), on the topics a Franka gives:
camera `sensor_msgs/Image` (10 Hz, a rendering of the arm's pose), `/joint_states` (50 Hz, the arm
tracking its command with a lag), the command stream `std_msgs/Float64MultiArray` and the gripper
command `std_msgs/Float64` (50 Hz). Hindsight annotations (one segment per completed task) and an import
config are written beside them.

    python tests/harness/synthetic_play.py --episodes 8 --out DIR [--image-size 16] [--seed 0]
"""

import argparse
import pathlib

import numpy as np
import yaml
from play_bag import PlayBag

ARM = [f"fr3_joint{i}" for i in range(1, 8)]
FINGERS = ["fr3_finger_joint1", "fr3_finger_joint2"]
HOME = np.array([0.0, -0.4, 0.0, -2.0, 0.0, 1.6, 0.8])
# Task -> (arm joint target, gripper width target, instructions).
TASKS = {
    "left": (np.array([0.9, 0.1, 0.2, -1.6, 0.0, 1.8, 0.8]), 0.08, ["reach to the left", "move the arm over to the left side"]),
    "right": (np.array([-0.9, 0.1, -0.2, -1.6, 0.0, 1.8, 0.8]), 0.08, ["reach to the right", "swing the arm to the right"]),
    "up": (np.array([0.0, -0.9, 0.0, -1.0, 0.0, 1.0, 0.8]), 0.0, ["raise the arm and close the gripper", "lift up with the gripper shut"]),
}
CONTROL_HZ, CAMERA_HZ, LAG_S = 50, 10, 0.06


def _min_jerk(a, b, n):
    s = np.linspace(0.0, 1.0, n)[:, None]
    return a + (b - a) * (10 * s**3 - 15 * s**4 + 6 * s**5)


def episode_plan(rng):
    """Command samples at 50 Hz ([T, 8]) and completed-task segments [(start_s, end_s, task)]."""
    q = HOME + rng.normal(0, 0.05, 7)
    grip = 0.04
    rows, segments = [], []

    def move(target_q, target_g, duration_s):
        nonlocal q, grip
        n = max(2, int(duration_s * CONTROL_HZ))
        path = _min_jerk(np.append(q, grip), np.append(target_q, target_g), n)
        rows.extend(path)
        q, grip = target_q.copy(), target_g

    def pause(duration_s):
        rows.extend([np.append(q, grip)] * max(1, int(duration_s * CONTROL_HZ)))

    pause(rng.uniform(0.3, 0.8))
    for task in rng.permutation(list(TASKS))[: rng.integers(2, 4)]:
        if rng.random() < 0.5:  # a wandering reach between tasks: play, not annotated
            move(HOME + rng.normal(0, 0.25, 7), rng.uniform(0.0, 0.08), rng.uniform(0.8, 1.5))
            pause(rng.uniform(0.1, 0.5))
        target, width, _ = TASKS[task]
        start = len(rows) / CONTROL_HZ
        move(target + rng.normal(0, 0.03, 7), width, rng.uniform(1.8, 2.2))
        pause(rng.uniform(0.3, 0.6))
        segments.append((start, len(rows) / CONTROL_HZ - 0.2, task))
    return np.array(rows), segments


def render(q, size):
    """A frame showing the arm's pose: a bright square placed by joints 1 and 2, its colour by the gripper."""
    img = np.full((size, size, 3), 40, dtype=np.uint8)
    cx = int(np.clip((q[0] + 1.2) / 2.4 * (size - 1), 0, size - 1))
    cy = int(np.clip((q[1] + 1.2) / 1.6 * (size - 1), 0, size - 1))
    r = max(1, size // 8)
    img[max(0, cy - r) : cy + r + 1, max(0, cx - r) : cx + r + 1] = (230, int(q[7] / 0.08 * 255), 60)
    return img


def write_episode(path, commands, size, t0_ns):
    state = commands[0].copy()
    alpha = 1.0 - np.exp(-1.0 / (CONTROL_HZ * LAG_S))
    with PlayBag(path, topics=("camera", "joint_states", "joint_command", "gripper_command")) as bag:
        for k, c in enumerate(commands):
            t = t0_ns + k * (10**9 // CONTROL_HZ)
            state = state + alpha * (c - state)
            bag.joint_state(t, ARM + FINGERS, np.append(state[:7], [state[7] / 2] * 2))
            bag.joint_command(t, c[:7])
            bag.gripper_command(t, c[7])
            if k % (CONTROL_HZ // CAMERA_HZ) == 0:
                bag.image(t, render(state, size))


def generate(out, episodes, image_size=16, seed=0):
    """Writes `episodes` bags, annotations.yaml and dataset.yaml under `out`; returns the config path."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    segments, bags = [], []
    for e in range(episodes):
        name = f"play_{e:03d}"
        commands, tasks = episode_plan(rng)
        write_episode(out / name, commands, image_size, 1_700_000_000 * 10**9 + e * 10**12)
        bags.append(name)
        for start, end, task in tasks:
            phrases = TASKS[task][2]
            segments.append(
                {"bag": name, "start": round(start, 3), "end": round(end, 3), "instruction": phrases[rng.integers(len(phrases))]}
            )
    (out / "annotations.yaml").write_text(yaml.safe_dump({"segments": segments}, sort_keys=False))
    config = {
        "bags": bags,
        "annotations": "annotations.yaml",
        "cameras": {"front": {"topic": "/camera/image_raw", "height": image_size, "width": image_size}},
        "joint_states_topic": "/joint_states",
        "command_topic": "/playfusion/joint_command",
        "gripper_command_topic": "/playfusion/gripper_command",
        "arm_joint_names": ARM,
        "gripper_joint_names": FINGERS,
        "dt_s": 0.1,
    }
    path = out / "dataset.yaml"
    path.write_text(yaml.safe_dump(config, sort_keys=False))
    return path


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=8)
    ap.add_argument("--out", required=True)
    ap.add_argument("--image-size", type=int, default=16)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    print(generate(args.out, args.episodes, args.image_size, args.seed))


if __name__ == "__main__":
    main()
