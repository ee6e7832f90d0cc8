"""Language-annotated play in Franka Kitchen, recorded as a real robot's rosbag2 would be.

An episode chains 2-4 tasks in random order with play-like behaviour between and inside them:
wandering reaches, pauses, hesitations mid-motion, occasional aborted attempts, and varied approach
paths and speeds (a random via-point before each attempt, the experts' styles), so the same task is done
several distinct ways. Recorded as MCAP (play_bag.py, the `rosbags` library) on the topics and types a Franka gives
(`/camera/image_raw` sensor_msgs/Image rgb8 at 10 Hz, `/joint_states` at 50 Hz with Panda joint names,
the executed targets on `/playfusion/joint_command` and `/playfusion/gripper_command`, `/clock`).
Labelled in hindsight: a segment per task completed by its own attempt, from the attempt's start to
just after the completion, plus compound segments over two consecutive completed tasks."""

import json
import pathlib

import numpy as np
import yaml
from play_bag import PlayBag

from . import language
from .experts import EXPERTS, OPEN, Hand, Style
from .world import ARM_JOINTS, DEFAULT_MSAA, FINGER_JOINTS, TASKS, TICK_S, KitchenWorld

CAMERA_EVERY = 5  # ticks: 10 Hz
T0_NS = 1_700_000_000 * 10**9
WORKSPACE = (np.array([-0.62, 0.18, 1.95]), np.array([-0.15, 0.42, 2.35]))


class Recorder:
    """Writes one episode's topics to an MCAP bag (play_bag.py), one control tick at a time."""

    def __init__(self, path, t0_ns, image_size, compress=True):
        # zstd MCAP chunks, as `ros2 bag record --storage-preset-profile zstd_fast` writes: ~4x smaller
        self.bag = PlayBag(path, topics=("camera", "joint_states", "joint_command", "gripper_command", "clock"), zstd=compress)
        self.t0, self.ticks, self.image_size = t0_ns, 0, image_size

    def now_ns(self):
        return self.t0 + int(round(self.ticks * TICK_S * 1e9))

    def record(self, world, q_cmd, width_cmd):
        t, bag = self.now_ns(), self.bag
        bag.clock(t)
        bag.joint_state(t, ARM_JOINTS + FINGER_JOINTS, world.data.qpos[:9].copy(), world.data.qvel[:9].copy())
        bag.joint_command(t, q_cmd)
        bag.gripper_command(t, width_cmd)
        if self.ticks % CAMERA_EVERY == 0:
            bag.image(t, world.image(), frame_id="camera")
        self.ticks += 1

    def close(self):
        self.bag.close()


class Episode:
    """Runs behaviours on the world, recording every tick and the completions."""

    def __init__(self, world, recorder, rng):
        self.world, self.rec, self.rng = world, recorder, rng
        self.q, self.width = world.arm_q(), world.gripper_width()
        self.completions = []  # (task, time_s, attempt_start_s or None)
        self.attempt = None

    def time_s(self):
        return self.rec.ticks * TICK_S

    def run(self, motion, hesitate=False):
        pause_at = int(self.rng.integers(10, 60)) if hesitate else -1
        for k, (q, width) in enumerate(motion):
            self.step(q, width)
            if k == pause_at:
                for _ in range(int(self.rng.uniform(0.3, 0.8) / TICK_S)):
                    self.step(q, width)

    def step(self, q, width):
        self.q, self.width = np.asarray(q, float), float(width)
        self.world.command(self.q, self.width)
        self.rec.record(self.world, self.q, self.width)
        for task in self.world.tick():
            start = self.attempt[1] if self.attempt and self.attempt[0] == task else None
            self.completions.append((task, self.time_s(), start))

    def hand(self):
        return Hand(self.world, self.q, self.width)

    def pause(self, lo=0.2, hi=1.0):
        self.run(self.hand().wait(self.rng.uniform(lo, hi)))

    def wander(self):
        point = self.rng.uniform(*WORKSPACE)
        self.run(self.hand().to(point, width=self.rng.uniform(0.0, OPEN), duration_s=self.rng.uniform(1.0, 2.2)))

    def attempt_task(self, task, abort=False):
        self.attempt = (task, self.time_s())
        hand = self.hand()
        if self.rng.random() < 0.6:  # a via-point: a different approach path
            self.run(hand.to(self.rng.uniform(*WORKSPACE), width=OPEN, duration_s=self.rng.uniform(0.8, 1.6)))
        motion = EXPERTS[task](self.world, hand, Style(self.rng))
        if abort:
            stop = int(self.rng.uniform(0.2, 0.5) * 400)
            motion = (x for k, x in zip(range(stop), motion))
        self.run(motion, hesitate=self.rng.random() < 0.25)
        if abort:
            self.run(self.hand().grip(OPEN))
            self.run(self.hand().to(self.rng.uniform(*WORKSPACE), duration_s=1.2))
        self.attempt = None


