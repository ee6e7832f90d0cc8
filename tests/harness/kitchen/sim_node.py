"""The Franka Kitchen simulator as a ROS 2 robot (rclpy): publishes `/joint_states` (50 Hz, Panda joint
names), `/camera/image_raw` (sensor_msgs/Image rgb8, 10 Hz) and `/clock` (sim time), takes the policy
node's control-rate stream (`/playfusion/joint_command` std_msgs/Float64MultiArray of 7 arm targets,
`/playfusion/gripper_command` std_msgs/Float64 width) or, while no stream runs, the first point of a
trajectory_msgs/JointTrajectory on `/panda_arm_controller/joint_trajectory`, and tracks the targets with
the model's joint position actuators. Task completions are logged and published on
`/kitchen/task_completed` (std_msgs/String); counters on `/kitchen/status` (std_msgs/String, JSON).
A command with the wrong length, NaN or outside the Panda's limits is rejected and counted, and the arm
holds its last good target.

One thread does everything: each tick publishes its state, runs the rclpy callbacks, and steps the
physics. `--real-time-factor` caps its speed (0: none). With `--lockstep`, while a command stream runs,
each tick waits (at most 0.2 s) for a command not yet applied, and applies the commands in the order
they came, one a tick. So the node, which ticks on `/clock` under use_sim_time, commands every tick
however fast or slow the machine is; a command that arrives a tick late (the first of a stream can)
still runs in its place instead of being skipped, which would jump the arm by two steps; and the
policy's inference takes sim time in proportion to the real-time factor reached (reported by the
evaluation).

With `drive_expert`, an expert driver inside the process answers instructions itself: it maps a known
phrase to its task, runs the scripted expert and publishes one target per tick on the command topic, so
they travel the same ROS path as a policy's (the evaluation's stand-in policy, and a test of this node).
`--video FILE.gif` records a separate 256 px video camera at 10 Hz of sim time."""

import json
import signal
import time
from collections import deque

import numpy as np
import rclpy
from node_topics import NodeTopics
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64, Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory

from . import language
from .experts import EXPERTS, Hand, Style
from .world import ARM_JOINTS, FINGER_JOINTS, PANDA_POS, TICK_S, KitchenWorld

CAMERA_EVERY = 5
TOPICS = NodeTopics(robot="panda")  # the policy node at its default name and namespace
VIDEO_EVERY = 5  # ticks: the video camera at 10 Hz of sim time
ARM_TRACE_EVERY = 10  # ticks: the measured arm joints in the status file at 5 Hz of sim time
PENDING_MAX = 4  # lockstep: arm commands waiting to be applied, one a tick (at most 80 ms of sim time late)
STREAM_GAP_S = 0.5  # wall seconds without a command after which no command stream is running
# The Panda's velocity, acceleration and jerk limits, as in src/control/limits.rs (ArmLimits::panda).
PANDA_VEL = np.array([2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61])
PANDA_ACC = np.array([15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0])
PANDA_JERK = np.array([7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0])


def limit_audit(targets, dt=TICK_S):
    """The robot's own audit of the arm targets it applied, one per sim tick: velocity, acceleration and
    jerk from their differences in sim time. Returns the number of ticks that break a Panda limit and
    the largest ratio to a limit (1.0 = at the limit)."""
    if len(targets) < 2:
        return {"limit_violations": 0, "limit_ratio_max": 0.0}
    q = np.asarray(targets, float)
    ratios = []
    for n, lim in ((1, PANDA_VEL), (2, PANDA_ACC), (3, PANDA_JERK)):
        if len(q) > n:
            ratios.append((np.abs(np.diff(q, n=n, axis=0)) / dt**n / lim).max(axis=1))
    worst = np.concatenate(ratios)
    return {"limit_violations": int((worst > 1.0 + 1e-6).sum()), "limit_ratio_max": round(float(worst.max()), 4)}


