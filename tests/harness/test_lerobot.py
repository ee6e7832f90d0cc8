"""LeRobotDataset in and out, checked by LeRobot's own code (lerobot 0.4.4 in .cache/lerobot-venv).

- A dataset that LeRobot itself records (an AV1 video camera, a PNG image camera, three episodes, one
  with three tasks) imports value by value.
- The bundled kitchen play, exported, loads in LeRobot's `LeRobotDataset` with the same values, and its
  DiffusionPolicy trains on it.
- kitchen play -> LeRobot -> playfusion cache is bit-exact in states and actions, exact in segments,
  and within the codec's measured error in images.
- Damaged datasets are refused with the file, the episode and what to do, and nothing is written.
"""

import json
import os
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
LEROBOT_PY = ROOT / ".cache" / "lerobot-venv" / "bin" / "python"
SIDE = ROOT / "tests" / "harness" / "lerobot_side.py"
BUNDLE = ROOT / "tests" / "data" / "kitchen_play"


@pytest.fixture(scope="module")
def side(tmp_path_factory):
    """Runs lerobot_side.py in LeRobot's environment, isolated from the project's (no PYTHONPATH)."""
    if not LEROBOT_PY.exists():
        pytest.fail(f"{LEROBOT_PY} is missing: run `bash launch_scripts/lerobot_env.sh` (bootstrap.sh does)")
    hf_home = tmp_path_factory.mktemp("hf_home")

    def _side(*args: str, timeout: float = 600) -> subprocess.CompletedProcess:
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "LD_LIBRARY_PATH", "VIRTUAL_ENV", "AMENT_PREFIX_PATH")}
        env.update(HF_HOME=str(hf_home), HF_HUB_OFFLINE="1", TOKENIZERS_PARALLELISM="false")
        p = subprocess.run([str(LEROBOT_PY), str(SIDE), *map(str, args)], env=env, capture_output=True, text=True, timeout=timeout)
        assert p.returncode == 0, f"lerobot_side.py {args[0]} failed:\n{p.stderr[-4000:]}"
        return p

    return _side


@pytest.fixture(scope="module")
def recorded(side, tmp_path_factory):
    """A LeRobotDataset v3.0 that LeRobot's own LeRobotDataset.create / add_frame / save_episode wrote."""
    out = tmp_path_factory.mktemp("lerobot") / "fixture"
    side("write", out)
    return out


def read_cache(cache: pathlib.Path) -> dict:
    """The training cache (src/data/cache.rs) as numpy arrays, episode by episode."""
    index = json.loads((cache / "dataset.json").read_text())
    episodes = []
    for name in index["episodes"]:
        ep = json.loads((cache / name / "index.json").read_text())
        n = ep["steps"]
        cams = {
            c: np.fromfile(cache / name / f"camera_{c}.u8", dtype=np.uint8).reshape(n, h, w, 3) for c, (h, w) in index["cameras"].items()
        }
        episodes.append(
            dict(
                name=name,
                states=np.fromfile(cache / name / "states.f32", dtype="<f4").reshape(n, index["state_dim"]),
                actions=np.fromfile(cache / name / "actions.f32", dtype="<f4").reshape(n, index["action_dim"]),
                cameras=cams,
                segments=[(s["start"], s["end"], s["instruction"]) for s in ep["segments"]],
            )
        )
    return dict(index=index, episodes=episodes)


def task_runs(tasks) -> list[tuple[int, int, str]]:
    out, start = [], 0
    for k in range(1, len(tasks) + 1):
        if k == len(tasks) or tasks[k] != tasks[start]:
            out.append((start, k - 1, str(tasks[start])))
            start = k
    return out


def mean_abs_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(np.int16) - b.astype(np.int16)).mean())


