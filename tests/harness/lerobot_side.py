"""LeRobot's own code on either side of playfusion's LeRobotDataset import and export.

Runs in LeRobot's environment (.cache/lerobot-venv, launch_scripts/lerobot_env.sh), never in the
project's, and talks to the tests through files only:

  python lerobot_side.py write OUT [--vcodec libsvtav1]   LeRobot records a dataset; OUT/expected.npz
                                                          holds exactly what it was given
  python lerobot_side.py load ROOT DUMP.npz               LeRobotDataset loads ROOT; every frame's values,
                                                          decoded images, tasks, stats and fps to DUMP.npz
  python lerobot_side.py train ROOT --steps 3             DiffusionPolicy training steps on ROOT
  python lerobot_side.py damage ROOT timestamps|task-index|short-video   one defect, made in place
  python lerobot_side.py to-v21 ROOT OUT                  ROOT (v3.0) laid out as v2.1: one parquet and one
                                                          MP4 per episode, jsonl metadata
  python lerobot_side.py convert-v21 PARENT NAME          LeRobot's own v2.1 -> v3.0 converter, in place
  python lerobot_side.py add-subtasks ROOT                v3.0 subtask annotations (meta/subtasks.parquet and
                                                          a subtask_index per frame), then read back by
                                                          LeRobotDataset: prints each frame's subtask
"""

import argparse
import json
import shutil
import sys
from pathlib import Path

import numpy as np

FPS = 10
STATE_NAMES = [f"fr3_joint{i}" for i in range(1, 8)] + ["gripper_width"]
# Three episodes; the second holds three tasks one after another, the third returns to an earlier one.
EPISODES = [
    [("open the microwave", 24)],
    [("turn on the light switch", 12), ("slide the cabinet open", 15), ("move the kettle", 11)],
    [("open the microwave", 9), ("turn on the light switch", 14)],
]
FRONT = (96, 96)  # video camera, AV1 by default, as LeRobot records
WRIST = (48, 64)  # image camera (PNG in the parquet)


def frame(rng_phase: float, k: int, size: tuple[int, int]) -> np.ndarray:
    """A smooth moving picture (gradients and a disc), which a video codec keeps close."""
    h, w = size
    y, x = np.mgrid[0:h, 0:w].astype(np.float32)
    cx, cy = w / 2 + w / 4 * np.cos(0.3 * k + rng_phase), h / 2 + h / 4 * np.sin(0.2 * k + rng_phase)
    disc = ((x - cx) ** 2 + (y - cy) ** 2 < (min(h, w) / 6) ** 2).astype(np.float32)
    r = 40 + 150 * x / w + 60 * disc
    g = 60 + 120 * y / h
    b = 90 + 80 * np.sin(0.1 * k + x / w * 3) * 0 + 140 * disc
    return np.clip(np.stack([r, g, b], -1), 0, 255).astype(np.uint8)


def write(out: Path, vcodec: str) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    features = {
        "observation.state": {"dtype": "float32", "shape": (8,), "names": STATE_NAMES},
        "action": {"dtype": "float32", "shape": (8,), "names": STATE_NAMES},
        "observation.images.front": {"dtype": "video", "shape": (*FRONT, 3), "names": ["height", "width", "channels"]},
        "observation.images.wrist": {"dtype": "image", "shape": (*WRIST, 3), "names": ["height", "width", "channels"]},
    }
    ds = LeRobotDataset.create("playfusion/fixture", FPS, features, root=out, robot_type="franka", vcodec=vcodec)
    rng = np.random.default_rng(0)
    expected = {"states": [], "actions": [], "front": [], "wrist": [], "episode": [], "task": []}
    for e, tasks in enumerate(EPISODES):
        k = 0
        q = rng.uniform(-1, 1, 8).astype(np.float32)
        for task, n in tasks:
            for _ in range(n):
                q = (q + rng.normal(0, 0.02, 8)).astype(np.float32)
                a = (q + rng.normal(0, 0.01, 8)).astype(np.float32)
                f, wr = frame(e, k, FRONT), frame(e + 0.5, k, WRIST)
                ds.add_frame(
                    {"observation.state": q, "action": a, "observation.images.front": f, "observation.images.wrist": wr, "task": task}
                )
                for key, v in (("states", q), ("actions", a), ("front", f), ("wrist", wr), ("episode", e), ("task", task)):
                    expected[key].append(v)
                k += 1
        ds.save_episode()
    ds.finalize()
    np.savez_compressed(out / "expected.npz", **{k: np.array(v) for k, v in expected.items()})
    print(json.dumps({"root": str(out), "frames": len(expected["task"]), "episodes": len(EPISODES)}))


