"""The Franka Kitchen simulator as a ROS 2 robot (rclpy): publishes `/joint_states` (50 Hz, Panda joint
names), `/camera/image_raw` (sensor_msgs/Image rgb8, 10 Hz) and `/clock` (sim time), takes the policy
node's control-rate stream (`/playfusion/joint_command` std_msgs/Float64MultiArray of 7 arm targets,
`/playfusion/gripper_command` std_msgs/Float64 width) or, while no stream runs, the first point of a
trajectory_msgs/JointTrajectory on `/panda_arm_controller/joint_trajectory`, and tracks the targets with the model's joint position actuators. Task completions are logged and published
on `/kitchen/task_completed` (std_msgs/String); counters on `/kitchen/status` (std_msgs/String, JSON).
A command with the wrong length, NaN or outside the Panda's limits (FACTS) is rejected and counted, and
the arm holds its last good target. Runs at a configurable real-time factor, so a slow machine only
slows the experiment down, it does not change it.

With `drive_expert`, an expert driver inside the process answers instructions itself: it maps a known
phrase to its task, runs the scripted expert and publishes the targets on the command topic, so they
travel the same ROS path as a policy's (the evaluation's stand-in policy, and a test of this node)."""
import json
import sys
import threading
import time

import numpy as np
import rclpy
from rclpy.executors import MultiThreadedExecutor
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


def _time(t_s):
    from builtin_interfaces.msg import Time
    return Time(sec=int(t_s), nanosec=int(round((t_s % 1.0) * 1e9)) % 1_000_000_000)


class KitchenSim(Node):
    def __init__(self, seed=0, image_size=96, real_time_factor=1.0, clock_start_s=0.0, drive_expert=False, name="kitchen_sim"):
        super().__init__(name)
        self.world = KitchenWorld(image_size=image_size)
        self.rng = np.random.default_rng(seed)
        self.world.reset(self.rng)
        self.rtf, self.clock_start = real_time_factor, clock_start_s
        self.lock = threading.Lock()
        self.ticked = threading.Condition()  # notified after every tick (the expert driver paces on it)
        self.ticks = 0
        self.target_q, self.target_width = self.world.arm_q(), self.world.gripper_width()
        self.counts = {"commands": 0, "rejected_wrong_length": 0, "rejected_not_finite": 0, "rejected_out_of_limits": 0,
                       "trajectories": 0, "rejected_trajectories": 0, "gripper_rejected": 0}
        self.completions = []
        self.last_command_s = -1e9
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.js_pub = self.create_publisher(JointState, "/joint_states", reliable)
        self.img_pub = self.create_publisher(Image, "/camera/image_raw", reliable)
        self.clock_pub = self.create_publisher(Clock, "/clock", 10)
        self.done_pub = self.create_publisher(String, "/kitchen/task_completed", reliable)
        self.status_pub = self.create_publisher(String, "/kitchen/status", 10)
        self.create_subscription(Float64MultiArray, "/playfusion/joint_command", self.on_command, 10)
        self.create_subscription(Float64, "/playfusion/gripper_command", self.on_gripper, 10)
        self.create_subscription(JointTrajectory, "/panda_arm_controller/joint_trajectory", self.on_trajectory, 10)
        self.expert = ExpertDriver(self) if drive_expert else None
        self.running, self.ticks = True, 0
        self.thread = threading.Thread(target=self.loop, daemon=True)

    def sim_time_s(self):
        return self.clock_start + self.world.time_s

    def _reject(self, key, why):
        self.counts[key] += 1
        self.get_logger().warning(f"rejected command ({why}); holding the last good target [{key}: {self.counts[key]}]", throttle_duration_sec=2.0)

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
        with self.lock:
            if q is None:
                self._reject(key, why)
                return
            self.counts["commands"] += 1
            self.target_q = q
            self.last_command_s = time.monotonic()

    def on_gripper(self, msg):
        with self.lock:
            if not np.isfinite(msg.data) or not 0.0 <= msg.data <= 0.08:
                self.counts["gripper_rejected"] += 1
                return
            self.target_width = msg.data

    def on_trajectory(self, msg):
        """Takes the first point of a trajectory whose joints are the arm's (in any order), unless a
        control-rate command stream is running (it is the finer of the two)."""
        with self.lock:
            if time.monotonic() - self.last_command_s < 0.5:
                return
            if not msg.points or sorted(msg.joint_names) != sorted(ARM_JOINTS):
                self.counts["rejected_trajectories"] += 1
                return
            order = [list(msg.joint_names).index(j) for j in ARM_JOINTS]
            q, key, why = self.check_arm([msg.points[0].positions[i] for i in order] if len(msg.points[0].positions) == 7 else msg.points[0].positions)
            if q is None:
                self.counts["rejected_trajectories"] += 1
                return
            self.counts["trajectories"] += 1
            self.target_q = q

    def publish_state(self):
        t = _time(self.sim_time_s())
        self.clock_pub.publish(Clock(clock=t))
        js = JointState(name=ARM_JOINTS + FINGER_JOINTS, position=self.world.data.qpos[:9].tolist(), velocity=self.world.data.qvel[:9].tolist())
        js.header.stamp = t
        self.js_pub.publish(js)

    def publish_image(self):
        px = self.world.image()
        n = px.shape[0]
        img = Image(height=n, width=n, encoding="rgb8", step=3 * n, data=px.tobytes())
        img.header.stamp, img.header.frame_id = _time(self.sim_time_s()), "camera"
        self.img_pub.publish(img)

    def loop(self):
        start, ticks = time.monotonic(), 0
        self.publish_state()
        self.publish_image()
        while self.running:
            with self.lock:
                self.world.command(self.target_q, self.target_width)
                done = self.world.tick()
            ticks += 1
            with self.ticked:
                self.ticks = ticks
                self.ticked.notify_all()
            for task in done:
                self.completions.append({"task": task, "sim_time_s": round(self.sim_time_s(), 3)})
                self.get_logger().info(f"task completed: {task} at {self.sim_time_s():.2f} s")
                self.done_pub.publish(String(data=task))
            self.publish_state()
            if ticks % CAMERA_EVERY == 0:
                self.publish_image()
            if ticks % 50 == 0:
                self.status_pub.publish(String(data=json.dumps(self.status())))
            delay = start + ticks * TICK_S / self.rtf - time.monotonic()
            if delay > 0:
                time.sleep(delay)

    def status(self):
        return {"sim_time_s": round(self.sim_time_s(), 3), "counts": dict(self.counts), "completions": list(self.completions)}

    def start(self):
        self.thread.start()

    def stop(self):
        self.running = False
        self.thread.join(timeout=5)
        self.world.close()