def test_a_dataset_lerobot_recorded_imports_value_by_value(run, recorded, tmp_path):
    cache = tmp_path / "cache"
    p = run("dataset", "import", "--lerobot", str(recorded), "--out", str(cache), "--json")
    assert p.returncode == 0, p.stderr
    summary = json.loads(p.stdout)
    assert summary["codebase_version"] == "v3.0" and summary["fps"] == 10
    assert summary["cameras"] == {"front": "observation.images.front", "wrist": "observation.images.wrist"}
    exp = np.load(recorded / "expected.npz")
    c = read_cache(cache)
    assert c["index"]["cameras"] == {"front": [96, 96], "wrist": [48, 64]}
    assert c["index"]["dt_s"] == pytest.approx(0.1)
    eps = c["episodes"]
    assert [e["name"] for e in eps] == ["episode_000000", "episode_000001", "episode_000002"]
    states = np.concatenate([e["states"] for e in eps])
    assert np.array_equal(states, exp["states"]), "states are float32 on both sides: exact"
    assert np.array_equal(np.concatenate([e["actions"] for e in eps]), exp["actions"])
    # The PNG camera is lossless; the AV1 camera (SVT-AV1 at LeRobot's crf 30) within its measured error.
    assert np.array_equal(np.concatenate([e["cameras"]["wrist"] for e in eps]), exp["wrist"])
    front = np.concatenate([e["cameras"]["front"] for e in eps])
    per_frame = [mean_abs_error(a, b) for a, b in zip(front, exp["front"])]
    print(f"AV1 front camera: mean abs error {np.mean(per_frame):.2f} / 255 (worst frame {max(per_frame):.2f})")
    assert np.mean(per_frame) < 4.0 and max(per_frame) < 8.0, per_frame
    # Each episode's contiguous runs of one task are its segments, the task string the instruction.
    first = 0
    for e, n in zip(eps, [len(x["states"]) for x in eps]):
        tasks = exp["task"][first : first + n]
        assert sorted(e["segments"]) == sorted(task_runs(tasks)), e["name"]
        first += n
    assert [len(e["segments"]) for e in eps] == [1, 3, 2]


@pytest.fixture(scope="module")
def kitchen(run, tmp_path_factory):
    """The bundled kitchen play imported from its bags, and exported as a LeRobotDataset."""
    d = tmp_path_factory.mktemp("kitchen_lerobot")
    p = run("dataset", "import", "--config", str(BUNDLE / "dataset.yaml"), "--out", str(d / "from_bags"))
    assert p.returncode == 0, p.stderr
    p = run("dataset", "export", "--config", str(BUNDLE / "dataset.yaml"), "--lerobot", str(d / "lerobot"), "--json")
    assert p.returncode == 0, p.stderr
    return dict(dir=d, bags=read_cache(d / "from_bags"), lerobot=d / "lerobot", export=json.loads(p.stdout))


def innermost(steps: int, segments) -> list[str]:
    out = []
    for k in range(steps):
        cover = [s for s in segments if s[0] <= k <= s[1]]
        out.append(min(cover, key=lambda s: s[1] - s[0])[2] if cover else "play")
    return out


def test_lerobot_loads_the_kitchen_export_with_the_same_values_and_trains_on_it(kitchen, side):
    dump = kitchen["dir"] / "loaded.npz"
    side("load", kitchen["lerobot"], dump)
    got = np.load(dump)
    meta = json.loads(str(got["meta"]))
    eps = kitchen["bags"]["episodes"]
    frames = sum(len(e["states"]) for e in eps)
    assert meta["codebase_version"] == "v3.0" and meta["fps"] == 10
    assert meta["total_frames"] == frames == kitchen["export"]["frames"]
    assert meta["total_episodes"] == len(eps) and meta["cameras"] == ["observation.images.front"]
    states = np.concatenate([e["states"] for e in eps])
    assert np.array_equal(got["states"], states)
    assert np.array_equal(got["actions"], np.concatenate([e["actions"] for e in eps]))
    assert np.array_equal(got["episode"], np.concatenate([[i] * len(e["states"]) for i, e in enumerate(eps)]))
    assert np.allclose(got["timestamp"], np.concatenate([np.arange(len(e["states"])) / 10 for e in eps]), atol=1e-5)
    want_tasks = [t for e in eps for t in innermost(len(e["states"]), e["segments"])]
    assert list(got["task"]) == want_tasks
    assert set(meta["tasks"]) == set(want_tasks)
    # Frames as LeRobot's own decoder (torchcodec) sees them, against the cache the policy trains on.
    front = np.concatenate([e["cameras"]["front"] for e in eps])
    err = mean_abs_error(got["image:observation.images.front"], front)
    print(f"H.264 (crf 18) kitchen frames through LeRobot's decoder: mean abs error {err:.2f} / 255")
    assert err < 4.0
    # stats.json as LeRobot defines it, read back by LeRobot.
    s = meta["stats"]["observation.state"]
    assert np.allclose(s["mean"], states.mean(0), atol=1e-5) and np.allclose(s["std"], states.std(0), atol=1e-5)
    assert np.allclose(s["min"], states.min(0)) and np.allclose(s["max"], states.max(0))
    assert np.allclose(s["q50"], np.quantile(states.astype(np.float64), 0.5, axis=0), atol=1e-6)
    img = meta["stats"]["observation.images.front"]
    assert np.allclose(np.ravel(img["mean"]), front.reshape(-1, 3).mean(0) / 255, atol=1e-6)
    assert s["count"] == [frames]
    # LeRobot's DiffusionPolicy takes training steps on the export: usable, not merely readable.
    p = side("train", kitchen["lerobot"], "--steps", "3")
    losses = json.loads(p.stdout.strip().splitlines()[-1])["losses"]
    assert len(losses) == 3 and all(np.isfinite(losses)), losses


