"""`playfusion annotate`, tested as a person uses it and as an attacker would try it:

- Debian's Chromium, driven by Playwright (tests/browser/annotate.mjs), opens a bundled kitchen
  recording, sees a frame and the plot, adds two segments with the keyboard and one by accepting
  proposals, types their instructions, undoes and redoes, reloads and finds them; `dataset import` then
  takes the saved file with exactly those segments.
- Proposals against the kitchen generator's own labels (which the tool never sees).
- Paths outside the recordings, a symlink out of a recording's folder and an oversize body are refused.
- A truncated bag and a bag without images show an error on the page and in the log; the server lives.
"""

import http.client
import json
import os
import pathlib
import shutil
import socket
import subprocess
import sys
import time

import pytest
import yaml

ROOT = pathlib.Path(__file__).resolve().parents[2]
BUNDLE = ROOT / "tests" / "data" / "kitchen_play"
BROWSER = ROOT / "tests" / "browser"
sys.path.insert(0, str(ROOT / "tests" / "harness"))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    def __init__(self, playfusion_bin, recordings, annotations, *extra):
        self.port = free_port()
        env = dict(os.environ)
        env.pop("LD_LIBRARY_PATH", None)
        args = [str(playfusion_bin), "annotate", *map(str, recordings), "--annotations", str(annotations), "--port", str(self.port), *extra]
        self.proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        deadline = time.time() + 60
        while time.time() < deadline:
            if self.proc.poll() is not None:
                raise AssertionError(f"annotate exited: {self.proc.stderr.read()}")
            try:
                self.get("/api/state")
                return
            except OSError:
                time.sleep(0.2)
        raise AssertionError("annotate did not answer within 60 s")

    @property
    def url(self):
        return f"http://127.0.0.1:{self.port}/"

    def request(self, method, path, body=None, headers=None):
        c = http.client.HTTPConnection("127.0.0.1", self.port, timeout=10)
        c.request(method, path, body=body, headers=headers or {})
        r = c.getresponse()
        data = r.read()
        c.close()
        return r.status, data

    def get(self, path):
        return self.request("GET", path)

    def state(self):
        status, data = self.get("/api/state")
        assert status == 200
        return json.loads(data)

    def stop(self) -> str:
        self.proc.terminate()
        try:
            _, err = self.proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        return err


@pytest.fixture
def server(playfusion_bin, tmp_path):
    servers = []

    def start(recordings, annotations=None, *extra):
        s = Server(playfusion_bin, recordings, annotations or tmp_path / "annotations.yaml", *extra)
        servers.append(s)
        return s

    yield start
    for s in servers:
        if s.proc.poll() is None:
            s.stop()


def test_a_person_labels_a_recording_in_a_real_browser_and_dataset_import_takes_it(server, run, tmp_path):
    ann = tmp_path / "labels.yaml"
    s = server([BUNDLE / "kitchen_0003"], ann)
    out = tmp_path / "browser"
    out.mkdir()
    p = subprocess.run(["node", str(BROWSER / "annotate.mjs"), s.url, str(out)], capture_output=True, text=True, timeout=180)
    assert p.returncode == 0, p.stderr
    report = json.loads(p.stdout.strip().splitlines()[-1])
    print(f"scripted labelling of 3 segments: {report['steps']['label_ms']} ms (whole session {report['steps']['total_ms']} ms)")
    assert report["frame"] == [32, 32], "a decoded frame is on the page"
    assert report["plot_pixels"] > 5000, "the joint and gripper plot is drawn"
    assert report["page_errors"] == []
    want = ["open the sliding cabinet", "turn on the light switch", "turn the top burner knob"]
    assert report["after_undo"] == want[:2] and report["after_redo"] == want
    assert [x["instruction"] for x in report["after_reload"]] == want, "segments survive a reload"
    assert (out / "annotate.png").stat().st_size > 10_000
    shutil.copy(out / "annotate.png", tmp_path / "annotate.png")
    saved = yaml.safe_load(ann.read_text())["segments"]
    assert [x["instruction"] for x in saved] == want and all(x["bag"] == "kitchen_0003" for x in saved)
    assert [(x["start"], x["end"]) for x in saved[:2]] == [(1.0, 6.0), (10.0, 14.0)]
    proposals = [p["t_s"] for p in s.state()["recordings"][0]["proposals"]]
    assert any(abs(saved[2]["start"] - t) < 1e-3 for t in proposals) and any(abs(saved[2]["end"] - t) < 1e-3 for t in proposals)
    # dataset import reads the saved file, with exactly these segments.
    cfg = yaml.safe_load((BUNDLE / "dataset.yaml").read_text())
    cfg.update(bags=[str(BUNDLE / "kitchen_0003")], annotations=str(ann))
    (tmp_path / "dataset.yaml").write_text(yaml.safe_dump(cfg))
    p = run("dataset", "import", "--config", str(tmp_path / "dataset.yaml"), "--out", str(tmp_path / "cache"))
    assert p.returncode == 0, p.stderr
    segs = json.loads((tmp_path / "cache" / "kitchen_0003" / "index.json").read_text())["segments"]
    assert [x["instruction"] for x in segs] == want
    t0 = json.loads((tmp_path / "cache" / "kitchen_0003" / "index.json").read_text())["t0_s"]
    assert t0 is not None
    for got, s_ in zip(segs, saved):
        assert abs(got["end"] - got["start"] - (s_["end"] - s_["start"]) / 0.1) <= 1