def load(root: Path, dump: Path) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("playfusion/export", root=root)
    cams = list(ds.meta.camera_keys)
    rows = {"states": [], "actions": [], "episode": [], "frame_index": [], "timestamp": [], "task": []}
    images = {c: [] for c in cams}
    for i in range(len(ds)):
        item = ds[i]
        rows["states"].append(item["observation.state"].numpy())
        rows["actions"].append(item["action"].numpy())
        rows["episode"].append(int(item["episode_index"]))
        rows["frame_index"].append(int(item["frame_index"]))
        rows["timestamp"].append(float(item["timestamp"]))
        rows["task"].append(item["task"])
        for c in cams:  # LeRobot gives [C, H, W] floats in [0, 1]
            images[c].append((item[c].numpy().transpose(1, 2, 0) * 255).round().astype(np.uint8))
    stats = {k: {s: np.asarray(v).tolist() for s, v in d.items()} for k, d in ds.meta.stats.items()}
    meta = {
        "fps": ds.fps,
        "total_frames": ds.meta.total_frames,
        "total_episodes": ds.meta.total_episodes,
        "tasks": list(ds.meta.tasks.index),
        "cameras": cams,
        "stats": stats,
        "codebase_version": ds.meta.info["codebase_version"],
    }
    np.savez_compressed(
        dump, meta=json.dumps(meta), **{k: np.array(v) for k, v in rows.items()}, **{f"image:{c}": np.stack(v) for c, v in images.items()}
    )
    print(json.dumps({"frames": len(ds), "episodes": ds.meta.total_episodes, "cameras": cams}))


def train(root: Path, steps: int) -> None:
    import torch
    from lerobot.configs.types import FeatureType
    from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
    from lerobot.datasets.utils import dataset_to_policy_features
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
    from lerobot.policies.factory import make_pre_post_processors

    torch.manual_seed(0)
    meta = LeRobotDatasetMetadata("playfusion/export", root=root)
    features = dataset_to_policy_features(meta.features)
    outputs = {k: f for k, f in features.items() if f.type is FeatureType.ACTION}
    inputs = {k: f for k, f in features.items() if k not in outputs}
    h, w = next(f.shape[1:] for f in inputs.values() if f.type is FeatureType.VISUAL)
    cfg = DiffusionConfig(
        input_features=inputs,
        output_features=outputs,
        horizon=8,
        n_action_steps=4,
        n_obs_steps=2,
        down_dims=(64, 128, 256),
        crop_shape=(h - h // 8, w - w // 8),
        pretrained_backbone_weights=None,
        use_group_norm=True,
        num_train_timesteps=50,
        device="cpu",
    )
    policy = DiffusionPolicy(cfg)
    preprocess, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
    dt = 1.0 / meta.fps
    delta = {k: [i * dt for i in cfg.observation_delta_indices] for k in inputs}
    delta["action"] = [i * dt for i in cfg.action_delta_indices]
    ds = LeRobotDataset("playfusion/export", root=root, delta_timestamps=delta)
    loader = torch.utils.data.DataLoader(ds, batch_size=4, shuffle=True, num_workers=0)
    opt = torch.optim.Adam(policy.parameters(), lr=1e-4)
    losses = []
    batches = iter(loader)
    for _ in range(steps):
        batch = preprocess(next(batches))
        loss, _ = policy.forward(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss))
    print(json.dumps({"steps": steps, "losses": losses}))