def test_kitchen_play_through_lerobot_and_back_is_exact(run, kitchen, tmp_path):
    p = run("dataset", "import", "--lerobot", str(kitchen["lerobot"]), "--out", str(tmp_path / "back"))
    assert p.returncode == 0, p.stderr
    back = read_cache(tmp_path / "back")
    bags = kitchen["bags"]
    assert back["index"]["cameras"] == bags["index"]["cameras"]
    assert back["index"]["arm_joint_names"] == bags["index"]["arm_joint_names"]
    assert len(back["episodes"]) == len(bags["episodes"])
    errs = []
    for a, b in zip(bags["episodes"], back["episodes"]):
        assert a["states"].tobytes() == b["states"].tobytes(), "states bit-exact"
        assert a["actions"].tobytes() == b["actions"].tobytes(), "actions bit-exact"
        assert a["segments"] == b["segments"], "segments exact, overlapping compounds included"
        errs.append(mean_abs_error(a["cameras"]["front"], b["cameras"]["front"]))
    print(f"round trip images: mean abs error {np.mean(errs):.2f} / 255, worst episode {max(errs):.2f}")
    assert max(errs) < 4.0


def damaged(recorded: pathlib.Path, tmp_path: pathlib.Path, side=None, what=None, info=None) -> pathlib.Path:
    root = tmp_path / "damaged"
    shutil.copytree(recorded, root)
    if what:
        side("damage", root, what)
    if info:
        path = root / "meta" / "info.json"
        path.write_text(json.dumps(info(json.loads(path.read_text()))))
    return root


def drop(key):
    def f(info):
        info.pop(key)
        return info

    return f


@pytest.mark.parametrize(
    "case,expect",
    [
        ("no-version", ["has no codebase_version", "meta/info.json"]),
        ("unknown-version", ["'v1.6'", "convert it with LeRobot"]),
        ("missing-feature", ["has no feature 'observation.images.side'", "import config"]),
        ("timestamps", ["episode 1", "timestamps go from", "must increase"]),
        ("task-index", ["episode 1 frame 5", "task_index 99 has no task"]),
        ("short-video", ["episode 2", "the video ends before frame", "fewer frames than the data"]),
    ],
)
def test_a_damaged_lerobot_dataset_is_refused_with_where_and_what_to_do(run, recorded, side, tmp_path, case, expect):
    args = []
    if case == "no-version":
        root = damaged(recorded, tmp_path, info=drop("codebase_version"))
    elif case == "unknown-version":
        root = damaged(recorded, tmp_path, info=lambda i: {**i, "codebase_version": "v1.6"})
    elif case == "missing-feature":
        root = damaged(recorded, tmp_path)
        cfg = tmp_path / "mapping.yaml"
        cfg.write_text("cameras:\n  side: {feature: observation.images.side, height: 96, width: 96}\n")
        args = ["--config", str(cfg)]
    else:
        root = damaged(recorded, tmp_path, side, case)
    out = tmp_path / "cache"
    p = run("dataset", "import", "--lerobot", str(root), "--out", str(out), *args)
    assert p.returncode != 0
    assert "panicked" not in p.stderr
    for e in expect:
        assert e in p.stderr, f"{case}: '{e}' not in:\n{p.stderr}"
    assert not out.exists(), "nothing is written when the import is refused"
    assert not any(x.name.startswith(".cache.") for x in tmp_path.iterdir()), "no half-written cache is left beside it"