def test_proposals_cover_the_kitchen_generators_boundaries(server, tmp_path):
    from score_proposals import score

    bags = sorted(BUNDLE.glob("kitchen_0*"))
    s = server(bags, tmp_path / "x.yaml", "--suggest", "false")
    r = score(s.state()["recordings"], yaml.safe_load((BUNDLE / "annotations.yaml").read_text())["segments"])
    print(
        f"proposals: {r['boundaries_found']}/{r['boundaries']} = {r['recall']:.0%} of true boundaries within 0.5 s;"
        f" {r['proposals']} proposals = {r['per_boundary']:.1f}x the boundaries, {r['per_minute']:.0f} a minute"
    )
    assert r["recall"] >= 0.7, "measured 78 % (28 of 36) on the bundled play"
    assert r["per_boundary"] <= 6.0, "measured 5.1x"


def test_the_completion_detector_proposes_where_a_task_became_done_and_names_it(server, tmp_path):
    """kitchen_0007 is held out of the bundled detector's training (its report's held_out_recordings)."""
    ckpt = ROOT / "config" / "policies" / "kitchen.safetensors"
    bag = BUNDLE / "kitchen_0007"
    s = server([bag], tmp_path / "d.yaml", "--suggest", "false", "--checkpoint", str(ckpt))
    done = [p for p in s.state()["recordings"][0]["proposals"] if p.get("instruction")]
    truth = [x for x in json.loads((BUNDLE / "completions.json").read_text()) if x["bag"] == "kitchen_0007"][0]["completions"]
    print(f"looks done: {[(p['t_s'], p['instruction']) for p in done]}; completed: {truth}")
    for c in truth:
        near = min(done, key=lambda p: abs(p["t_s"] - c["time_s"]), default=None)
        assert near and abs(near["t_s"] - c["time_s"]) <= 1.0, (
            f"no 'looks done' within 1 s of the {c['task']} completed at {c['time_s']} s: {done}"
        )
        assert c["task"].split()[-1] in near["instruction"], f"the {c['task']} completion is named {near['instruction']!r}"
    assert len(done) <= 6, f"{len(done)} 'looks done' in a recording with {len(truth)} completion(s)"
    # Accepted as an end in the browser, the proposal's task becomes the segment's instruction.
    p = subprocess.run(["node", str(BROWSER / "looks_done.mjs"), s.url], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    r = json.loads(p.stdout.strip().splitlines()[-1])
    assert r["page_errors"] == [] and "looks done" in r["shown"]
    assert abs(r["segment"]["end"] - r["target"]["t_s"]) < 1e-3 and r["segment"]["instruction"] == r["target"]["instruction"]
    assert r["saved"] == [r["target"]["instruction"]]
    assert "watching" in s.stop()
    # --no-completion: the signal proposals only.
    s = server([bag], tmp_path / "e.yaml", "--suggest", "false", "--checkpoint", str(ckpt), "--no-completion")
    assert not any(p.get("instruction") for p in s.state()["recordings"][0]["proposals"])


def test_a_recording_the_detector_cannot_read_keeps_its_signal_proposals_and_says_why(server, tmp_path, run):
    from bench_annotate import recording

    other = recording(tmp_path / "fr3_arm", 32, 32, seconds=12.0)  # an FR3's joint names, not the Panda's
    ckpt = ROOT / "config" / "policies" / "kitchen.safetensors"
    s = server([other], tmp_path / "f.yaml", "--suggest", "false", "--checkpoint", str(ckpt))
    rec = s.state()["recordings"][0]
    assert rec["error"] is None and rec["proposals"] and not any(p.get("instruction") for p in rec["proposals"])
    log = s.stop()
    assert "no completion proposals" in log and "panda_joint1" in log, log
    # A policy given as the detector is refused before serving, with what the file is.
    p = run("annotate", str(other), "--checkpoint", str(ckpt), "--completion-detector", str(ckpt), "--port", "1")
    assert p.returncode != 0 and "playfusion-completion" in p.stderr, p.stderr


def test_paths_outside_the_recordings_and_oversize_bodies_are_refused(server, tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    linked = tmp_path / "linked_0003"
    linked.mkdir()
    shutil.copy(BUNDLE / "kitchen_0003" / "metadata.yaml", linked / "metadata.yaml")
    shutil.copy(BUNDLE / "kitchen_0003" / "kitchen_0003.mcap", outside / "kitchen_0003.mcap")
    (linked / "kitchen_0003.mcap").symlink_to(outside / "kitchen_0003.mcap")
    escaping = tmp_path / "escaping_0003"
    escaping.mkdir()
    meta = (BUNDLE / "kitchen_0003" / "metadata.yaml").read_text().replace("- kitchen_0003.mcap", "- ../outside/kitchen_0003.mcap")
    assert "../outside" in meta
    (escaping / "metadata.yaml").write_text(meta)
    s = server([BUNDLE / "kitchen_0003", linked, escaping], tmp_path / "a.yaml", "--suggest", "false")
    for path in [
        "/../../etc/passwd",
        "/%2e%2e/%2e%2e/etc/passwd",
        "/etc/passwd",
        "//etc/passwd",
        "/api/../../etc/passwd",
        "/tests/data/kitchen_play/kitchen_0003/metadata.yaml",
    ]:
        status, body = s.get(path)
        assert 400 <= status < 500, f"{path}: {status}"
        assert b"root:" not in body
    state = s.state()
    assert "outside the recording's folder" in state["recordings"][1]["error"], "the symlink out is not followed"
    assert "outside the bag's folder" in state["recordings"][2]["error"], "metadata.yaml naming a file outside is refused"
    assert s.get("/api/frame?rec=1&cam=0&t=1.0")[0] == 404
    assert s.get("/api/frame?rec=0&cam=0&t=1.0")[0] == 200
    assert s.get("/api/frame?rec=0&cam=7&t=1.0")[0] == 404
    assert s.get("/api/frame?rec=0&cam=0&t=nan")[0] == 400
    status, _ = s.request("PUT", "/api/annotations", body=b"{" + b" " * (5 << 20) + b"}", headers={"content-type": "application/json"})
    assert status == 413, "a body over the bound is refused"
    status, body = s.request("PUT", "/api/annotations", body=b'{"segments": 3}', headers={"content-type": "application/json"})
    assert 400 <= status < 500 and b"not a segments document" in body
    assert not (tmp_path / "a.yaml").exists(), "nothing was saved by the refused requests"


def test_bad_recordings_show_an_error_on_the_page_and_in_the_log(server, tmp_path):
    from play_bag import PlayBag

    cut = tmp_path / "truncated.mcap"
    data = (BUNDLE / "kitchen_0003" / "kitchen_0003.mcap").read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    blind = tmp_path / "no_images"
    with PlayBag(blind, topics=("joint_states",)) as bag:
        for k in range(50):
            bag.joint_state(10**9 + k * 20_000_000, ["j1"], [k * 0.01])
    s = server([cut, blind, BUNDLE / "kitchen_0003"], tmp_path / "b.yaml", "--suggest", "false")
    recs = s.state()["recordings"]
    assert "truncated or corrupt" in recs[0]["error"]
    assert "no camera topic" in recs[1]["error"]
    assert recs[2]["error"] is None and s.get("/api/frame?rec=2&cam=0&t=2.0")[0] == 200
    assert s.proc.poll() is None, "the server keeps serving"
    log = s.stop()
    assert "truncated or corrupt" in log and "no camera topic" in log
