"""Records everything the policy node publishes, as a ROS 2 user's tools would see it: the command
stream, gripper commands, action chunks, PolicyStatus, /diagnostics and trajectories; it sends
instructions as `ros2 topic pub` would. Each message is kept with its arrival time (monotonic wall seconds) and, when the system runs on
simulated time, the latest `/clock` at arrival (sim seconds; None before the first /clock).
Used by the stand-in robot (robot.py), the replay tests and the demo."""

import threading
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from node_topics import NodeTopics
from playfusion_msgs.msg import ActionChunk, PolicyStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64, Float64MultiArray, String
from trajectory_msgs.msg import JointTrajectory


def stamp_s(t):
    """Seconds of a builtin_interfaces Time or Duration."""
    return t.sec + t.nanosec * 1e-9


def wait_for(pred, timeout, what):
    """Polls `pred` every 50 ms until it returns something truthy, which it returns; raises TimeoutError
    naming `what` after `timeout` seconds (in a test, that fails it with the message)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = pred()
        if value:
            return value
        time.sleep(0.05)
    raise TimeoutError(f"timed out after {timeout} s waiting for {what}")


def call_service(node, srv, name, request, timeout=10):
    """Calls service `name` as `ros2 service call` does, from `node` (spun on another thread); returns
    the reply, or fails naming the service."""
    client = node.create_client(srv, name)
    assert client.wait_for_service(timeout_sec=20), f"no service {name}"
    future = client.call_async(request)
    deadline = time.monotonic() + timeout
    while not future.done() and time.monotonic() < deadline:
        time.sleep(0.02)
    assert future.done(), f"no reply from {name} in {timeout} s"
    return future.result()


class Observer(Node):
    def __init__(self, name="playfusion_observer", topics=None):
        super().__init__(name)
        self.topics = t = topics or NodeTopics()
        self.lock = threading.Lock()
        self.commands, self.chunks, self.statuses, self.diagnostics, self.trajectories, self.gripper = [], [], [], [], [], []
        self.command_sim_s = []  # the sim time at each command's arrival, parallel to `commands`
        self.sim_s = None
        rec = lambda store: lambda m: self._record(store, m)
        self.create_subscription(Clock, t.clock, self._on_clock, 100)
        self.create_subscription(Float64MultiArray, t.joint_command, self._command, 100)
        self.create_subscription(ActionChunk, t.action_chunk, rec(self.chunks), 10)
        self.create_subscription(PolicyStatus, t.status, rec(self.statuses), 10)
        self.create_subscription(DiagnosticArray, t.diagnostics, rec(self.diagnostics), 10)
        self.create_subscription(JointTrajectory, t.joint_trajectory, rec(self.trajectories), 10)
        self.create_subscription(Float64, t.gripper_command, rec(self.gripper), 10)
        self.instruction_pub = self.create_publisher(String, t.instruction, 10)

    def _on_clock(self, msg):
        self.sim_s = stamp_s(msg.clock)

    def _record(self, store, msg):
        with self.lock:
            store.append((time.monotonic(), msg))

    def _command(self, msg, info):
        # The arrival time is when this participant's DDS layer received the sample (MessageInfo's
        # received_timestamp, moved onto the monotonic clock), not when the Python executor got round to
        # the callback: executor stalls here would otherwise read as bursts in the node's stream.
        now_mono, now_wall_ns = time.monotonic(), time.time_ns()
        received_ns = info.get("received_timestamp") or now_wall_ns
        arrival = now_mono - max(0, now_wall_ns - received_ns) * 1e-9
        with self.lock:
            self.commands.append((arrival, msg))
            self.command_sim_s.append(self.sim_s)

    def say(self, text):
        """Like `ros2 topic pub --once /playfusion/instruction std_msgs/msg/String "{data: ...}"`; returns
        the monotonic time it was sent. Waits (up to 10 s) for the node to subscribe first."""
        deadline = time.monotonic() + 10
        while self.instruction_pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        sent = time.monotonic()
        self.instruction_pub.publish(String(data=text))
        return sent

    def snapshot(self, store):
        with self.lock:
            return list(store)

    def last_status(self):
        s = self.snapshot(self.statuses)
        return s[-1][1] if s else None

    def diagnostic_values(self, after=None):
        """The latest /diagnostics key-values of the policy as a dict, from a message that arrived after
        `after` (monotonic s) when given; empty when there is none."""
        d = [m for t, m in self.snapshot(self.diagnostics) if after is None or t > after]
        return {kv.key: kv.value for kv in d[-1].status[0].values} if d else {}


class Spinner:
    """Spins rclpy nodes on a background thread: `Spinner(Observer)`, then `.close()`. Factories after
    the first make more nodes in the same process (`.others`), e.g. one stand-in robot per arm."""

    def __init__(self, factory, *more):
        rclpy.init()
        self.node = factory()
        self.others = [f() for f in more]
        self.executor = SingleThreadedExecutor()
        for node in [self.node, *self.others]:
            self.executor.add_node(node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def close(self):
        self.executor.shutdown()
        for node in [self.node, *self.others]:
            node.destroy_node()
        rclpy.shutdown()
        self.thread.join(timeout=5)