class ExpertDriver:
    """Answers `/playfusion/instruction` with the scripted expert of the task a known phrase names."""

    def __init__(self, sim):
        self.sim = sim
        self.phrases = {p: t for t, ps in language.TRAIN.items() for p in ps} | {p: t for t, ps in language.HELD_OUT.items() for p in ps}
        self.pub = sim.create_publisher(Float64MultiArray, "/playfusion/joint_command", 10)
        self.grip = sim.create_publisher(Float64, "/playfusion/gripper_command", 10)
        sim.create_subscription(String, "/playfusion/instruction", self.on_instruction, 10)
        self.busy = False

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
        if self.busy or not tasks:
            return
        self.busy = True
        threading.Thread(target=self.run, args=(tasks,), daemon=True).start()

    def run(self, tasks):
        rng = np.random.default_rng(0)
        for task in tasks:
            with self.sim.lock:
                hand = Hand(self.sim.world, self.sim.target_q, self.sim.target_width)
                motion = EXPERTS[task](self.sim.world, hand, Style(rng, variation=0.0))
            while True:
                with self.sim.lock:
                    step = next(motion, None)
                    tick = self.sim.ticks
                if step is None:
                    break
                q, width = step
                self.pub.publish(Float64MultiArray(data=[float(x) for x in q]))
                self.grip.publish(Float64(data=float(np.clip(width, 0.0, 0.08))))
                with self.sim.ticked:  # one target per sim tick, however fast the sim runs
                    self.sim.ticked.wait_for(lambda: self.sim.ticks != tick or not self.sim.running, timeout=0.5)
        self.busy = False


def run(args):
    # Four threads share the GIL here (sim loop, two executor threads, expert driver); at the default
    # 5 ms switch interval a 20 ms tick waits for several hand-overs and the sim falls far behind.
    # Measured with an expert-driven microwave episode: 0.26x real time at 5 ms, 0.5x at 0.5 ms.
    sys.setswitchinterval(0.0005)
    rclpy.init()
    sim = KitchenSim(seed=args.seed, image_size=args.image_size, real_time_factor=args.real_time_factor, clock_start_s=args.clock_start_s, drive_expert=args.drive_expert)
    executor = MultiThreadedExecutor(num_threads=2)
    executor.add_node(sim)
    sim.start()
    stop = threading.Event()
    import signal
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    spin = threading.Thread(target=executor.spin, daemon=True)
    spin.start()
    deadline = time.monotonic() + args.run_for_s if args.run_for_s else None
    while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
        stop.wait(0.1)
    sim.stop()
    if args.status_json:
        with open(args.status_json, "w") as f:
            json.dump(sim.status(), f, indent=1)
    executor.shutdown()
    sim.destroy_node()
    rclpy.shutdown()
