"""The node's parameters as the harness sets them: `--ros-args -p NAME:=VALUE` arguments for a nested
dict of overrides (dotted names, a blend's `mode` first), and the parameters a preset (a ROS 2 params
file, config/node/*.yaml) gives every node."""

import json
import pathlib

import yaml


def ros_params(overrides):
    """["-p", "scheduler.blend.mode:=\\"linear\\"", ...] for {"scheduler": {"blend": {"mode": "linear"}}};
    values are written as JSON, which the node reads as YAML."""
    out = []

    def walk(prefix, d):
        for k, v in sorted(d.items(), key=lambda kv: kv[0] != "mode"):
            name = f"{prefix}.{k}" if prefix else k
            if isinstance(v, dict):
                walk(name, v)
            else:
                out.extend(["-p", f"{name}:={json.dumps(v)}"])

    walk("", overrides or {})
    return out


def preset(path):
    """The `/**` parameters of a params file."""
    return yaml.safe_load(pathlib.Path(path).read_text())["/**"]["ros__parameters"]