def test_a_v21_dataset_imports_as_lerobots_own_conversion_of_it_to_v30(run, recorded, side, tmp_path):
    """v2.1 (one file per episode, jsonl metadata) reads the same as LeRobot's converter's v3.0 of it."""
    side("to-v21", recorded, tmp_path / "v21" / "fixture")
    shutil.copytree(tmp_path / "v21" / "fixture", tmp_path / "converted" / "fixture")
    side("convert-v21", tmp_path / "converted", "fixture")
    assert json.loads((tmp_path / "converted" / "fixture" / "meta" / "info.json").read_text())["codebase_version"] == "v3.0"
    caches = {}
    for name in ("v21", "converted"):
        p = run("dataset", "import", "--lerobot", str(tmp_path / name / "fixture"), "--out", str(tmp_path / f"cache_{name}"), "--json")
        assert p.returncode == 0, p.stderr
        assert json.loads(p.stdout)["codebase_version"] == ("v2.1" if name == "v21" else "v3.0")
        caches[name] = read_cache(tmp_path / f"cache_{name}")
    exp = np.load(recorded / "expected.npz")
    assert np.array_equal(np.concatenate([e["states"] for e in caches["v21"]["episodes"]]), exp["states"])
    for a, b in zip(caches["v21"]["episodes"], caches["converted"]["episodes"]):
        assert a["name"] == b["name"] and a["segments"] == b["segments"]
        assert a["states"].tobytes() == b["states"].tobytes() and a["actions"].tobytes() == b["actions"].tobytes()
        for cam in ("front", "wrist"):
            assert np.array_equal(a["cameras"][cam], b["cameras"][cam]), cam


def test_a_policy_trained_from_a_lerobot_import_does_a_kitchen_task_in_closed_loop(tmp_path):
    """config/policies/kitchen_lerobot.safetensors was trained (config/train/kitchen_lerobot.yaml) on the
    200-episode kitchen play after export to LeRobot and import back; the node serves it against the
    simulator for its most reliable task from held-out phrases, in 3 seeded episodes."""
    import node_process

    card = json.loads((ROOT / "config" / "policies" / "kitchen_lerobot.json").read_text())
    args = ["--checkpoint", ROOT / card["checkpoint"], "--instructions", ROOT / card["data"]["eval_instructions"]]
    args += ["--tasks", card["guard_task"], "--episodes", 3, "--seed", card["guard_seed"], "--timeout-s", card["guard_timeout_s"]]
    p = node_process.kitchen_eval(*args, "--image-size", 32, "--out", tmp_path / "eval")
    assert p.returncode == 0, p.stderr[-3000:]
    r = json.loads((tmp_path / "eval" / "results.json").read_text())
    done = [e["completed"] for e in r["episodes"]]
    assert r["summary"]["successes"] >= card["guard_min_successes"], (
        f"'{card['guard_task']}' completed in {r['summary']['successes']}/3 (completed: {done}); "
        f"{card['evaluation']['single']['per_task'][card['guard_task']]} when it was bundled"
    )
    for e in r["episodes"]:
        assert e["sim_counts"]["limit_violations"] == 0 and e["sim_counts"]["rejected_out_of_limits"] == 0


def test_subtask_runs_become_segments_beside_the_task_runs(run, recorded, side, tmp_path):
    root = tmp_path / "with_subtasks"
    shutil.copytree(recorded, root)
    p = side("add-subtasks", root)
    lerobot_sees = json.loads(p.stdout.strip().splitlines()[-1])
    assert lerobot_sees[:9] == ["reach for it"] * 8 + ["do it"], "LeRobot itself reads the subtasks"
    p = run("dataset", "import", "--lerobot", str(root), "--out", str(tmp_path / "cache"))
    assert p.returncode == 0, p.stderr
    eps = read_cache(tmp_path / "cache")["episodes"]
    exp = np.load(recorded / "expected.npz")
    first = 0
    for e in eps:
        n = len(e["states"])
        subs = [(0, 7, "reach for it"), (8, n - 1, "do it")]
        assert sorted(e["segments"]) == sorted(task_runs(exp["task"][first : first + n]) + subs), e["name"]
        first += n


