"""The one rosbag2 writer of the harness: a play recording on the topics a Franka and its camera give
(`/camera/image_raw` sensor_msgs/Image or its `/compressed` PNG, `/joint_states`, the node's command
stream `/playfusion/joint_command` std_msgs/Float64MultiArray and `/playfusion/gripper_command`
std_msgs/Float64, `/clock`), written with the `rosbags` library as MCAP or SQLite3, as `ros2 bag record`
writes them. The Franka Kitchen play (kitchen/play.py), the small synthetic play (synthetic_play.py) and
the bag tests (test_bags.py) all write through it.

    with PlayBag(path, topics=("joint_states", "joint_command")) as bag:
        bag.joint_state(t_ns, names, positions)
        bag.joint_command(t_ns, q)
"""

import io

import numpy as np
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

TS = get_typestore(Stores.ROS2_KILTED)

# Stream name: (topic, message type). Connections are added in the order `topics` lists them.
STREAMS = {
    "camera": ("/camera/image_raw", "sensor_msgs/msg/Image"),
    "camera_png": ("/camera/image_raw/compressed", "sensor_msgs/msg/CompressedImage"),
    "joint_states": ("/joint_states", "sensor_msgs/msg/JointState"),
    "joint_command": ("/playfusion/joint_command", "std_msgs/msg/Float64MultiArray"),
    "gripper_command": ("/playfusion/gripper_command", "std_msgs/msg/Float64"),
    "clock": ("/clock", "rosgraph_msgs/msg/Clock"),
}


def msg(type_name, **kw):
    return TS.types[type_name](**kw)


def stamp(t_ns):
    return msg("builtin_interfaces/msg/Time", sec=t_ns // 10**9, nanosec=t_ns % 10**9)


def header(t_ns, frame_id=""):
    return msg("std_msgs/msg/Header", stamp=stamp(t_ns), frame_id=frame_id)


class PlayBag:
    """One recording. `topics` names the streams (keys of STREAMS) and the order their connections are
    added; `zstd` compresses MCAP chunks as `ros2 bag record --storage-preset-profile zstd_fast` does."""

    def __init__(self, path, topics=tuple(STREAMS), storage=StoragePlugin.MCAP, zstd=False):
        self.writer = Writer(path, version=9, storage_plugin=storage)
        if zstd:
            self.writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self.writer.open()
        self.connections = {name: self.writer.add_connection(*STREAMS[name], typestore=TS) for name in topics}
        self.layout = msg("std_msgs/msg/MultiArrayLayout", dim=[], data_offset=0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        self.writer.close()

    def write(self, stream, t_ns, message):
        self.writer.write(self.connections[stream], t_ns, TS.serialize_cdr(message, STREAMS[stream][1]))

    def clock(self, t_ns):
        self.write("clock", t_ns, msg("rosgraph_msgs/msg/Clock", clock=stamp(t_ns)))

    def joint_state(self, t_ns, names, position, velocity=(), frame_id=""):
        m = msg(
            "sensor_msgs/msg/JointState",
            header=header(t_ns, frame_id),
            name=list(names),
            position=np.asarray(position, np.float64),
            velocity=np.asarray(velocity, np.float64),
            effort=np.zeros(0),
        )
        self.write("joint_states", t_ns, m)

    def joint_command(self, t_ns, q):
        self.write("joint_command", t_ns, msg("std_msgs/msg/Float64MultiArray", layout=self.layout, data=np.asarray(q, np.float64)))

    def gripper_command(self, t_ns, width):
        self.write("gripper_command", t_ns, msg("std_msgs/msg/Float64", data=float(width)))

    def image(self, t_ns, pixels, frame_id="camera"):
        """An rgb8 image from pixels [H, W, 3] uint8."""
        h, w = pixels.shape[:2]
        m = msg(
            "sensor_msgs/msg/Image",
            header=header(t_ns, frame_id),
            height=h,
            width=w,
            encoding="rgb8",
            is_bigendian=0,
            step=3 * w,
            data=pixels.ravel(),
        )
        self.write("camera", t_ns, m)

    def png(self, t_ns, pixels, frame_id="camera"):
        """The same image PNG-compressed (image_transport's `compressed`)."""
        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(pixels).save(buf, format="PNG")
        m = msg(
            "sensor_msgs/msg/CompressedImage",
            header=header(t_ns, frame_id),
            format="png",
            data=np.frombuffer(buf.getvalue(), dtype=np.uint8),
        )
        self.write("camera_png", t_ns, m)