def play_episode(world, recorder, rng, tasks=None):
    """One episode of play; returns the completions [(task, time_s, attempt_start_s)]."""
    ep = Episode(world, recorder, rng)
    ep.pause(0.2, 0.6)
    remaining = [t for t in TASKS if t not in world.done]
    order = list(rng.permutation(remaining))[: int(rng.integers(2, 5))] if tasks is None else list(tasks)
    for task in order:
        r = rng.random()
        if r < 0.3:
            ep.wander()
        elif r < 0.5:
            ep.pause()
        if rng.random() < 0.12:
            ep.attempt_task(task, abort=True)
        ep.attempt_task(task)
        if rng.random() < 0.4:
            ep.pause(0.1, 0.5)
    ep.pause(0.3, 0.6)
    return ep.completions


def annotate(bag, completions, end_s, rng):
    """Hindsight segments: one per task its own attempt completed, and compounds of consecutive ones."""
    own = [(task, start, t) for task, t, start in completions if start is not None]
    phrase = lambda task: language.TRAIN[task][rng.integers(len(language.TRAIN[task]))]
    segs = [
        {"bag": bag, "start": round(start, 3), "end": round(min(t + 0.3, end_s), 3), "instruction": phrase(task)} for task, start, t in own
    ]
    for (a, sa, _), (b, _, tb) in zip(own[:-1], own[1:]):
        segs.append(
            {
                "bag": bag,
                "start": round(sa, 3),
                "end": round(min(tb + 0.3, end_s), 3),
                "instruction": language.compound(phrase(a), phrase(b), rng),
            }
        )
    return segs


def generate_one(out, index, seed, image_size, compress=True, msaa=DEFAULT_MSAA):
    """Generates episode `index` (its own RNG stream, so any worker count gives the same data)."""
    rng = np.random.default_rng([seed, index])
    world = KitchenWorld(image_size=image_size, msaa=msaa)
    world.reset(rng)
    name = f"kitchen_{index:04d}"
    rec = Recorder(pathlib.Path(out) / name, T0_NS + index * 10**12, image_size, compress)
    try:
        completions = play_episode(world, rec, rng)
        end_s = (rec.ticks - 1) * TICK_S
    finally:
        rec.close()
        world.close()
    return {
        "bag": name,
        "duration_s": end_s,
        "completions": [{"task": t, "time_s": round(ts, 3), "attempt_start_s": s} for t, ts, s in completions],
        "segments": annotate(name, completions, end_s, rng),
    }


def write_sidecars(out, episodes, image_size, world=None):
    """annotations.yaml, completions.json, eval_instructions.yaml and the import config dataset.yaml."""
    out = pathlib.Path(out)
    segments = [s for e in episodes for s in e["segments"]]
    (out / "annotations.yaml").write_text(yaml.safe_dump({"segments": segments}, sort_keys=False))
    (out / "completions.json").write_text(json.dumps([{k: e[k] for k in ("bag", "duration_s", "completions")} for e in episodes], indent=1))
    rng = np.random.default_rng(0)
    single = [{"task": t, "instruction": p} for t in TASKS for p in language.HELD_OUT[t]]
    pairs = [(a, b) for a in TASKS for b in TASKS if a != b]
    sequence = [
        {
            "tasks": [a, b],
            "instruction": language.compound(language.HELD_OUT[a][rng.integers(3)], language.HELD_OUT[b][rng.integers(3)], rng),
        }
        for a, b in pairs
    ]
    (out / "eval_instructions.yaml").write_text(yaml.safe_dump({"single": single, "sequence": sequence}, sort_keys=False))
    config = {
        "bags": [e["bag"] for e in episodes],
        "annotations": "annotations.yaml",
        "cameras": {"front": {"topic": "/camera/image_raw", "height": image_size, "width": image_size}},
        "joint_states_topic": "/joint_states",
        "command_topic": "/playfusion/joint_command",
        "gripper_command_topic": "/playfusion/gripper_command",
        "arm_joint_names": ARM_JOINTS,
        "gripper_joint_names": FINGER_JOINTS,
        "dt_s": 0.1,
    }
    (out / "dataset.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    if world is not None:  # how the sim rendered this play: evaluate its policies with the same settings
        (out / "world.json").write_text(json.dumps(world, indent=1))
