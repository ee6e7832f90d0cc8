"""Replays a rosbag2 recording in place of the robot: the camera and joint-state topics with their
original timing (and `/clock` when asked), and at each annotated segment's start its instruction on
`/playfusion/instruction`, the way `ros2 topic pub` does. Works on any bag with those topics (MCAP or
sqlite3, read with the `rosbags` AnyReader and republished through rclpy with the recorded types).

Fault injection for tests: drop a fraction of images, delay or freeze joint states for a window,
corrupt a fraction of messages (an image with a wrong data length, a joint state with a NaN), and stop
the publisher for a window and restart it (its ROS node and publishers destroyed and created anew).

Recorded header stamps are kept, with `/clock` from the recording for a node with use_sim_time
(`--clock`); `--restamp` stamps with the wall clock instead, for a wall-time node.

    python tests/harness/replay.py --bag PATH [--rate 1.0] [--loop] [--annotations FILE] [--clock | --restamp]
        [--drop-images 0.2] [--freeze-joints START_S DURATION_S] [--delay-joints-ms 50] [--corrupt 0.05]
        [--restart START_S DURATION_S]

Each instruction sent is printed on stdout as `instruction <bag time s> <text>`.
"""

import argparse
import math
import pathlib
import sys
import time

import numpy as np
import rclpy
import yaml
from node_topics import NodeTopics
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CompressedImage, Image, JointState
from std_msgs.msg import String

TYPES = {"sensor_msgs/msg/Image": Image, "sensor_msgs/msg/CompressedImage": CompressedImage, "sensor_msgs/msg/JointState": JointState}


def _to_rclpy(raw, cls):
    """Copies a rosbags-deserialised message into the rclpy class of the same type."""
    msg = cls()
    msg.header.stamp.sec, msg.header.stamp.nanosec = raw.header.stamp.sec, raw.header.stamp.nanosec
    msg.header.frame_id = raw.header.frame_id
    if cls is JointState:
        msg.name = list(raw.name)
        msg.position, msg.velocity, msg.effort = (
            [float(x) for x in raw.position],
            [float(x) for x in raw.velocity],
            [float(x) for x in raw.effort],
        )
    elif cls is Image:
        msg.height, msg.width, msg.encoding, msg.is_bigendian, msg.step = raw.height, raw.width, raw.encoding, raw.is_bigendian, raw.step
        msg.data = bytes(raw.data)
    else:
        msg.format, msg.data = raw.format, bytes(raw.data)
    return msg


def load(bag):
    """(time_ns, topic, rclpy message) for every camera and joint-state message, in time order."""
    out = []
    with AnyReader([pathlib.Path(bag)]) as reader:
        conns = [c for c in reader.connections if c.msgtype in TYPES]
        for conn, t, data in reader.messages(connections=conns):
            out.append((t, conn.topic, _to_rclpy(reader.deserialize(data, conn.msgtype), TYPES[conn.msgtype])))
        start = reader.start_time
    return start, out


def segments_for(annotations, bag):
    if not annotations:
        return []
    segs = yaml.safe_load(pathlib.Path(annotations).read_text())["segments"]
    name = pathlib.Path(bag).name
    # Overlapping segments that start together (a task and a compound that begins with it): the longer
    # is sent first, so the shortest, most specific one is in force.
    mine = sorted((s for s in segs if s["bag"] == name), key=lambda s: (s["start"], -s["end"]))
    return [(s["start"], s["instruction"]) for s in mine]