def damage(root: Path, what: str) -> None:
    """Makes one defect in a copy of a dataset, with pyarrow and PyAV (LeRobot's own dependencies)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    data = next((root / "data").glob("*/*.parquet"))
    if what in ("timestamps", "task-index"):
        t = pq.read_table(data)
        col = "timestamp" if what == "timestamps" else "task_index"
        v = t.column(col).to_pylist()
        ep = t.column("episode_index").to_pylist()
        r = ep.index(1) + 5  # the second episode's sixth frame
        if what == "timestamps":
            v[r], v[r + 1] = v[r + 1], v[r]
        else:
            v[r] = 99
        t = t.set_column(t.schema.get_field_index(col), col, pa.array(v, type=t.schema.field(col).type))
        pq.write_table(t, data)
    elif what == "short-video":
        import av

        video = next((root / "videos").glob("*/*/*.mp4"))
        with av.open(str(video)) as src:
            s = src.streams.video[0]
            frames = [f.to_ndarray(format="rgb24") for f in src.decode(s)]
            codec, rate = s.codec_context.name, s.average_rate
        with av.open(str(video), "w") as out:
            st = out.add_stream("libsvtav1" if codec in ("libdav1d", "av1") else codec, rate=rate)
            st.pix_fmt, st.height, st.width = "yuv420p", frames[0].shape[0], frames[0].shape[1]
            for f in frames[:-6]:  # the last episode loses its last six frames
                for p in st.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                    out.mux(p)
            for p in st.encode():
                out.mux(p)
    else:
        raise SystemExit(f"unknown defect {what}")


def to_v21(src: Path, out: Path) -> None:
    """The v2.1 layout LeRobot's converter reads (meta/*.jsonl, data/chunk-000/episode_*.parquet,
    videos/chunk-000/KEY/episode_*.mp4, each video re-encoded with LeRobot's settings)."""
    import av
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    info = json.loads((src / "meta" / "info.json").read_text())
    episodes = pq.read_table(next((src / "meta" / "episodes").glob("*/*.parquet"))).to_pylist()
    data = pq.read_table(next((src / "data").glob("*/*.parquet")))
    video_keys = [k for k, f in info["features"].items() if f["dtype"] == "video"]
    tasks = pq.read_table(src / "meta" / "tasks.parquet").to_pandas()
    (out / "meta").mkdir(parents=True)
    for e in episodes:
        i = e["episode_index"]
        path = out / "data" / "chunk-000" / f"episode_{i:06d}.parquet"
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(data.filter(pc.equal(data["episode_index"], i)), path)
        for k in video_keys:
            with av.open(str(src / info["video_path"].format(video_key=k, chunk_index=0, file_index=0))) as vin:
                s = vin.streams.video[0]
                lo, hi = e[f"videos/{k}/from_timestamp"], e[f"videos/{k}/to_timestamp"]
                frames = [f.to_ndarray(format="rgb24") for f in vin.decode(s) if lo - 1e-4 <= f.time < hi - 1e-4]
            vpath = out / "videos" / "chunk-000" / k / f"episode_{i:06d}.mp4"
            vpath.parent.mkdir(parents=True, exist_ok=True)
            with av.open(str(vpath), "w") as vout:
                st = vout.add_stream("libsvtav1", rate=info["fps"], options={"g": "2", "crf": "30"})
                st.pix_fmt, st.height, st.width = "yuv420p", frames[0].shape[0], frames[0].shape[1]
                for f in frames:
                    for pkt in st.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                        vout.mux(pkt)
                for pkt in st.encode():
                    vout.mux(pkt)
    lines = lambda rows: "".join(json.dumps(r) + "\n" for r in rows)  # noqa: E731
    (out / "meta" / "tasks.jsonl").write_text(lines({"task_index": int(r.task_index), "task": t} for t, r in tasks.iterrows()))
    (out / "meta" / "episodes.jsonl").write_text(
        lines({"episode_index": e["episode_index"], "tasks": e["tasks"], "length": e["length"]} for e in episodes)
    )
    stats = []
    for e in episodes:
        per = {}
        for key, v in e.items():
            if key.startswith("stats/"):
                _, feature, stat = key.split("/")
                per.setdefault(feature, {})[stat] = v
        stats.append({"episode_index": e["episode_index"], "stats": per})
    (out / "meta" / "episodes_stats.jsonl").write_text(lines(stats))
    for k in ("data_files_size_in_mb", "video_files_size_in_mb"):
        info.pop(k)
    info.update(
        codebase_version="v2.1",
        total_chunks=1,
        total_videos=len(episodes) * len(video_keys),
        data_path="data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        video_path="videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4",
    )
    (out / "meta" / "info.json").write_text(json.dumps(info, indent=4))
    shutil.copy(src / "expected.npz", out / "expected.npz")


