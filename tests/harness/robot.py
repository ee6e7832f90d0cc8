"""A stand-in robot for the node tests: an rclpy node that publishes camera images and joint states
like a Franka does (FR3 names, fingers, an extra joint, shuffled order) and records everything the
policy node publishes. Its arm goes where it is commanded (the joint states report the latest
command; `follow = False` freezes it, `offset` adds a bias to what it reports, as a blocked arm or a
spoofed joint state would). Used by the node tests; every message crosses real DDS between processes."""

import time

import numpy as np
from observer import Observer, Spinner
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, JointState

HOME = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
ARM = [f"fr3_joint{i}" for i in range(1, 8)]


class FakeRobot(Observer):
    def __init__(self, name="fake_franka", image_size=(48, 64), encoding="rgb8", sim_time_start=None, topics=None):
        super().__init__(name, topics=topics)
        self.sim_start, self.wall_start = sim_time_start, time.monotonic()
        if sim_time_start is not None:
            from rosgraph_msgs.msg import Clock

            self.clock_pub = self.create_publisher(Clock, self.topics.clock, 10)
            self.create_timer(0.01, lambda: self.clock_pub.publish(Clock(clock=self.stamp())))
        self.publish_joints = True
        self.publish_images = True
        self.follow = True
        self.offset = np.zeros(7)
        self.pose = list(HOME)
        self.image_size, self.encoding = image_size, encoding
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.image_pub = self.create_publisher(Image, self.topics.camera, reliable)
        self.joint_pub = self.create_publisher(JointState, self.topics.joint_states, reliable)
        self.create_timer(0.1, self._image)
        self.create_timer(0.02, self._joints)
        self.rng = np.random.default_rng(0)

    def stamp(self):
        """Header stamp: wall time, or simulated time advancing from `sim_time_start`."""
        if self.sim_start is None:
            return self.get_clock().now().to_msg()
        from builtin_interfaces.msg import Time

        t = self.sim_start + (time.monotonic() - self.wall_start)
        return Time(sec=int(t), nanosec=int((t % 1) * 1e9))

    def _image(self):
        if not self.publish_images:
            return
        h, w = self.image_size
        ch = 1 if self.encoding == "mono8" else 3
        msg = Image(height=h, width=w, encoding=self.encoding, step=w * ch)
        msg.header.stamp = self.stamp()
        msg.data = (self.rng.random(h * w * ch) * 255).astype(np.uint8).tobytes()
        self.image_pub.publish(msg)

    def joint_state(self, positions=None):
        names = ARM + ["fr3_finger_joint1", "fr3_finger_joint2", "some_other_joint"]
        if positions is None:
            last = self.snapshot(self.commands)[-1:]
            if self.follow and last:
                self.pose = list(last[0][1].data)
            positions = list(np.array(self.pose) + self.offset)
        pos = list(positions) + [0.02, 0.02, 1.0]
        order = self.rng.permutation(len(names))
        msg = JointState(name=[names[i] for i in order], position=[float(pos[i]) for i in order])
        msg.header.stamp = self.stamp()
        return msg

    def _joints(self):
        if self.publish_joints:
            self.joint_pub.publish(self.joint_state())


class RobotRunner(Spinner):
    """Spins a FakeRobot on a background thread."""

    def __init__(self, **kwargs):
        super().__init__(lambda: FakeRobot(**kwargs))
        self.robot = self.node