def test_a_policy_period_of_whole_frames_takes_every_nth_frame_and_any_other_is_refused(run, recorded, tmp_path):
    cfg = tmp_path / "every_other.yaml"
    cfg.write_text("dt_s: 0.2\n")
    p = run("dataset", "import", "--lerobot", str(recorded), "--config", str(cfg), "--out", str(tmp_path / "cache"))
    assert p.returncode == 0, p.stderr
    c = read_cache(tmp_path / "cache")
    exp = np.load(recorded / "expected.npz")
    assert c["index"]["dt_s"] == pytest.approx(0.2)
    assert np.array_equal(c["episodes"][0]["states"], exp["states"][:24][::2])
    assert c["episodes"][1]["segments"][0][:2] == (0, 5), "12 frames of the first task are steps 0-5"
    cfg.write_text("dt_s: 0.15\n")
    p = run("dataset", "import", "--lerobot", str(recorded), "--config", str(cfg), "--out", str(tmp_path / "cache2"))
    assert p.returncode != 0 and "not a whole number of its frames" in p.stderr and "multiple of 0.100000 s" in p.stderr, p.stderr
    assert not (tmp_path / "cache2").exists()


def test_annotate_labels_a_lerobot_dataset_and_the_import_takes_its_labels(playfusion_bin, run, recorded, tmp_path):
    """The dataset LeRobot wrote, opened in `playfusion annotate`: each episode is a recording with its
    frames and joints; the segments saved there replace the dataset's own labels for that episode on
    `dataset import --lerobot --annotations`, and the other episodes keep theirs."""
    from test_annotate import Server

    ann = tmp_path / "labels.yaml"
    s = Server(playfusion_bin, [recorded], ann, "--suggest", "false")
    try:
        recs = s.state()["recordings"]
        assert [r["name"] for r in recs] == ["episode_000000", "episode_000001", "episode_000002"]
        assert all(r["error"] is None for r in recs)
        r1 = recs[1]
        assert [c["topic"] for c in r1["cameras"]] == ["front", "wrist"] and len(r1["signals"]["joint_names"]) == 7
        status, body = s.get("/api/frame?rec=1&cam=0&t=0.5")
        assert status == 200 and body[:2] == b"\xff\xd8"
        segs = [{"bag": "episode_000001", "start": 0.2, "end": 1.0, "instruction": "wipe the table"}]
        status, _ = s.request("PUT", "/api/annotations", json.dumps({"segments": segs}), {"content-type": "application/json"})
        assert status == 200
    finally:
        s.stop()
    p = run("dataset", "import", "--lerobot", str(recorded), "--out", str(tmp_path / "plain"))
    assert p.returncode == 0, p.stderr
    plain = read_cache(tmp_path / "plain")
    p = run("dataset", "import", "--lerobot", str(recorded), "--annotations", str(ann), "--out", str(tmp_path / "labelled"))
    assert p.returncode == 0, p.stderr
    labelled = read_cache(tmp_path / "labelled")
    assert labelled["episodes"][1]["segments"] == [(2, 10, "wipe the table")]
    assert [e["segments"] for e in labelled["episodes"][::2]] == [e["segments"] for e in plain["episodes"][::2]]
    # A segment naming an episode the dataset does not have is refused, with the names it has.
    ann.write_text(json.dumps({"segments": [{"bag": "episode_000009", "start": 0.0, "end": 0.5, "instruction": "x"}]}))
    p = run("dataset", "import", "--lerobot", str(recorded), "--annotations", str(ann), "--out", str(tmp_path / "bad"))
    assert p.returncode != 0 and "episode_000009" in p.stderr and "episode_000001" in p.stderr, p.stderr


def test_annotate_refuses_a_lerobot_dataset_with_a_link_out_of_its_folder(playfusion_bin, recorded, tmp_path):
    from test_annotate import Server

    root = tmp_path / "linked"
    shutil.copytree(recorded, root)
    data = sorted((root / "data").rglob("*.parquet"))[0]
    outside = tmp_path / "outside.parquet"
    shutil.move(data, outside)
    data.symlink_to(outside)
    s = Server(playfusion_bin, [root], tmp_path / "l.yaml", "--suggest", "false")
    try:
        recs = s.state()["recordings"]
        assert len(recs) == 1 and "outside the dataset's folder" in recs[0]["error"], recs
    finally:
        log = s.stop()
    assert "outside the dataset's folder" in log
