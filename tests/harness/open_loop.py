"""Open-loop quality of the node's plans on a recorded bag: each ActionChunk (observation time t_obs,
action k meant for t_obs + k * dt) is compared with what the recording commanded at those times (the
bag's joint-command topic, the dataset's action labels), interpolated in time. The replay runs on the
recording's own clock (`replay.py --clock`, node with use_sim_time), so chunk stamps are bag times."""

import pathlib

import numpy as np
from rosbags.highlevel import AnyReader


def recorded(bag, topic):
    """(t_s, values[N, D]) of a Float64MultiArray or JointState topic, in bag time (seconds)."""
    ts, rows = [], []
    with AnyReader([pathlib.Path(bag)]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            raise ValueError(f"{bag}: no topic {topic}; topics are {sorted({c.topic for c in reader.connections})}")
        for conn, t, data in reader.messages(connections=conns):
            msg = reader.deserialize(data, conn.msgtype)
            ts.append(t * 1e-9)
            rows.append(np.asarray(msg.position if hasattr(msg, "position") else msg.data, float))
    return np.array(ts), np.stack(rows)


def interpolate(t_rec, q_rec, t):
    """q_rec at times t (linear per joint); NaN outside the recording."""
    return np.stack([np.interp(t, t_rec, q_rec[:, j], left=np.nan, right=np.nan) for j in range(q_rec.shape[1])], axis=-1)


def chunk_errors(chunks, t_rec, q_rec):
    """Per chunk: (t_obs, instruction, RMS over the chunk, RMS over its executed part), in rad over the
    arm joints. Chunks that reach past the recording are left out."""
    out = []
    for c in chunks:
        n_arm = len(c.joint_names)
        actions = np.asarray(c.actions).reshape(c.horizon, c.action_dim)[:, :n_arm]
        t_obs = c.header.stamp.sec + c.header.stamp.nanosec * 1e-9
        want = interpolate(t_rec, q_rec[:, :n_arm], t_obs + np.arange(c.horizon) * (c.dt.sec + c.dt.nanosec * 1e-9))
        if np.isnan(want).any():
            continue
        err = actions - want
        out.append((t_obs, c.instruction, float(np.sqrt(np.mean(err**2))), float(np.sqrt(np.mean(err[: c.action_horizon] ** 2)))))
    return out