def _time(t_s):
    """A ROS Time from seconds, rounded to the nanosecond. (Rounding the fraction alone once turned
    1004.99999999 into 1004 s + 0 ns: every whole second, /clock and the stamps went back by 1 s.)"""
    from builtin_interfaces.msg import Time

    sec, nanosec = divmod(int(round(t_s * 1e9)), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


class KitchenSim(Node):
    def __init__(
        self,
        seed=0,
        image_size=96,
        real_time_factor=1.0,
        clock_start_s=0.0,
        drive_expert=False,
        lockstep=False,
        lockstep_timeout_s=0.2,
        video_size=None,
        msaa=0,
        name="kitchen_sim",
    ):
        super().__init__(name)
        self.world = KitchenWorld(image_size=image_size, video_size=video_size, msaa=msaa)
        self.video = [] if video_size else None  # (sim time, frame) of the video camera
        self.rng = np.random.default_rng(seed)
        self.world.reset(self.rng)
        self.rtf, self.clock_start = real_time_factor, clock_start_s
        self.lockstep, self.lockstep_timeout_s = lockstep, lockstep_timeout_s
        self.ticks, self.wall_s = 0, 0.0
        self.targets = []  # the arm target in force at each tick while a command stream runs (for jerk)
        self.target_q, self.target_width = self.world.arm_q(), self.world.gripper_width()
        self.counts = {
            "commands": 0,
            "rejected_wrong_length": 0,
            "rejected_not_finite": 0,
            "rejected_out_of_limits": 0,
            "trajectories": 0,
            "rejected_trajectories": 0,
            "gripper_rejected": 0,
            "lockstep_timeouts": 0,
            "superseded_commands": 0,
        }
        # Arm commands received and not yet applied. In lockstep they are applied in order, one a tick, so
        # a command that arrives a tick late (the node and the sim start a tick apart) still runs in
        # its place instead of being overwritten; beyond PENDING_MAX waiting, the oldest is dropped (superseded).
        # Without lockstep, as on a real controller, the newest command wins.
        self.pending = deque()
        self.completions = []
        # The robot side's own pose audit: the lowest point, in the arm's base frame, that the elbow, the
        # flange and the TCP reached while a command stream ran (MuJoCo's body poses, not the commands).
        self.lowest_link_z_m = None
        # The measured arm joints every ARM_TRACE_EVERY ticks once commands run, [sim time s, q1..q7], as
        # the robot's joint states report them: where the arm went, for checks made at the robot's side.
        self.arm_trace = []
        self.gripper_trace = []  # [sim time s, measured gripper width m] at the same ticks
        self.last_command_s = -1e9
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.js_pub = self.create_publisher(JointState, TOPICS.joint_states, reliable)
        self.img_pub = self.create_publisher(Image, TOPICS.camera, reliable)
        self.clock_pub = self.create_publisher(Clock, TOPICS.clock, 10)
        self.done_pub = self.create_publisher(String, "/kitchen/task_completed", reliable)
        self.status_pub = self.create_publisher(String, "/kitchen/status", 10)
        self.create_subscription(Float64MultiArray, TOPICS.joint_command, self.on_command, 10)
        self.create_subscription(Float64, TOPICS.gripper_command, self.on_gripper, 10)
        self.create_subscription(JointTrajectory, TOPICS.joint_trajectory, self.on_trajectory, 10)
        self.expert = ExpertDriver(self) if drive_expert else None
        self.running = True

    def sim_time_s(self):
        return self.clock_start + self.ticks * TICK_S  # from the tick count: no drift from summing 0.02

    def _reject(self, key, why):
        self.counts[key] += 1
        self.get_logger().warning(
            f"rejected command ({why}); holding the last good target [{key}: {self.counts[key]}]", throttle_duration_sec=2.0
        )

    def check_arm(self, values):
        q = np.asarray(values, float)
        if q.shape != (7,):
            return None, "rejected_wrong_length", f"{q.size} values, the arm has 7"
        if not np.all(np.isfinite(q)):
            return None, "rejected_not_finite", "NaN or infinite target"
        if np.any(q < PANDA_POS[:, 0]) or np.any(q > PANDA_POS[:, 1]):
            return None, "rejected_out_of_limits", "target outside the Panda's joint position limits"
        return q, None, None

    def on_command(self, msg):
        q, key, why = self.check_arm(msg.data)
        if q is None:
            self._reject(key, why)
            return
        self.counts["commands"] += 1
        self.pending.append(q)
        while len(self.pending) > (PENDING_MAX if self.lockstep else 1):
            self.pending.popleft()
            self.counts["superseded_commands"] += 1
        self.last_command_s = time.monotonic()

    def on_gripper(self, msg):
        if not np.isfinite(msg.data) or not 0.0 <= msg.data <= 0.08:
            self.counts["gripper_rejected"] += 1
            return
        self.target_width = msg.data

    def on_trajectory(self, msg):
        """Takes the first point of a trajectory whose joints are the arm's (in any order), unless a
        control-rate command stream is running (it is the finer of the two)."""
        if time.monotonic() - self.last_command_s < STREAM_GAP_S:
            return
        if not msg.points or sorted(msg.joint_names) != sorted(ARM_JOINTS):
            self.counts["rejected_trajectories"] += 1
            return
        order = [list(msg.joint_names).index(j) for j in ARM_JOINTS]
        q, key, why = self.check_arm(
            [msg.points[0].positions[i] for i in order] if len(msg.points[0].positions) == 7 else msg.points[0].positions
        )
        if q is None:
            self.counts["rejected_trajectories"] += 1
            return
        self.counts["trajectories"] += 1
        self.target_q = q

    def publish_state(self):
        t = _time(self.sim_time_s())
        self.clock_pub.publish(Clock(clock=t))
        js = JointState(
            name=ARM_JOINTS + FINGER_JOINTS, position=self.world.data.qpos[:9].tolist(), velocity=self.world.data.qvel[:9].tolist()
        )
        js.header.stamp = t
        self.js_pub.publish(js)

    def publish_image(self):
        px = self.world.image()
        n = px.shape[0]
        img = Image(height=n, width=n, encoding="rgb8", step=3 * n, data=px.tobytes())
        img.header.stamp, img.header.frame_id = _time(self.sim_time_s()), "camera"
        self.img_pub.publish(img)

    def wait_for_command(self, executor, pace_until):
        """Runs rclpy callbacks in this thread until the tick may proceed: in lockstep, while a command
        stream runs, until an arm command is waiting to be applied (at most `lockstep_timeout_s`); and never
        before the pacing deadline `pace_until` (monotonic s) of the real-time factor cap."""
        for _ in range(3):  # what arrived since the last tick (one callback per spin_once)
            executor.spin_once(timeout_sec=0.0)
        streaming = time.monotonic() - self.last_command_s < STREAM_GAP_S
        give_up = time.monotonic() + self.lockstep_timeout_s
        while self.running:
            now = time.monotonic()
            fresh = not (self.lockstep and streaming) or bool(self.pending)
            if fresh and now >= pace_until:
                return
            if not fresh and now >= give_up:
                self.counts["lockstep_timeouts"] += 1
                return
            executor.spin_once(timeout_sec=max(0.0, (pace_until if fresh else give_up) - now))

    def loop(self, executor):
        """The sim in one thread: publish the tick's state, take that tick's command, step physics."""
        start = time.monotonic()
        ticks = 0
        while self.running:
            self.publish_state()
            if ticks % CAMERA_EVERY == 0:
                self.publish_image()
            if self.video is not None and ticks % VIDEO_EVERY == 0:
                self.video.append((self.sim_time_s(), self.world.video_frame()))
            if ticks % 50 == 0:
                self.status_pub.publish(String(data=json.dumps(self.status())))
            if self.expert is not None:
                self.expert.step()
            pace = start + (ticks + 1) * TICK_S / self.rtf if self.rtf > 0 else 0.0
            self.wait_for_command(executor, pace)
            if self.pending:
                self.target_q = self.pending.popleft()
            self.world.command(self.target_q, self.target_width)
            if self.counts["commands"]:
                self.targets.append(self.target_q.copy())
            done = self.world.tick()
            if self.counts["commands"]:
                z = self.world.link_heights()
                self.lowest_link_z_m = z if self.lowest_link_z_m is None else min(self.lowest_link_z_m, z)
                if ticks % ARM_TRACE_EVERY == 0:
                    self.arm_trace.append([round(self.sim_time_s(), 3)] + [round(float(x), 4) for x in self.world.arm_q()])
                    self.gripper_trace.append([round(self.sim_time_s(), 3), round(self.world.gripper_width(), 4)])
            ticks += 1
            self.ticks = ticks
            self.wall_s = time.monotonic() - start
            for task in done:
                self.completions.append({"task": task, "sim_time_s": round(self.sim_time_s(), 3)})
                self.get_logger().info(f"task completed: {task} at {self.sim_time_s():.2f} s")
                self.done_pub.publish(String(data=task))

    def status(self):
        sim_s = self.ticks * TICK_S
        return {
            "sim_time_s": round(self.sim_time_s(), 3),
            "wall_s": round(self.wall_s, 3),
            "ticks": self.ticks,
            "real_time_factor": round(sim_s / self.wall_s, 3) if self.wall_s > 0 else None,
            "lockstep": self.lockstep,
            "command_mean_abs_jerk": self.mean_abs_jerk(),
            "counts": dict(self.counts) | limit_audit(self.targets),
            "lowest_link_z_m": self.lowest_link_z_m,
            "completions": list(self.completions),
        }

    def mean_abs_jerk(self):
        """Mean absolute jerk (rad/s^3) of the commanded arm targets, per joint and tick, in sim time."""
        if len(self.targets) < 4:
            return None
        q = np.asarray(self.targets)
        return float(np.abs(np.diff(q, n=3, axis=0)).mean() / TICK_S**3)


class ExpertDriver:
    """Answers `/playfusion/instruction` with the scripted expert of the task a known phrase names: one
    target per sim tick, published on the command topic (so it reaches the sim the way a policy's does)."""

    def __init__(self, sim):
        self.sim = sim
        self.phrases = {p: t for t, ps in language.TRAIN.items() for p in ps} | {p: t for t, ps in language.HELD_OUT.items() for p in ps}
        self.pub = sim.create_publisher(Float64MultiArray, TOPICS.joint_command, 10)
        self.grip = sim.create_publisher(Float64, TOPICS.gripper_command, 10)
        sim.create_subscription(String, TOPICS.instruction, self.on_instruction, 10)
        self.tasks, self.motion = [], None

    def tasks_of(self, text):
        """The tasks an instruction names, in order (a known phrase, or two joined by a compound template)."""
        found = sorted(((text.find(p), len(p), t) for p, t in self.phrases.items() if p in text), key=lambda x: (x[0], -x[1]))
        tasks, end = [], -1
        for pos, n, t in found:
            if pos >= end:
                tasks.append(t)
                end = pos + n
        return tasks

    def on_instruction(self, msg):
        tasks = self.tasks_of(msg.data.strip())
        if self.tasks or self.motion is not None or not tasks:
            return
        self.tasks, self.rng = tasks, np.random.default_rng(0)

    def step(self):
        """Publishes this tick's expert target, starting the next task's motion when one ends."""
        while True:
            if self.motion is None:
                if not self.tasks:
                    return
                hand = Hand(self.sim.world, self.sim.target_q, self.sim.target_width)
                self.motion = EXPERTS[self.tasks.pop(0)](self.sim.world, hand, Style(self.rng, variation=0.0))
            step = next(self.motion, None)
            if step is not None:
                break
            self.motion = None
        q, width = step
        self.pub.publish(Float64MultiArray(data=[float(x) for x in q]))
        self.grip.publish(Float64(data=float(np.clip(width, 0.0, 0.08))))


def run(args):
    """One thread does everything (physics, rendering, publishing, rclpy callbacks): with no GIL
    hand-overs between threads the sim runs several times faster than real time on 2 cores."""
    rclpy.init()
    sim = KitchenSim(
        seed=args.seed,
        image_size=args.image_size,
        real_time_factor=args.real_time_factor,
        clock_start_s=args.clock_start_s,
        drive_expert=args.drive_expert,
        lockstep=args.lockstep,
        video_size=args.video_size if args.video else None,
        msaa=args.msaa,
    )
    executor = SingleThreadedExecutor()
    executor.add_node(sim)

    def stop(*_):
        sim.running = False

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    if args.run_for_s:
        signal.signal(signal.SIGALRM, stop)
        signal.setitimer(signal.ITIMER_REAL, args.run_for_s)
    try:
        sim.loop(executor)
    finally:
        if args.status_json:
            with open(args.status_json, "w") as f:
                json.dump(sim.status() | {"arm_trace": sim.arm_trace, "gripper_trace": sim.gripper_trace}, f)
        if args.video and sim.video:
            write_gif(args.video, sim.video, sim.completions)
        sim.world.close()
        executor.shutdown()
        sim.destroy_node()
        rclpy.shutdown()


def write_gif(path, frames, completions, fps=10):
    """The video camera's frames as an animated GIF (Pillow), each stamped with its sim time and the
    tasks completed so far."""
    from PIL import Image as PILImage
    from PIL import ImageDraw

    images = []
    for t, px in frames:
        im = PILImage.fromarray(px)
        done = [c["task"] for c in completions if c["sim_time_s"] <= t]
        draw = ImageDraw.Draw(im)
        draw.rectangle([0, 0, im.width, 14], fill=(0, 0, 0))
        draw.text((3, 2), f"t {t - frames[0][0]:5.1f} s  done: {', '.join(done) or '-'}", fill=(255, 255, 255))
        images.append(im.convert("P", palette=PILImage.ADAPTIVE, colors=128))
    images[0].save(path, save_all=True, append_images=images[1:], duration=int(1000 / fps), loop=0, optimize=True)