class Publishers:
    """The replay's ROS node: a publisher per recorded topic, the instruction and (optionally) /clock."""

    def __init__(self, messages, with_clock):
        self.node = rclpy.create_node("playfusion_replay")
        reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pubs = {topic: self.node.create_publisher(type(m), topic, reliable) for _, topic, m in messages}
        self.instruction = self.node.create_publisher(String, NodeTopics().instruction, 10)
        self.clock = self.node.create_publisher(Clock, "/clock", 10) if with_clock else None

    def close(self):
        self.node.destroy_node()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bag", required=True)
    ap.add_argument("--rate", type=float, default=1.0)
    ap.add_argument("--loop", action="store_true")
    ap.add_argument("--annotations")
    ap.add_argument("--clock", action="store_true", help="publish /clock from the recording's time (for use_sim_time nodes)")
    ap.add_argument("--restamp", action="store_true", help="stamp headers with the wall clock now (for wall-time nodes; use with --loop)")
    ap.add_argument("--drop-images", type=float, default=0.0, help="fraction of images not sent")
    ap.add_argument("--freeze-joints", type=float, nargs=2, metavar=("START_S", "DURATION_S"), help="send no joint states in this window")
    ap.add_argument("--delay-joints-ms", type=float, default=0.0, help="send joint states this much late")
    ap.add_argument("--corrupt", type=float, default=0.0, help="fraction of messages corrupted (bad image size, NaN joint)")
    ap.add_argument(
        "--restart",
        type=float,
        nargs=2,
        metavar=("START_S", "DURATION_S"),
        help="destroy the publisher here, send nothing for DURATION_S, then create it anew",
    )
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    start_ns, messages = load(args.bag)
    if not messages:
        sys.exit(f"replay: {args.bag} has no sensor_msgs/Image, CompressedImage or JointState messages")
    segments = segments_for(args.annotations, args.bag)
    rng = np.random.default_rng(args.seed)
    rclpy.init()
    ros = Publishers(messages, args.clock)
    counts = {"sent": 0, "dropped_images": 0, "frozen_joints": 0, "corrupted": 0, "instructions": 0, "restarts": 0}
    pubs, instruction, clock, node = ros.pubs, ros.instruction, ros.clock, ros.node
    restart = args.restart  # on the first pass only
    try:
        while True:
            wall0 = time.monotonic()
            pending = list(segments)
            for t, topic, msg in messages:
                rel_s = (t - start_ns) * 1e-9
                if restart and rel_s >= restart[0]:
                    ros.close()
                    time.sleep(restart[1] / args.rate)
                    wall0 += restart[1] / args.rate
                    ros = Publishers(messages, args.clock)
                    pubs, instruction, clock, node = ros.pubs, ros.instruction, ros.clock, ros.node
                    counts["restarts"] += 1
                    restart = None
                while pending and pending[0][0] <= rel_s:
                    text = pending.pop(0)[1]
                    instruction.publish(String(data=text))
                    print(f"instruction {rel_s:.2f} {text}", flush=True)
                    counts["instructions"] += 1
                is_joint = isinstance(msg, JointState)
                due = wall0 + rel_s / args.rate + (args.delay_joints_ms * 1e-3 if is_joint else 0.0)
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                if args.restamp:
                    msg.header.stamp = node.get_clock().now().to_msg()
                if clock is not None:
                    clock.publish(Clock(clock=msg.header.stamp))
                if not is_joint and rng.random() < args.drop_images:
                    counts["dropped_images"] += 1
                    continue
                if is_joint and args.freeze_joints and args.freeze_joints[0] <= rel_s < sum(args.freeze_joints):
                    counts["frozen_joints"] += 1
                    continue
                if rng.random() < args.corrupt:
                    counts["corrupted"] += 1
                    if is_joint:
                        bad = JointState(header=msg.header, name=list(msg.name), position=[math.nan] * len(msg.position))
                        pubs[topic].publish(bad)
                    elif isinstance(msg, Image):
                        bad = Image(
                            header=msg.header,
                            height=msg.height,
                            width=msg.width,
                            encoding=msg.encoding,
                            step=msg.step,
                            data=bytes(msg.data)[: len(msg.data) // 2],
                        )
                        pubs[topic].publish(bad)
                    continue
                pubs[topic].publish(msg)
                counts["sent"] += 1
            if not args.loop:
                break
    except KeyboardInterrupt:
        pass
    finally:
        print(counts, file=sys.stderr)
        ros.close()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