def add_subtasks(root: Path) -> None:
    """Splits every episode's first 8 frames off as the subtask "reach for it", the rest "do it"."""
    import pandas as pd
    import pyarrow as pa
    import pyarrow.parquet as pq
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    pd.DataFrame({"subtask_index": [0, 1]}, index=["reach for it", "do it"]).to_parquet(root / "meta" / "subtasks.parquet")
    data = next((root / "data").glob("*/*.parquet"))
    t = pq.read_table(data)
    sub = [0 if k < 8 else 1 for k in t.column("frame_index").to_pylist()]
    pq.write_table(t.append_column("subtask_index", pa.array(sub, type=pa.int64())), data)
    info_path = root / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["features"]["subtask_index"] = {"dtype": "int64", "shape": [1], "names": None}
    info_path.write_text(json.dumps(info, indent=4))
    ds = LeRobotDataset("playfusion/fixture", root=root)
    print(json.dumps([ds[i]["subtask"] for i in range(len(ds))]))


def convert_v21(parent: Path, name: str) -> None:
    from lerobot.datasets.v30.convert_dataset_v21_to_v30 import convert_dataset

    convert_dataset(repo_id=name, root=parent, push_to_hub=False)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("write")
    w.add_argument("out", type=Path)
    w.add_argument("--vcodec", default="libsvtav1")
    ld = sub.add_parser("load")
    ld.add_argument("root", type=Path)
    ld.add_argument("dump", type=Path)
    t = sub.add_parser("train")
    t.add_argument("root", type=Path)
    t.add_argument("--steps", type=int, default=3)
    d = sub.add_parser("damage")
    d.add_argument("root", type=Path)
    d.add_argument("what", choices=["timestamps", "task-index", "short-video"])
    v = sub.add_parser("to-v21")
    v.add_argument("root", type=Path)
    v.add_argument("out", type=Path)
    st = sub.add_parser("add-subtasks")
    st.add_argument("root", type=Path)
    c = sub.add_parser("convert-v21")
    c.add_argument("parent", type=Path)
    c.add_argument("name")
    a = p.parse_args()
    if a.cmd == "add-subtasks":
        add_subtasks(a.root)
    elif a.cmd == "to-v21":
        to_v21(a.root, a.out)
    elif a.cmd == "convert-v21":
        convert_v21(a.parent, a.name)
    elif a.cmd == "damage":
        damage(a.root, a.what)
    elif a.cmd == "write":
        write(a.out, a.vcodec)
    elif a.cmd == "load":
        load(a.root, a.dump)
    else:
        train(a.root, a.steps)


if __name__ == "__main__":
    sys.exit(main())
